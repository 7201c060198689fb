"""What the compiled integrators share: numba types, decorators, status codes, small helpers.

The helpers port :mod:`scipy.integrate._ivp.common` (the RMS norm, Hairer's
initial step) and add the array copies and bound checks the step loops use.
"""

from __future__ import annotations

import numba
import numpy as np

from .caching import disk_cache_enabled

__all__ = ["EVALUATION_TYPE", "JACOBIAN_TYPE"]

F8, I8, BOOL = numba.types.float64, numba.types.int64, numba.types.boolean
VEC, IVEC = numba.types.float64[::1], numba.types.int64[::1]
MAT, CUBE = numba.types.float64[:, ::1], numba.types.float64[:, :, ::1]

#: numba type of the evaluation the compiled loops call,
#: ``evaluate(t, x, u, TH) -> (dx, y)``: float64 C-contiguous vectors, ``u``
#: the (empty) inputs, ``TH`` the flat parameters, ``y`` the outputs (unused).
#: A fused system's ``fused_eval`` has this form.
EVALUATION_TYPE = numba.types.FunctionType(numba.types.UniTuple(VEC, 2)(F8, VEC, VEC, VEC))
#: numba type of an analytic Jacobian, ``jacobian(t, x, u, TH) -> ndarray (n, n)``.
JACOBIAN_TYPE = numba.types.FunctionType(MAT(F8, VEC, VEC, VEC))

#: Machine epsilon of float64.
EPS = float(np.finfo(float).eps)

#: Status codes of the compiled loops: ``OUT_OF_BOUNDS`` when an accepted
#: state leaves its bound or is not finite (its index in ``counters[3]``),
#: ``BUDGET_EXHAUSTED`` when the evaluations reach ``fev_budget``.
RUNNING, FINISHED, STEP_TOO_SMALL, OUT_OF_BOUNDS, BUDGET_EXHAUSTED = 0, 1, -1, -2, -3

CACHE = disk_cache_enabled()
# error_model="numpy": a division by zero gives inf or nan, as in SciPy's
# numpy code (a zero error norm, say), instead of raising.
jit = numba.njit(cache=CACHE, error_model="numpy")
# Helpers of the loops that take the evaluation as an argument: inlined
# into the loops (compiled apart only when called from Python).
jit_generic = numba.njit(error_model="numpy", inline="always")
# Copies written as loops and inlined into the loops: numba compiles an
# array assigned to a slice (``a[:] = b``, ``K[0] = f``) with a formatted
# shape-error message, whose string formatting is slow to compile and would
# be compiled again in every process.
jit_inline = numba.njit(cache=CACHE, error_model="numpy", inline="always")


@jit_inline
def copy1(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:] = src`` for 1-D arrays of equal length."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@jit_inline
def copy2(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:, :] = src`` for 2-D arrays of equal shape."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@jit
def rms_norm(v: np.ndarray, scale: np.ndarray) -> float:
    """RMS norm of ``v / scale`` (``scipy.integrate._ivp.common.norm``)."""
    acc = 0.0
    for i in range(v.shape[0]):
        r = v[i] / scale[i]
        acc += r * r
    return np.sqrt(acc / v.shape[0])


@jit_inline
def first_out_of_bounds(y: np.ndarray, bound: np.ndarray) -> int:
    """Index of the first ``|y[i]| > bound[i]`` or non-finite ``y[i]``, or -1.

    One compare per state (``not <=`` is also true for NaN).
    """
    for i in range(y.shape[0]):
        if not abs(y[i]) <= bound[i]:
            return i
    return -1


@jit
def min_step(t: float) -> float:
    """Smallest step SciPy's solvers take at ``t``: ten times the spacing of floats there."""
    return 10.0 * abs(np.nextafter(t, np.inf) - t)


@jit_generic
def initial_step(fun, t0, y0, f0, t_bound, max_step, order, rtol, atol, U, TH):
    """Hairer's initial step (``scipy.integrate._ivp.common.select_initial_step``).

    Returns the step size; costs one evaluation of ``fun``.
    """
    if y0.shape[0] == 0:
        return np.inf
    interval = abs(t_bound - t0)
    if interval == 0.0:
        return 0.0
    scale = atol + np.abs(y0) * rtol
    d0 = rms_norm(y0, scale)
    d1 = rms_norm(f0, scale)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, interval)
    f1 = fun(t0 + h0, y0 + h0 * f0, U, TH)[0]
    d2 = rms_norm(f1 - f0, scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, interval, max_step)
