"""The C path of :func:`fjctl.simulate`.

A loop whose blocks all have C emitters (:mod:`fjctl.ccore.emitters`) is
compiled to one C translation unit (:func:`fjctl.ccore.diagram.compile_diagram`,
cached on disk by the hash of its source).  A continuous-time loop is
integrated over the whole horizon in C by the ports of SciPy's RK45 and BDF
(:mod:`fjctl.ccore.run`); a sampled one (every block at ``dt = Ts``) is
stepped sample by sample in C (:mod:`fjctl.ccore.stepping`).
Before integrating, the compiled evaluation is compared with the interpreted
one at the initial state and the simulated parameters: a compiled result is
never returned unchecked.

:func:`c_obstacle` says why a loop cannot take this path (no C compiler, a
block without C), in words for ``resp.solver``.
"""

from __future__ import annotations

import threading
import time
import warnings
import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import control as ct
import numpy as np

from ._outcome import (
    FusionError,
    SimulationError,
    _blocks_text,
    _finish,
    _simulate_sampled,
    _state_scales,
    _stopped_error,
    _warn_once,
)

__all__ = ["CMismatch", "CRun", "CSolverFailure", "c_obstacle", "compiled_loop",
           "fusion_record", "run_in_c", "simulate_in_c", "simulate_sampled_in_c"]

#: Compiled diagrams by the diagram object, for repeated simulations of one loop.
_COMPILED: weakref.WeakKeyDictionary[Any, Any] = weakref.WeakKeyDictionary()
_WARNED: set[str] = set()


class CMismatch(RuntimeError):
    """The C evaluation of a loop differs from the interpreted one."""


class CSolverFailure(RuntimeError):
    """The C integrator's step size collapsed (SciPy's "step size too small").

    Parameters
    ----------
    message : str
    t : float
        Time reached (s).

    Attributes
    ----------
    t : float
        Time reached (s).
    """

    def __init__(self, message: str, t: float) -> None:
        super().__init__(message)
        self.t = t


def _blocks(sys: ct.InputOutputSystem) -> list[Any]:
    return list(sys.syslist) if isinstance(sys, ct.InterconnectedSystem) else [sys]


def c_obstacle(sys: ct.InputOutputSystem) -> str | None:
    """Why ``sys`` cannot be simulated in C, or None when it can.

    Parameters
    ----------
    sys : control.InputOutputSystem

    Returns
    -------
    str or None
    """
    from ..ccore.compiler import CompilerError, find_compiler
    from ..ccore.diagram import is_discrete

    # Blocks without C are called back into Python from the C loop
    # (fjctl.ccore.python_blocks); python_blocks() names them.
    if sys.dt and not is_discrete(sys):
        return "a discrete-time loop without a sampling period"
    if sys.ninputs or not sys.nstates:
        return "a system with inputs or without states"
    try:
        compiler = find_compiler()
    except CompilerError as exc:
        raise CompilerError(f"simulate: {exc}") from exc
    if compiler is None:
        message = ("simulate: no C compiler found, so loops run without the C core "
                   "(slower); set $CC, install gcc or clang, or 'pip install ziglang'")
        if message not in _WARNED:
            _WARNED.add(message)
            warnings.warn(message, stacklevel=3)
        return "no C compiler"
    return None


def fusion_record(sys: ct.InputOutputSystem, compiled: Any) -> dict[str, Any]:
    """``resp.solver["fusion"]`` of a loop run in C: which blocks ran how.

    Warns once per loop and set of blocks when some are called back into
    Python (they cost a Python call at every evaluation).

    Parameters
    ----------
    sys : control.InputOutputSystem
    compiled : fjctl.ccore.diagram.CDiagram

    Returns
    -------
    dict
        ``"compiled"`` (fjctl's blocks in C), ``"linear"`` (python-control
        linear blocks, as C matrices), ``"python"`` (called back into
        Python), ``"python_states"``, ``"cached"`` and ``"backend": "c"``.
    """

    python = compiled.python_blocks
    linear = [b.name for b in _blocks(sys)
              if isinstance(b, (ct.StateSpace, ct.TransferFunction))]
    if python:
        _warn_once(
            (sys.name, *python),
            f"simulate: in {sys.name!r}, {_blocks_text(python)} fjctl cannot "
            "compile: the compiled loop calls it in Python at every evaluation "
            "(resp.solver['fusion'] lists what runs how)")
    return {
        "compiled": [b.name for b in _blocks(sys) if b.name not in python + linear],
        "linear": linear,
        "python": python,
        "python_states": sum(b.nstates for b in _blocks(sys) if b.name in python),
        "cached": not compiled.library.compiled,
        "backend": "c",
    }


def compiled_loop(sys: ct.InputOutputSystem) -> Any:
    """The compiled C of ``sys``, built once per diagram object.

    Parameters
    ----------
    sys : control.InputOutputSystem

    Returns
    -------
    fjctl.ccore.diagram.CDiagram
    """
    from ..ccore.diagram import compile_diagram, is_discrete

    compiled = _COMPILED.get(sys)
    if compiled is None and is_discrete(sys):
        # stepped by the diagram's own loop: no integrators to build
        compiled = compile_diagram(sys, check=False, python_blocks=True)
        compiled.hold_diagram_weakly()  # the cache's value must not keep its key alive
        _COMPILED[sys] = compiled
    if compiled is None:
        from ..ccore.run import integrator_library

        # On a machine's first simulation the integrators (compiled once per
        # machine) build in a thread beside the diagram: the compiler runs
        # in its own process, so the two use both cores.
        integrators = threading.Thread(target=_quietly, args=(integrator_library,), daemon=True)
        integrators.start()
        try:
            # The check at the simulated state and parameters follows in run_in_c.
            compiled = compile_diagram(sys, check=False, python_blocks=True)
        finally:
            integrators.join()
        compiled.hold_diagram_weakly()
        _COMPILED[sys] = compiled
    return compiled


def _quietly(build: Any) -> None:
    """Call ``build``; a failure shows again where its result is needed."""
    try:
        build()
    except Exception:  # noqa: BLE001 - integrate() calls it again and raises there
        pass


@dataclass(frozen=True)
class CRun:
    """A finished C integration: what :func:`fjctl.simulate` reports of it.

    Attributes
    ----------
    response : control.TimeResponseData
        States and outputs at the times reached.
    rhs_calls, jac_calls : int
        Right-hand-side evaluations (finite-difference Jacobians' included)
        and Jacobian evaluations.
    wall_time : float
        Seconds in the C integration.
    record : dict
        Entries for ``resp.solver`` (backend, compiler, library, steps).
    stop : IntegrationStopped or None
        The limit that stopped the run, if one did.
    t_last, last_value : float
        Time of the last accepted state inside its bounds, and the value the
        offending state had there (NaN when none).
    x_stop : ndarray or None
        The last accepted state (where a budget stopped the run).
    """

    response: ct.TimeResponseData
    rhs_calls: int
    jac_calls: int
    wall_time: float
    record: dict[str, Any]
    stop: Any = None
    t_last: float = float("nan")
    last_value: float = float("nan")
    x_stop: np.ndarray | None = None


def run_in_c(
    sys: ct.InputOutputSystem,
    t_eval: np.ndarray,
    x_init: np.ndarray,
    params: Mapping[str, Any] | None,
    *,
    method: str,
    rtol: float,
    atol: np.ndarray,
    max_step: float,
    state_bound: np.ndarray,
    max_rhs_calls: int,
    max_wall_time: float | None = None,
) -> CRun:
    """Integrate ``sys`` from ``x_init`` over ``t_eval`` in C.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A loop :func:`c_obstacle` accepts.
    t_eval : ndarray
        Output times; the first is the initial time.
    x_init : ndarray
    params : dict, optional
        Checked parameter overrides.
    method : {"RK45", "BDF"}
    rtol : float
    atol : ndarray
        Absolute tolerance per state.
    max_step : float
    state_bound : ndarray
        Divergence bounds per state.
    max_rhs_calls : int
        Budget of right-hand-side calls (finite-difference Jacobians' included).
    max_wall_time : float, optional
        Wall-time budget (s) of the integration.

    Returns
    -------
    CRun
        ``stop`` holds an :class:`fjctl.integrators.IntegrationStopped` when a
        limit stopped the run (the response then covers the times reached).

    Raises
    ------
    CMismatch
        If the compiled evaluation differs from the interpreted one at
        ``x_init`` (by more than :data:`fjctl.ccore.diagram.CHECK_RTOL`).
    CSolverFailure
        If the integrator's step size collapses.
    """
    from ..ccore.diagram import CHECK_RTOL
    from ..ccore.run import integrate, jacobian_pattern, outputs
    from ..integrators.limits import IntegrationStopped

    build_start = time.perf_counter()
    compiled = compiled_loop(sys)
    theta = compiled.pack(params)
    error = compiled.compare(float(t_eval[0]), x_init, (), params)
    if not error <= CHECK_RTOL:
        raise CMismatch(
            f"simulate: the C evaluation of {sys.name!r} differs from the interpreted one at "
            f"the initial state: relative error {error:.3g} > {CHECK_RTOL:g}")
    pattern = (jacobian_pattern(compiled, float(t_eval[0]), x_init, theta)
               if method == "BDF" else None)
    start = time.perf_counter()
    result = integrate(compiled, t_eval, x_init, theta, method=method, rtol=rtol, atol=atol,
                       max_step=max_step, bound=state_bound, max_rhs=max_rhs_calls,
                       pattern=pattern, max_wall_time=max_wall_time)
    wall = time.perf_counter() - start
    times = t_eval[: result.n_eval]
    y = outputs(compiled, times, result.x, theta)
    stop = None
    if result.status == "out_of_bounds":
        stop = IntegrationStopped("bound", result.t, index=result.index, value=result.value,
                                  bound=float(state_bound[result.index]))
    elif result.status == "non_finite":
        stop = IntegrationStopped("non-finite", result.t, index=result.index,
                                  value=result.value)
    elif result.status == "budget":
        calls = result.stats["n_rhs"] + result.stats["n_jac_rhs"]
        stop = IntegrationStopped("rhs_calls", result.t, used=calls, limit=max_rhs_calls)
    elif result.status == "wall_time":
        stop = IntegrationStopped("wall_time", result.t, used=time.perf_counter() - start,
                                  limit=float(max_wall_time or 0.0))
    elif result.status != "success":
        raise CSolverFailure(f"Required step size is less than spacing between numbers "
                             f"(C {method}: {result.status} at t = {result.t:.6g} s)", result.t)
    response = ct.TimeResponseData(
        times, y, result.x, np.zeros((0, times.size)), params=dict(params or {}),
        issiso=False, output_labels=sys.output_labels, input_labels=sys.input_labels,
        state_labels=sys.state_labels, sysname=sys.name,
        title="Input/output response for " + sys.name, return_x=True,
        success=stop is None, message=result.status)
    from ..ccore.compiler import describe, find_compiler

    record = {
        "fusion": fusion_record(sys, compiled),
        "backend": "c",
        "compiler": describe(find_compiler()),
        "library": str(compiled.library.path),
        "build_time": start - build_start,
        "steps": result.stats["n_steps"],
        "rejected_steps": result.stats["n_rejected"],
        "lu_decompositions": result.stats["n_lu"],
        # finite-difference Jacobians: part of rhs_calls, as SciPy's own would be
        "jacobian_rhs_calls": result.stats["n_jac_rhs"],
    }
    calls = result.stats["n_rhs"] + result.stats["n_jac_rhs"]
    return CRun(response, calls, result.stats["n_jac"], wall, record, stop, result.t_last,
                result.last_value, result.x_stop)


def simulate_in_c(
    sys: ct.InputOutputSystem,
    t_eval: np.ndarray,
    x_init: np.ndarray,
    params: Mapping[str, Any] | None,
    settings: Any,
    method: str,
    state_bound: np.ndarray,
    names: list[str],
) -> ct.TimeResponseData:
    """:func:`fjctl.simulate`'s C path: integrate, check, and record the run.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A loop :func:`c_obstacle` accepts.
    t_eval : ndarray
    x_init : ndarray
    params : dict, optional
    settings : fjctl.closedloop.SolverSettings
    method : {"RK45", "BDF"}
    state_bound : ndarray
    names : list of str
        ``"<block>.<label>"`` of every state.

    Returns
    -------
    control.TimeResponseData
        As :func:`fjctl.simulate` returns it; ``resp.solver["backend"]`` is
        ``"c"``.

    Raises
    ------
    SimulationError
        When the run leaves a bound, turns non-finite, exhausts its budget
        of right-hand-side calls or its step size collapses.
    fjctl.fused.FusionError
        If the C evaluation differs from the interpreted one at ``x_init``.
    """

    horizon = float(t_eval[-1] - t_eval[0])
    max_calls, max_wall = settings.budgets(horizon)
    scales = _state_scales(sys)
    try:
        run = run_in_c(sys, t_eval, x_init, params, method=method, rtol=settings.rtol,
                       atol=settings.atol * scales, max_step=settings.max_step,
                       state_bound=state_bound, max_rhs_calls=max_calls,
                       max_wall_time=max_wall)
    except CMismatch as exc:

        raise FusionError(str(exc)) from exc
    except CSolverFailure as exc:
        raise SimulationError(f"{sys.name}: {exc}", reason="solver", t=exc.t) from exc
    if run.stop is not None:
        stop = run.stop
        last = None
        if stop.index >= 0 and np.isfinite(run.last_value):
            state = np.full(x_init.size, np.nan)
            state[stop.index] = run.last_value
            last = (run.t_last, state)
        # the last accepted state, as a SciPy solver would hold it, for the message
        where = ([SimpleNamespace(t=stop.t, y=run.x_stop)]
                 if run.x_stop is not None and stop.reason in ("rhs_calls", "wall_time")
                 else [])
        raise _stopped_error(sys, stop, names, horizon, where, scales, last)
    record = {
        **run.record,
        "max_rhs_calls": max_calls,
        "max_wall_time": max_wall,
        "state_bounds": {
            name: float(b) for name, b in zip(names, state_bound, strict=True) if np.isfinite(b)
        },
    }
    return _finish(sys, run.response, method, settings, run.rhs_calls, run.jac_calls, True,
                       run.wall_time, True, record)


def simulate_sampled_in_c(
    sys: ct.InputOutputSystem,
    times: np.ndarray,
    stride: int,
    x_init: np.ndarray,
    params: Mapping[str, Any],
    settings: Any,
    state_bound: np.ndarray,
    names: list[str],
) -> ct.TimeResponseData:
    """The discrete-time branch of :func:`fjctl.simulate`, stepped in C.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A sampled loop :func:`c_obstacle` accepts.
    times : ndarray
        Every sample time of the run.
    stride : int
        Record every ``stride``-th sample.
    x_init : ndarray
    params : dict
        Checked parameter overrides.
    settings : fjctl.closedloop.SolverSettings
        For the budgets (``max_rhs_calls`` counts samples).
    state_bound : ndarray
        Divergence bounds per state.
    names : list of str
        The states' names, for messages.

    Returns
    -------
    control.TimeResponseData
        As the interpreted branch's, with ``resp.solver["backend"] == "c"``.

    Raises
    ------
    fjctl.fused.FusionError
        If the C evaluation differs from the interpreted one at ``x_init``.
    fjctl.SimulationError
        For a state outside its bound or not finite, or a budget exhausted.
    """
    from ..ccore.compiler import describe, find_compiler
    from ..ccore.diagram import CHECK_RTOL
    from ..ccore.stepping import step_c
    from ..integrators import IntegrationLimits

    build_start = time.perf_counter()
    compiled = compiled_loop(sys)
    error = compiled.compare(float(times[0]), x_init, (), params)
    if not error <= CHECK_RTOL:

        raise FusionError(
            f"simulate: the C evaluation of {sys.name!r} differs from the interpreted one at "
            f"the initial state: relative error {error:.3g} > {CHECK_RTOL:g}")
    built = time.perf_counter()
    horizon = float(times[-1] - times[0])
    limits = IntegrationLimits(state_bound, *settings.budgets(horizon))
    fusion = fusion_record(sys, compiled)

    def step(times: np.ndarray, stride: int, x0: np.ndarray, params: dict[str, Any],
             limits: Any) -> tuple[ct.TimeResponseData, int]:
        return step_c(sys, compiled, times, stride, x0, params, limits)

    resp = _simulate_sampled(sys, step, times, stride, x_init, dict(params), limits, names,
                                 horizon, fusion, float(sys.dt))
    resp.solver.update({
        "backend": "c", "compiler": describe(find_compiler()),
        "library": str(compiled.library.path), "build_time": built - build_start,
    })
    return resp
