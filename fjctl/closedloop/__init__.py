"""The closed loop of Figure 2 and its simulation.

:mod:`fjctl.closedloop.wiring` builds the diagram (:func:`closed_loop`, with
python-control's connections checked by :func:`checked_connections`) and
its initial state (:func:`closed_loop_x0`); :mod:`fjctl.closedloop.simulation`
runs it (:func:`simulate`, :class:`SolverSettings`, :class:`SimulationError`)
and reads its signals (:func:`signal`).  The names are re-exported here.
"""

from .simulation import (
    PerformanceWarning,
    SimulationError,
    SolverSettings,
    kinks_per_second,
    signal,
    simulate,
)
from .wiring import (
    check_timebases,
    checked_connections,
    checked_params,
    closed_loop,
    closed_loop_x0,
    interconnect,
    signal_labels,
)

__all__ = [
    "PerformanceWarning",
    "SimulationError",
    "SolverSettings",
    "check_timebases",
    "checked_connections",
    "checked_params",
    "closed_loop",
    "closed_loop_x0",
    "interconnect",
    "kinks_per_second",
    "signal",
    "signal_labels",
    "simulate",
]
