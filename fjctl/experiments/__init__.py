"""Reproduction of the paper's Section 7: scenarios, figures, tables, report.

``fjctl reproduce`` (:mod:`fjctl.experiments.cli`) runs the three scenarios of
:mod:`fjctl.experiments.scenarios`, draws Figures 4-15
(:mod:`fjctl.experiments.figures`) and writes ``tables.md``, ``results.json``
and ``report.md`` (:mod:`fjctl.experiments.report`).
"""

from .config import Section7Config, Table2Criteria
from .runner import RunCache, RunResult
from .scenarios import (
    Scenario71,
    Scenario72,
    Scenario73,
    scenario_7_1,
    scenario_7_2,
    scenario_7_3,
)

__all__ = [
    "RunCache",
    "RunResult",
    "Scenario71",
    "Scenario72",
    "Scenario73",
    "Section7Config",
    "Table2Criteria",
    "scenario_7_1",
    "scenario_7_2",
    "scenario_7_3",
]
