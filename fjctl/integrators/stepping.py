"""The compiled loop over the samples of a discrete-time (sampled-data) loop.

A discrete loop has no differential equation to integrate: one evaluation
of its compiled map ``fun(t_k, x[k], u, TH) -> (x[k+1], y[k])``
(:data:`~fjctl.integrators.common.EVALUATION_TYPE`, a fused system's
``fused_eval``) per sample takes it from one sample to the next.  A loop
in Python around that call costs more than the call itself, so
:func:`step_samples` runs the samples in compiled code, with the same
evaluations in the same order as the Python loop (the results are
bit-identical), recording every ``stride``-th sample and checking every
new state against its bound.

Like the step loops of :mod:`~fjctl.integrators.rk45` and
:mod:`~fjctl.integrators.bdf`, the loop takes the evaluation as a function
pointer and is compiled with one explicit signature (:func:`stepping_loop`):
it is compiled once, cached on disk and shared by every diagram, instead of
being compiled again, together with the whole evaluation it calls, for each
one.
"""

from __future__ import annotations

import functools
from typing import Any

import numba
import numpy as np

from .common import (
    CACHE,
    EVALUATION_TYPE,
    FINISHED,
    I8,
    MAT,
    OUT_OF_BOUNDS,
    RUNNING,
    VEC,
    copy1,
    first_out_of_bounds,
)

__all__ = ["STEPPING_SIGNATURE", "step_samples", "stepping_loop"]

#: numba signature of the compiled loop (:func:`stepping_loop`):
#: ``(fun, times, stride, x, TH, bound, states, outputs, k0, max_steps) ->
#: (status, k, index)``.
STEPPING_SIGNATURE = numba.types.Tuple((I8, I8, I8))(
    EVALUATION_TYPE, VEC, I8, VEC, VEC, VEC, MAT, MAT, I8, I8,
)


def _step_samples(fun, times, stride, x, TH, bound, states, outputs, k0, max_steps):
    """The samples ``k0, k0 + 1, ...`` of a discrete loop (compiled by :func:`stepping_loop`).

    See :func:`step_samples` for the arguments and the result; this is the
    loop without the argument checks.
    """
    n = x.shape[0]
    n_samples = times.shape[0]
    last = n_samples - 1
    U = np.zeros(0)  # no inputs
    # not k0 + max_steps, which overflows for a max_steps near the largest int64
    end = n_samples if max_steps >= n_samples - k0 else k0 + max_steps
    k = k0
    while k < end:
        x_next, y = fun(times[k], x, U, TH)
        if x_next.shape[0] != n or y.shape[0] != outputs.shape[0]:
            # raised by numba with a constant message (no formatting to compile)
            raise ValueError("fun must return the next state (len(x)) and the outputs "
                             "(outputs.shape[0] entries)")
        if k % stride == 0:
            # the state at sample k, before the step, and its outputs
            column = k // stride
            for i in range(n):
                states[i, column] = x[i]
            for i in range(y.shape[0]):
                outputs[i, column] = y[i]
        if k == last:
            # the final sample's next state is not part of the run (nor checked)
            return FINISHED, n_samples, -1
        bad = first_out_of_bounds(x_next, bound)
        copy1(x, x_next)
        k += 1
        if bad >= 0:
            return OUT_OF_BOUNDS, k, bad
    if k >= n_samples:
        return FINISHED, k, -1
    return RUNNING, k, -1


@functools.cache
def _compiled() -> Any:
    return numba.njit(STEPPING_SIGNATURE, cache=CACHE, error_model="numpy")(_step_samples)


def stepping_loop() -> Any:
    """The compiled loop of :func:`step_samples`, without its argument checks.

    Compiled with the one signature :data:`STEPPING_SIGNATURE` on first
    use in a process, or loaded from numba's disk cache: the evaluation is
    a function pointer of :data:`~fjctl.integrators.common.EVALUATION_TYPE`,
    so every system shares it.  A caller that steps in many chunks checks
    the arguments once and calls this directly.

    Returns
    -------
    numba dispatcher
        ``loop(fun, times, stride, x, TH, bound, states, outputs, k0,
        max_steps) -> (status, k, index)``; every array float64 and
        C-contiguous, the shapes those :func:`step_samples` checks.
    """
    return _compiled()


def _contiguous_float(value: Any, name: str, ndim: int) -> np.ndarray:
    if not isinstance(value, np.ndarray):
        raise TypeError(f"{name} must be a numpy array, got {type(value).__name__}")
    if value.dtype != np.float64 or value.ndim != ndim or not value.flags.c_contiguous:
        raise TypeError(
            f"{name} must be a C-contiguous float64 array with {ndim} dimension(s), got "
            f"dtype {value.dtype}, shape {value.shape}"
            + ("" if value.flags.c_contiguous else ", not C-contiguous")
        )
    return value


def _integer(value: Any, name: str, minimum: int) -> int:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def step_samples(
    fun: Any, times: np.ndarray, stride: int, x: np.ndarray, TH: np.ndarray,
    bound: np.ndarray, states: np.ndarray, outputs: np.ndarray, k0: int, max_steps: int,
) -> tuple[int, int, int]:
    """Step a discrete loop over its samples in compiled code, from sample ``k0``.

    For ``k = k0, k0 + 1, ...``: ``x_next, y = fun(times[k], x, u, TH)``
    (``u`` empty); if ``k`` is a multiple of ``stride``, ``x`` (the state
    at sample ``k``, before the step) and ``y`` are written to column ``k
    // stride`` of ``states`` and ``outputs``; unless ``k`` is the last
    sample, ``x`` is overwritten with ``x_next``, which must satisfy
    ``|x_next| <= bound`` elementwise (a NaN does not).  The same
    evaluations in the same order as that loop written in Python, hence
    the same numbers.

    Parameters
    ----------
    fun : numba dispatcher
        ``fun(t, x, u, TH) -> (x_next, y)``, of
        :data:`~fjctl.integrators.common.EVALUATION_TYPE` (a fused
        system's ``fused_eval``).
    times : ndarray, shape (N,)
        Every sample time of the run.
    stride : int
        Record every ``stride``-th sample (>= 1).
    x : ndarray, shape (n,)
        The state at sample ``k0``; updated in place (see Returns).
    TH : ndarray
        The flat parameter vector passed to ``fun``.
    bound : ndarray, shape (n,)
        Bounds on ``|x|`` (``inf``: none; a non-finite state is outside any).
    states, outputs : ndarray, shape (n, M) and (p, M)
        The recording, ``M = (N - 1) // stride + 1`` columns, ``p`` the
        length of ``fun``'s ``y``; filled in place.
    k0 : int
        First sample to step (0 <= k0 <= N).
    max_steps : int
        Most samples to step in this call (>= 0).

    Returns
    -------
    status : int
        :data:`~fjctl.integrators.common.FINISHED` once the last sample
        is recorded; ``RUNNING`` after ``max_steps`` samples;
        ``OUT_OF_BOUNDS`` when the state of sample ``k`` is outside its
        bound or not finite (``x`` then holds that state).
    k : int
        The next sample to step: ``x`` holds its state (``N`` when
        finished).
    index : int
        For ``OUT_OF_BOUNDS``, the index of the first offending entry of
        ``x``; -1 otherwise.

    Raises
    ------
    TypeError
        If ``fun`` is not a numba-compiled function, an array is not
        C-contiguous float64 of the right dimensions, or ``stride``,
        ``k0``, ``max_steps`` are not integers.
    ValueError
        For shapes that do not match (``bound`` and ``states`` against
        ``x``, the columns against ``times`` and ``stride``), an empty
        ``times``, ``stride < 1``, ``k0`` outside ``[0, N]``,
        ``max_steps < 0``, or a ``fun`` whose results do not match ``x``
        and ``outputs``.
    """
    from numba.core.dispatcher import Dispatcher

    if not isinstance(fun, Dispatcher):
        raise TypeError(f"fun must be a numba-compiled function (numba.njit), got "
                        f"{type(fun).__name__}")
    for name, value, ndim in (("times", times, 1), ("x", x, 1), ("TH", TH, 1),
                              ("bound", bound, 1), ("states", states, 2),
                              ("outputs", outputs, 2)):
        _contiguous_float(value, name, ndim)
    stride = _integer(stride, "stride", 1)
    max_steps = _integer(max_steps, "max_steps", 0)
    k0 = _integer(k0, "k0", 0)
    if times.size == 0:
        raise ValueError("times must hold at least one sample time")
    if k0 > times.size:
        raise ValueError(f"k0 must be <= len(times) = {times.size}, got {k0}")
    if bound.shape != x.shape:
        raise ValueError(f"bound must have the shape of x {x.shape}, got {bound.shape}")
    columns = (times.size - 1) // stride + 1
    if states.shape != (x.size, columns):
        raise ValueError(f"states must have shape {(x.size, columns)} (len(x), one column per "
                         f"recorded sample), got {states.shape}")
    if outputs.shape[1] != columns:
        raise ValueError(f"outputs must have {columns} columns (one per recorded sample), got "
                         f"{outputs.shape[1]}")
    status, k, index = stepping_loop()(fun, times, stride, x, TH, bound, states, outputs, k0,
                                       max_steps)
    return int(status), int(k), int(index)
