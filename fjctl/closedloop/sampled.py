"""Simulation of a discrete-time (sampled-data) loop, sample by sample.

A loop of discrete-time blocks (:mod:`fjctl.digital`) has no differential
equation to integrate: its state at the next sample is a function of the
state and time now, ``x[k+1] = F(t_k, x[k])``, and its outputs are
``y[k] = G(t_k, x[k])`` (python-control's convention for a discrete
:class:`control.NonlinearIOSystem`; the sampled plant integrates the
continuous robot inside ``F``).  :func:`fjctl.simulate` steps that map:
the diagram compiled to C, in a C loop over the samples
(:mod:`fjctl.ccore.stepping`), or, for an interpreted run, the
interconnected diagram block by block, with the calls python-control's
:func:`control.input_output_response` makes for a discrete system (this
module): the reference the C steps must reproduce.
"""

from __future__ import annotations

import time
from typing import Any

import control as ct
import numpy as np

from .._validate import as_float

__all__ = ["sample_times", "step_interpreted"]

#: Most samples one simulation records.
_MAX_RECORDED = 20_000_000


def sample_times(T: Any, dt: float, rate: Any) -> tuple[np.ndarray, int]:
    """The sample times of a discrete loop's run and the recording stride.

    Parameters
    ----------
    T : float or array_like
        Final time (s): the samples ``t_k = k dt`` for ``k = 0 ... floor(T /
        dt)``; or the sample times themselves, evenly spaced by ``dt``.
    dt : float
        The loop's sampling period (s).
    rate : float or None
        Recording rate (Hz): every ``round(1 / (rate dt))``-th sample is kept,
        which must be a whole number of samples; None keeps every sample.

    Returns
    -------
    times : ndarray
        Every sample time of the run (recorded or not).
    stride : int
        Keep the samples ``0, stride, 2 stride, ...``.

    Raises
    ------
    ValueError
        For a non-positive or non-finite ``T``, times not spaced by ``dt``,
        fewer than two samples, or a ``rate`` that is not a whole fraction
        of the sampling rate.
    """
    if np.ndim(T) == 0:
        t_final = as_float(T, "T", finite=False)
        if not np.isfinite(t_final) or t_final <= 0:
            raise ValueError(f"T must be a positive final time or an array of times, got {T!r}")
        # a final time a rounding error short of a sample still reaches it
        steps = int(np.floor(t_final / dt * (1 + 1e-12) + 1e-9))
        times = np.arange(steps + 1) * dt
    else:
        times = np.asarray(T, dtype=float).reshape(-1)
        if times.size >= 2 and not np.all(np.isfinite(times)):
            raise ValueError("T must be finite")
        if times.size >= 2 and not np.allclose(np.diff(times), dt, rtol=1e-9, atol=0.0):
            raise ValueError(
                f"T must be sample times spaced by the loop's dt = {dt} s (a discrete loop "
                "is evaluated at its samples only)"
            )
    if times.size < 2:
        raise ValueError(f"T must span at least one sampling period dt = {dt} s, got T = {T!r}")
    if rate is None:
        stride = 1
    else:
        rate_f = as_float(rate, "rate", finite=False)
        if not (np.isfinite(rate_f) and rate_f > 0):
            raise ValueError(f"rate must be a positive, finite sample rate (Hz), got {rate!r}")
        ratio = 1.0 / (rate_f * dt)
        stride = int(round(ratio))
        if stride < 1 or abs(ratio - stride) > 1e-9 * ratio:
            raise ValueError(
                f"rate must divide the sampling rate 1/dt = {1.0 / dt:.6g} Hz by a whole "
                f"number (record every k-th sample), got rate = {rate!r}; None records "
                "every sample"
            )
    if (times.size - 1) // stride + 1 > _MAX_RECORDED:
        raise ValueError(
            f"the run would record {(times.size - 1) // stride + 1} samples (more than "
            f"{_MAX_RECORDED}); pass a lower rate"
        )
    return times, stride


def _response(
    sys: ct.InputOutputSystem, times: np.ndarray, states: np.ndarray, outputs: np.ndarray,
    params: dict[str, Any],
) -> ct.TimeResponseData:
    """The response holding the recorded arrays themselves, not copies of them.

    :class:`control.TimeResponseData` copies what it is given (``np.array``),
    which doubles the memory of a run recorded at every sample and can cost
    as much as the stepping; it is built on the first sample, which checks
    the shapes and labels, and given the whole record as its documented
    attributes ``t``, ``y``, ``x`` and ``u`` (shapes unchanged but the length).
    """
    resp = ct.TimeResponseData(
        times[:1], outputs[:, :1], states[:, :1], np.zeros((0, 1)),
        output_labels=list(sys.output_labels), state_labels=list(sys.state_labels),
        input_labels=[], sysname=sys.name, params=params, return_x=True, issiso=False,
        plot_inputs=False,
    )
    resp.t, resp.y, resp.x, resp.u = times, outputs, states, np.zeros((0, times.size))
    return resp


def _steps(
    sys: ct.InputOutputSystem, step: Any, times: np.ndarray, stride: int, x0: np.ndarray,
    params: dict[str, Any], limits: Any, check_every: int,
) -> tuple[ct.TimeResponseData, int]:
    """Iterate ``x_next, y = step(t, x)`` over ``times``: the loop both steppers share.

    The state is checked against ``limits`` (bounds and finiteness) after
    every step, the wall-time budget every ``check_every`` steps (a power of
    two); every ``stride``-th sample is recorded.
    """
    kept = np.arange(0, times.size, stride)
    states = np.empty((sys.nstates, kept.size))
    outputs = np.empty((sys.noutputs, kept.size))
    x = np.array(x0, dtype=float)
    bound = limits.bound_vector(sys.nstates)
    start = time.perf_counter()
    column = 0
    last = times.size - 1
    mask = check_every - 1
    for k in range(times.size):
        t = float(times[k])
        x_next, y = step(t, x)
        if k % stride == 0:
            states[:, column] = x
            outputs[:, column] = y
            column += 1
        if k == last:
            break
        if not np.all(np.abs(x_next) <= bound):
            limits.check_state(float(times[k + 1]), x_next)
        if k & mask == mask:
            limits.check_budgets(t, k + 1, time.perf_counter() - start)
        x = x_next
    return _response(sys, times[kept], states, outputs, params), times.size


#: Samples per call of the compiled stepping loop: the budgets are checked
#: between calls, every 1024 samples as the Python loop checks them.
def step_interpreted(
    sys: ct.InputOutputSystem, times: np.ndarray, stride: int, x0: np.ndarray,
    params: dict[str, Any], limits: Any,
) -> tuple[ct.TimeResponseData, int]:
    """Step the interconnected diagram as python-control does, with the checks of each step.

    The same calls as :func:`control.input_output_response` for a
    discrete-time system (``y = sys._out(t, x, u)``, then ``x = sys._rhs(t,
    x, u)``, after ``sys._update_params(params)``), block by block in
    Python, with the state checked against ``limits`` after every step, so
    that a diverging run stops at its first sample beyond a bound instead of
    running on into overflow.

    Parameters
    ----------
    sys : control.InputOutputSystem
        The discrete-time diagram (named in the response).
    times : ndarray
        Every sample time of the run (:func:`sample_times`).
    stride : int
        Record every ``stride``-th sample.
    x0 : ndarray
        State at ``times[0]``.
    params : dict
        Parameter overrides (prefixed keys).
    limits : fjctl.integrators.IntegrationLimits
        State bounds and the wall-time budget.

    Returns
    -------
    resp : control.TimeResponseData
        The recorded samples.
    steps : int
        Samples stepped.
    """
    sys._update_params(params)
    no_inputs = np.zeros(0)

    def step(t: float, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        y = np.asarray(sys._out(t, x, no_inputs), dtype=float).reshape(-1)
        return np.asarray(sys._rhs(t, x, no_inputs), dtype=float).reshape(-1), y

    return _steps(sys, step, times, stride, x0, params, limits, 64)
