"""What a simulation run ends with: the response's record, or the error that stopped it.

Shared by the interpreted and the compiled paths of :func:`fjctl.simulate`
(:mod:`fjctl.closedloop.simulation`, :mod:`fjctl.closedloop.compiled`):
:class:`SimulationError` and its messages, the checks of a finished
response (non-finite states or outputs), the record attached to it
(``resp.solver``, ``resp.rhs_calls``, ...), the once-per-process
:class:`PerformanceWarning`, and the driver of a sampled run, whatever steps
its samples.
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from typing import Any

import control as ct
import numpy as np

__all__ = ["FusionError", "PerformanceWarning", "SimulationError"]


class FusionError(RuntimeError):
    """A compiled evaluation differs from the interpreted diagram it came from, or cannot be had.

    Raised by :func:`fjctl.fused.fuse` and :func:`fjctl.simulate`; importable
    as ``fjctl.fused.FusionError``.
    """


class SimulationError(RuntimeError):
    """The run diverged (a state beyond its bound, or non-finite), ran out of budget, or failed.

    Parameters
    ----------
    message : str
        What happened, where and when.
    reason : str
        ``"bound"`` (a state beyond its bound), ``"non-finite"`` (a state
        or output NaN or inf), ``"rhs_calls"`` or ``"wall_time"`` (a
        budget exhausted), or ``"solver"`` (the solver gave up).
    t : float, optional
        Time (s) of the offending state, or reached when a budget ran out.
    state : str, optional
        Name of the offending state (or output), ``"<block>.<label>"``; for
        ``reason="solver"``, the state largest against its scale at ``t``.
    value : float, optional
        Its value at ``t``.
    last_finite : float, optional
        For ``reason="non-finite"``: the last finite value of that state
        the run reached, at ``last_finite_t`` (None if none was recorded).
    last_finite_t : float, optional
        Its time (s): the sample before ``t`` in a sampled run, the step
        before ``t`` for SciPy's solvers, and the start of the last batch of
        steps for a compiled solver (which steps up to 256 times per batch).

    Attributes
    ----------
    reason, t, state, value, last_finite, last_finite_t
        As given.
    """

    def __init__(self, message: str, *, reason: str = "solver", t: float | None = None,
                 state: str | None = None, value: float | None = None,
                 last_finite: float | None = None, last_finite_t: float | None = None) -> None:
        super().__init__(message)
        self.reason, self.t, self.state, self.value = reason, t, state, value
        self.last_finite, self.last_finite_t = last_finite, last_finite_t


def _subsystems(sys: ct.InputOutputSystem) -> list[Any]:
    """The blocks of a diagram (of the diagram a fused system came from), or ``[sys]``."""
    diagram = getattr(sys, "diagram", sys)
    return list(diagram.syslist) if isinstance(diagram, ct.InterconnectedSystem) else [diagram]


def _state_scales(sys: ct.InputOutputSystem) -> np.ndarray:
    parts = []
    for s in _subsystems(sys):
        scale = getattr(getattr(s, "block", None), "state_scale", None)
        parts.append(np.ones(s.nstates) if scale is None else np.asarray(scale, dtype=float))
    return np.concatenate(parts) if parts else np.ones(sys.nstates)


#: Diagrams already warned about (by name and the blocks concerned): once per process.
_WARNED: set[tuple[str, ...]] = set()


def _warn_once(key: tuple[str, ...], message: str) -> None:
    if key not in _WARNED:
        _WARNED.add(key)
        warnings.warn(message, PerformanceWarning, stacklevel=3)


def _blocks_text(names: list[str]) -> str:
    listed = ", ".join(map(repr, names))
    return f"the python-control block{'s' if len(names) > 1 else ''} {listed}"


class PerformanceWarning(UserWarning):
    """A simulation runs (partly) in Python: correct, but many times slower than compiled."""


def _simulate_sampled(
    sys: ct.InputOutputSystem, step: Any, times: np.ndarray, stride: int, x_init: np.ndarray,
    params: dict[str, Any], limits: Any, names: list[str], horizon: float,
    fusion: dict[str, Any], dt: float,
) -> ct.TimeResponseData:
    """The discrete-time branch of :func:`simulate` (:mod:`fjctl.closedloop.sampled`).

    ``step(times, stride, x0, params, limits)`` steps the samples and
    returns ``(resp, steps)``: the interpreted, the fused or the C loop.
    """
    import time

    from ..integrators import IntegrationStopped

    start = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            resp, steps = step(times, stride, x_init, params, limits)
    except IntegrationStopped as exc:
        scales = _state_scales(sys)
        last = None
        if exc.reason == "non-finite":
            last = getattr(exc, "last", None) or _sample_before(step, times, x_init, params,
                                                                 exc.t)
        raise _stopped_error(sys, exc, names, horizon, [], scales, last) from exc
    wall = time.perf_counter() - start
    _check_finite(sys, resp)
    resp.plot_inputs = False
    resp.solver = {
        "method": "discrete", "dt": dt, "stride": stride,
        "compiled": "reason" not in fusion,
        "fusion": fusion, "max_rhs_calls": limits.max_rhs_calls,
        "max_wall_time": limits.max_wall_time,
        "state_bounds": {
            name: float(b) for name, b in zip(names, limits.bound_vector(sys.nstates), strict=True)
            if np.isfinite(b)
        },
    }
    resp.rhs_calls = steps
    resp.jac_calls = 0
    resp.fused = "reason" not in fusion
    resp.wall_time = wall
    from ..consistency import check_loop_consistency

    # the innovation test of every discrete EKF (warns when one is inconsistent)
    resp.consistency = check_loop_consistency(resp, sys)
    return resp


def _worst_state(solvers: list[Any], names: list[str], scales: np.ndarray) -> int | None:
    """Index of the last solver's largest state against its scale (None if unknown)."""
    y = np.asarray(getattr(solvers[-1], "y", np.zeros(0)) if solvers else [], dtype=float)
    if y.size == 0 or y.size != len(names):
        return None
    ratio = np.abs(y) / scales
    ratio[~np.isfinite(ratio)] = np.inf
    return int(np.argmax(ratio))


def _largest_state(solvers: list[Any], names: list[str], scales: np.ndarray) -> str:
    """`` at t = ...; largest state ...`` from the last solver's state, or ``""``."""
    if not solvers:
        return ""
    solver = solvers[-1]
    i = _worst_state(solvers, names, scales)
    if i is None:
        return f" (at t = {float(solver.t):.6g} s)"
    y = np.asarray(solver.y, dtype=float)
    return (f" (at t = {float(solver.t):.6g} s; largest state against its scale: "
            f"{names[i]} = {y[i]:.6g}, scale {scales[i]:.3g})")


def _sample_before(
    step: Any, times: np.ndarray, x_init: np.ndarray, params: dict[str, Any], t_bad: float,
) -> tuple[float, np.ndarray] | None:
    """``(t, x)`` at the sample before ``t_bad``, stepped again from ``x_init`` by ``step``.

    The sampled loop is deterministic (the same evaluations in the same
    order give the same state to the bit), so stepping the samples before
    ``t_bad`` again, without budgets and recording only the last, gives the
    state the failed run held there.  Paid only by a run that went
    non-finite; None if that stepping fails.
    """
    from ..integrators import IntegrationLimits

    j = int(np.searchsorted(times, t_bad))
    if not 1 <= j < times.size or float(times[j]) != t_bad:
        return None
    head = times[:j]
    stride = max(j - 1, 1)  # records samples 0 and j - 1
    try:
        with np.errstate(all="ignore"):
            resp, _ = step(head, stride, x_init, params, IntegrationLimits())
    except Exception:  # noqa: BLE001 - a diagnosis only; the run has failed already
        return None
    return float(resp.time[-1]), np.asarray(resp.states[:, -1], dtype=float)


def _stopped_error(
    sys: ct.InputOutputSystem, exc: Any, names: list[str], horizon: float,
    solvers: list[Any], scales: np.ndarray, last: tuple[float, np.ndarray] | None = None,
) -> SimulationError:
    """The :class:`SimulationError` for an ``IntegrationStopped``.

    ``last`` is ``(t, x)``, the last accepted state before the stop, if known.
    """
    message = _stopped_message(sys, exc, names, horizon, solvers, scales, last)
    if exc.reason not in ("bound", "non-finite"):
        return SimulationError(message, reason=exc.reason, t=exc.t)
    last_value = last_t = None
    if exc.reason == "non-finite" and last is not None and np.isfinite(last[1][exc.index]):
        last_t, last_value = float(last[0]), float(last[1][exc.index])
    return SimulationError(message, reason=exc.reason, t=exc.t, state=names[exc.index],
                           value=exc.value, last_finite=last_value, last_finite_t=last_t)


def _stopped_message(
    sys: ct.InputOutputSystem, exc: Any, names: list[str], horizon: float,
    solvers: list[Any], scales: np.ndarray, last: tuple[float, np.ndarray] | None = None,
) -> str:
    """The :class:`SimulationError` message for an ``IntegrationStopped``."""
    if exc.reason in ("bound", "non-finite"):
        name = names[exc.index]
        block, label = name.split(".", 1) if "." in name else (sys.name, name)
        if exc.reason == "non-finite":
            if last is not None and np.isfinite(last[1][exc.index]):
                before = (f"; last finite value {last[1][exc.index]:.6g} "
                          f"at t = {last[0]:.6g} s")
            else:
                before = "; no finite value of it recorded before"
            return (f"{sys.name}: state {label!r} of block {block!r} is non-finite "
                    f"({exc.value}) at t = {exc.t:.6g} s{before}")
        return (f"{sys.name}: diverging: state {label!r} of block {block!r} = {exc.value:.6g} "
                f"exceeds its bound {exc.bound:.6g} at t = {exc.t:.6g} s "
                "(bounds: the blocks' state_bound, or simulate(..., bounds=...))")
    where = _largest_state(solvers, names, scales)
    if exc.reason == "rhs_calls":
        return (f"{sys.name}: budget of right-hand-side calls exhausted: {int(exc.used)} "
                "evaluations (finite-difference Jacobians' included) "
                f"(SolverSettings.max_rhs_calls = {int(exc.limit)}) by t = {exc.t:.6g} s of "
                f"{horizon:.6g} s{where}")
    return (f"{sys.name}: wall-time budget exhausted: {exc.used:.3g} s "
            f"(SolverSettings.max_wall_time = {exc.limit:.3g} s) by t = {exc.t:.6g} s of "
            f"{horizon:.6g} s{where}")


def _check_finite(sys: ct.InputOutputSystem, resp: ct.TimeResponseData) -> None:
    """Raise :class:`SimulationError` at the first sample with a non-finite state or output."""
    bad = ~np.all(np.isfinite(resp.states), axis=0) | ~np.all(np.isfinite(resp.outputs), axis=0)
    if np.any(bad):
        k = int(np.argmax(bad))
        t_bad = float(resp.time[k])
        values = np.concatenate([resp.states, resp.outputs])
        labels = list(resp.state_labels) + list(resp.output_labels)
        rows = [i for i in range(len(labels)) if not np.isfinite(values[i, k])]
        first = rows[0]
        if k > 0:
            before = (f"; last finite value of {labels[first]}: {values[first, k - 1]:.6g} at "
                      f"t = {float(resp.time[k - 1]):.6g} s")
            last_value, last_t = float(values[first, k - 1]), float(resp.time[k - 1])
        else:
            before, last_value, last_t = "", None, None
        raise SimulationError(
            f"{sys.name}: non-finite state or output from t = {t_bad:.6g} s "
            f"({', '.join(labels[i] for i in rows[:6])}){before}",
            reason="non-finite", t=t_bad, state=labels[first], value=float(values[first, k]),
            last_finite=last_value, last_finite_t=last_t,
        )


def _finish(
    sys: ct.InputOutputSystem, resp: ct.TimeResponseData, method: str,
    settings: Any, calls: int, jac_calls: int, fused: bool, wall: float,
    compiled: bool = False, record: Mapping[str, Any] | None = None,
) -> ct.TimeResponseData:
    """Check a response for non-finite values and attach the run's record.

    ``settings`` is the run's :class:`fjctl.closedloop.SolverSettings`.

    ``resp.solver`` holds the settings as used: the effective ``rtol``
    (SciPy's ``validate_tol`` and the compiled solvers raise it to
    ``100 eps``) and the entries of ``record`` (budgets, bounds).
    """
    _check_finite(sys, resp)
    used = settings.kwargs()
    used["rtol"] = max(float(settings.rtol), 100 * float(np.finfo(float).eps))
    # A closed loop has no inputs, and python-control's plot() would ask
    # for their axes (TimeResponseData.plot_inputs) and fail.
    resp.plot_inputs = resp.ninputs > 0
    resp.solver = {"method": method, **used, "atol_scaled_per_state": True,
                   "compiled": compiled, **(record or {})}
    resp.rhs_calls = calls
    resp.jac_calls = jac_calls
    resp.fused = fused
    resp.wall_time = wall
    from ..consistency import check_loop_consistency

    # the innovation test of every continuous EKF, at its sensor's readings
    resp.consistency = check_loop_consistency(resp, sys)
    return resp
