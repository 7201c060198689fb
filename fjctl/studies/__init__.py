r"""Studies at scale: Monte Carlo robustness and gain/sampling sweeps on Dask.

A study runs one scenario (:mod:`fjctl.studies.scenario`) for several
controllers over a parameter space (:mod:`fjctl.studies.space`: grids and
distributions over the plant's model scales, a payload, the disturbance,
the gains and the sampling period), measures every run
(:data:`METRICS`), records how it ended (:data:`STATUSES`: ``"ok"``,
``"lost_tracking"`` against a nominal run per controller, ``"diverged"``,
``"failed"``), and collects one table row per run
(:mod:`fjctl.studies.results`), with plots (:mod:`fjctl.studies.plots`).
:func:`run_study` runs it on Dask workers (:mod:`fjctl.studies.engine`);
``fjctl study SPEC.toml`` does the same from a spec file
(:mod:`fjctl.studies.spec`).

Examples
--------
>>> from fjctl import studies
>>> spec = studies.StudySpec(
...     name="payload", controllers=["smc", "smc_rbf"], samples=4, seed=1,
...     space={"payload": studies.Uniform(0.0, 2.0)},
...     settings={"horizon": 2.0, "t_on": 1.2, "Ts": 2e-4})
>>> spec.n_runs
8
"""

from .engine import StudyResult, run_study
from .scenario import CONTROLLER_LABELS, CONTROLLERS, METRICS, STATUSES, ScenarioSettings
from .space import PARAMETERS, Choice, Grid, LogUniform, Normal, Space, Uniform
from .spec import SPECS, StudySpec

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_LABELS",
    "METRICS",
    "PARAMETERS",
    "SPECS",
    "STATUSES",
    "Choice",
    "Grid",
    "LogUniform",
    "Normal",
    "ScenarioSettings",
    "Space",
    "StudyResult",
    "StudySpec",
    "Uniform",
    "run_study",
]
