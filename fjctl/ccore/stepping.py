"""Stepping a discrete-time (sampled-data) diagram in C, sample by sample.

A sampled loop (every block discrete at ``dt = Ts``, :mod:`fjctl.digital`)
has no differential equation: its state at the next sample is a function
of the state and time now, ``x[k+1] = F(t_k, x[k])``, its outputs ``y[k] =
G(t_k, x[k])`` (python-control's convention; the sampled plant integrates
the continuous robot inside ``F``).  The translation unit of such a diagram
(:func:`fjctl.ccore.diagram.compile_diagram`) exports

``int fjctl_step_samples(const double *times, long n_samples, long stride,
double *x, double *x_last, const double *theta, const double *bound, double
*states, double *outputs, long k0, long max_steps, long *k_out, long
*index_out)``

which runs the samples ``k0, k0 + 1, ...`` with one evaluation of the
diagram each (``fj_diagram_eval``: the outputs at ``t_k`` and the next
state), records every ``stride``-th sample's state (before the step) and
outputs in the row-major ``states`` ``(nx, M)`` and ``outputs`` ``(ny, M)``
(a signal per row), ``M = (N - 1) // stride + 1``, checks each new state against ``bound``
(``|x_i| <= bound_i``; a non-finite entry is outside any bound) and
returns ``FINISHED`` (1) after the last sample, ``RUNNING`` (0) after
``max_steps`` samples, or ``OUT_OF_BOUNDS`` (-2) with ``*k_out`` the
sample whose state is outside, ``*index_out`` its entry, ``x`` that state
and ``x_last`` the state of the sample before.  It is the loop of
:func:`fjctl.integrators.stepping.step_samples` and of
:func:`fjctl.closedloop.sampled.step_interpreted` in C: the same
evaluations in the same order, the same recording and the same stops.

:func:`step_samples` calls it once; :func:`step_c` runs a whole simulation
in chunks with the wall-time budget checked between them, as
:func:`fjctl.closedloop.sampled.step_fused` does, and returns the same
response as :func:`~fjctl.closedloop.sampled.step_interpreted`;
:func:`simulate_sampled` is the ``fjctl.simulate`` of a sampled loop
stepped in C.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from .diagram import CDiagram, compile_diagram, is_discrete

__all__ = ["FINISHED", "OUT_OF_BOUNDS", "RUNNING", "StepResult", "simulate_sampled", "step_c",
           "step_samples"]

#: Status of ``fjctl_step_samples``: ``max_steps`` samples stepped, more to go.
RUNNING = 0
#: The last sample is recorded.
FINISHED = 1
#: A new state is outside its bound or not finite.
OUT_OF_BOUNDS = -2

#: Samples per call of the C loop in :func:`step_c`: the wall-time budget is
#: checked between calls, as :func:`fjctl.closedloop.sampled.step_fused` does.
CHUNK = 1024


@dataclass(frozen=True)
class StepResult:
    """What one call of ``fjctl_step_samples`` reports.

    Attributes
    ----------
    status : int
        :data:`FINISHED`, :data:`RUNNING` or :data:`OUT_OF_BOUNDS`.
    k : int
        The next sample to step (``x`` holds its state); for
        :data:`OUT_OF_BOUNDS`, the sample whose state is outside.
    index : int
        For :data:`OUT_OF_BOUNDS`, the first offending entry of the state; -1
        otherwise.
    """

    status: int
    k: int
    index: int


def _double(ffi: Any, array: np.ndarray) -> Any:
    return ffi.cast("double *", array.ctypes.data)


def _check_array(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    if not isinstance(value, np.ndarray) or value.dtype != np.float64 \
            or not value.flags.c_contiguous or value.shape != shape:
        raise TypeError(f"{name} must be a C-contiguous float64 array of shape {shape}, got "
                        f"{type(value).__name__} {getattr(value, 'shape', '')}")
    return value


def step_samples(
    compiled: CDiagram, times: np.ndarray, stride: int, x: np.ndarray, x_last: np.ndarray,
    theta: np.ndarray, bound: np.ndarray, states: np.ndarray, outputs: np.ndarray, k0: int,
    max_steps: int,
) -> StepResult:
    """One call of the diagram's ``fjctl_step_samples`` (see the module notes).

    Parameters
    ----------
    compiled : CDiagram
        A discrete diagram compiled by :func:`fjctl.ccore.diagram.compile_diagram`.
    times : ndarray, shape (N,)
        Every sample time of the run.
    stride : int
        Record every ``stride``-th sample (>= 1).
    x : ndarray, shape (nx,)
        The state at sample ``k0``; updated in place.
    x_last : ndarray, shape (nx,)
        Filled with the state of the sample before the one ``x`` holds on return.
    theta : ndarray
        The flat parameters (:meth:`CDiagram.pack`).
    bound : ndarray, shape (nx,)
        Bounds on ``|x|`` (``inf``: none).
    states, outputs : ndarray, shape (nx, M) and (ny, M)
        The recording, ``M = (N - 1) // stride + 1``; filled in place.
    k0 : int
        First sample to step, ``0 <= k0 <= N``.
    max_steps : int
        Most samples to step in this call (>= 0).

    Returns
    -------
    StepResult

    Raises
    ------
    TypeError
        For a diagram that is not discrete, or arrays that are not C-contiguous
        float64 of the shapes above.
    ValueError
        For ``stride < 1``, ``k0`` outside ``[0, N]``, ``max_steps < 0`` or an
        empty ``times``.
    """
    if not is_discrete(compiled.diagram):
        raise TypeError(f"diagram {compiled.diagram.name!r} is not discrete-time (dt > 0)")
    nx, ny = compiled.nstates, compiled.noutputs
    n_samples = int(np.size(times))
    if n_samples == 0:
        raise ValueError("times must hold at least one sample time")
    if int(stride) < 1 or int(max_steps) < 0 or not 0 <= int(k0) <= n_samples:
        raise ValueError(f"need stride >= 1, max_steps >= 0 and 0 <= k0 <= {n_samples}, got "
                         f"stride={stride}, max_steps={max_steps}, k0={k0}")
    columns = (n_samples - 1) // int(stride) + 1
    _check_array(times, "times", (n_samples,))
    for name, value, shape in (("x", x, (nx,)), ("x_last", x_last, (nx,)),
                               ("theta", theta, (compiled.layout.n_params,)),
                               ("bound", bound, (nx,)), ("states", states, (nx, columns)),
                               ("outputs", outputs, (ny, columns))):
        _check_array(value, name, shape)
    ffi = compiled.library.ffi
    k_out = ffi.new("long *")
    index_out = ffi.new("long *")
    status = compiled.library.lib.fjctl_step_samples(
        _double(ffi, times), n_samples, int(stride), _double(ffi, x), _double(ffi, x_last),
        _double(ffi, theta), _double(ffi, bound), _double(ffi, states), _double(ffi, outputs),
        int(k0), int(max_steps), k_out, index_out)
    compiled.raise_pending()
    return StepResult(int(status), int(k_out[0]), int(index_out[0]))


def step_c(
    sys: ct.InputOutputSystem, compiled: CDiagram, times: np.ndarray, stride: int,
    x0: np.ndarray, params: Mapping[str, Any], limits: Any,
) -> tuple[ct.TimeResponseData, int]:
    """Step a discrete loop in C from ``x0`` over ``times``, recording every ``stride``-th sample.

    The arguments and the result of
    :func:`fjctl.closedloop.sampled.step_interpreted` (and
    :func:`~fjctl.closedloop.sampled.step_fused`), with the diagram
    compiled to C: the samples are stepped by ``fjctl_step_samples``,
    :data:`CHUNK` at a time, with the budgets of ``limits`` checked in
    between, and a state outside its bound raises the same
    :class:`fjctl.integrators.IntegrationStopped` at the same sample as
    the Python loop; the exception also carries ``last``, ``(t, x)`` of the
    sample before (its last finite state).

    Parameters
    ----------
    sys : control.InputOutputSystem
        The discrete-time diagram (named in the response).
    compiled : CDiagram
        ``sys`` compiled (:func:`fjctl.ccore.diagram.compile_diagram`).
    times : ndarray
        Every sample time of the run (:func:`fjctl.closedloop.sampled.sample_times`).
    stride : int
        Record every ``stride``-th sample.
    x0 : ndarray
        State at ``times[0]``.
    params : dict
        Parameter overrides (prefixed keys).
    limits : fjctl.integrators.IntegrationLimits
        State bounds and the budgets (``max_rhs_calls`` counts samples).

    Returns
    -------
    resp : control.TimeResponseData
        The recorded samples.
    steps : int
        Samples stepped.

    Raises
    ------
    fjctl.integrators.IntegrationStopped
        For a state outside its bound or not finite, or a budget exhausted.
    """
    from ..closedloop.sampled import _response
    from ..integrators.limits import IntegrationStopped

    theta = compiled.pack(dict(params))
    times = np.ascontiguousarray(times, dtype=float)
    kept = np.arange(0, times.size, stride)
    # one signal per row, as the C loop writes them (see fjctl_step_samples)
    states = np.empty((sys.nstates, kept.size))
    outputs = np.empty((sys.noutputs, kept.size))
    x = np.array(x0, dtype=float)
    x_last = x.copy()
    bound = np.ascontiguousarray(limits.bound_vector(sys.nstates), dtype=float)
    start = time.perf_counter()
    k = 0
    while True:
        result = step_samples(compiled, times, stride, x, x_last, theta, bound, states, outputs,
                              k, CHUNK)
        k = result.k
        if result.status == RUNNING:
            # as the Python loop after sample k - 1: at its time, k evaluations made
            limits.check_budgets(float(times[k - 1]), k, time.perf_counter() - start)
            continue
        if result.status == OUT_OF_BOUNDS:
            try:
                limits.check_state(float(times[k]), x)
            except IntegrationStopped as exc:
                exc.last = (float(times[k - 1]), x_last.copy())  # type: ignore[attr-defined]
                raise
            raise RuntimeError(  # pragma: no cover - the C and Python checks agree
                f"the C stepping loop stopped on state {result.index} at t = {times[k]} s, "
                "which the state bounds accept")
        break
    return _response(sys, times[kept], states, outputs, dict(params)), times.size


def simulate_sampled(
    sys: ct.InputOutputSystem, T: Any, *, params: Mapping[str, Any] | None = None,
    x0: Any = None, rate: Any = None, limits: Any = None,
    compiled: CDiagram | None = None,
) -> ct.TimeResponseData:
    """Simulate a sampled loop stepped in C: ``fjctl.simulate``'s samples and initial state.

    Parameters
    ----------
    sys : control.InterconnectedSystem
        A discrete-time loop of fjctl blocks (``fjctl.closed_loop(..., dt=Ts)``).
    T : float or array_like
        Final time or sample times (:func:`fjctl.closedloop.sampled.sample_times`).
    params : mapping, optional
        Parameter overrides (prefixed keys), checked as ``fjctl.simulate`` checks them.
    x0 : array_like, optional
        Initial state; default :func:`fjctl.closedloop.closed_loop_x0`.
    rate : float, optional
        Recording rate (Hz); None records every sample.
    limits : fjctl.integrators.IntegrationLimits, optional
        Default: no bounds beyond finiteness, no budgets.
    compiled : CDiagram, optional
        ``sys`` already compiled.

    Returns
    -------
    control.TimeResponseData
        As :func:`fjctl.closedloop.sampled.step_interpreted`'s, with
        ``resp.wall_time`` (s) of the stepping and ``resp.rhs_calls`` the
        samples stepped.

    Raises
    ------
    TypeError
        For a loop that is not discrete-time.
    fjctl.integrators.IntegrationStopped
        As :func:`step_c`.
    """
    from ..closedloop.sampled import sample_times
    from ..closedloop.wiring import checked_params, closed_loop_x0
    from ..integrators import IntegrationLimits

    if not is_discrete(sys):
        raise TypeError(f"{getattr(sys, 'name', sys)!r} is not a discrete-time loop (dt > 0)")
    merged = checked_params(sys, params)
    times, stride = sample_times(T, float(sys.dt), rate)
    start = closed_loop_x0(sys, merged) if x0 is None else np.asarray(x0, float).reshape(-1)
    target = compile_diagram(sys) if compiled is None else compiled
    began = time.perf_counter()
    resp, steps = step_c(sys, target, times, stride, start, merged,
                         IntegrationLimits() if limits is None else limits)
    resp.wall_time = time.perf_counter() - began
    resp.rhs_calls = steps
    return resp
