"""The closed loop of Figure 2 and its simulation.

:mod:`fjctl.closedloop.wiring` builds the diagram (:func:`closed_loop`) and
its initial state (:func:`closed_loop_x0`); :mod:`fjctl.closedloop.simulation`
runs it (:func:`simulate`, :class:`SolverSettings`, :class:`SimulationError`)
and reads its signals (:func:`signal`).  The names are re-exported here.
"""

from .simulation import SimulationError, SolverSettings, kinks_per_second, signal, simulate
from .wiring import closed_loop, closed_loop_x0

__all__ = [
    "SimulationError",
    "SolverSettings",
    "closed_loop",
    "closed_loop_x0",
    "kinks_per_second",
    "signal",
    "simulate",
]
