"""Compiled integrators: SciPy's RK45 and BDF with their step loops in numba.

A fused closed loop (:mod:`fjctl.fused`) evaluates its right-hand side in a
few microseconds, but :func:`scipy.integrate.solve_ivp` spends tens of
microseconds of Python per call around it (the call itself, python-control's
input interpolation, the solver's array bookkeeping) and BDF about 200
microseconds of Python per step.  On the paper's stiff loop that overhead is
most of the wall time.

This module ports the step loops of :class:`scipy.integrate.RK45`
(Dormand-Prince 5(4), quartic dense output, Hairer's initial step) and
:class:`scipy.integrate.BDF` (variable order 1-5 with NDF coefficients,
quasi-constant step size, simplified Newton iterations with a reused
Jacobian) to numba, statement for statement, and wraps them in
:class:`scipy.integrate.OdeSolver` subclasses.  They are therefore passed
to :func:`scipy.integrate.solve_ivp` -- and through
:func:`control.input_output_response`, which forwards ``solve_ivp_method``
-- like SciPy's own methods.  Each call of ``step`` advances up to
``chunk`` internal steps in compiled code; the dense output of that call
is piecewise, one interpolant per internal step, the same polynomials
SciPy's solvers return.

The compiled loops call the system's compiled evaluation ``evaluate(t, x,
u, TH) -> (dx, y)`` (and, for BDF, optionally an analytic Jacobian
``jacobian(t, x, u, TH)``; by default a forward-difference one grouped by
the Jacobian's sparsity) through a function pointer, ``TH`` being a flat
parameter vector and ``u`` empty: numba compiles each loop once, for any
system, and caches it on disk.  A loop that called the evaluation directly
would be compiled again for every system, and each compilation optimises
and emits the whole evaluation again (about 10 s per closed loop).
:meth:`fjctl.fused.FusedSystem.ode_method` binds the loops to a fused
system without inputs, with the parameters in force at the start of the
integration.  The ports differ from SciPy's in arithmetic details only (LAPACK
``getrf`` through numba's binding, sums in loop order), so step sequences
agree with SciPy's except where a decision is within round-off of its
threshold; ``tests/test_integrators.py`` checks
both against SciPy.
"""

from __future__ import annotations

import functools
import time
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numba
import numpy as np
from scipy.integrate import RK45, DenseOutput, OdeSolver

__all__ = [
    "COMPILED_METHODS",
    "CompiledBDF",
    "CompiledRK45",
    "EVALUATION_TYPE",
    "IntegrationLimits",
    "IntegrationStopped",
    "JACOBIAN_TYPE",
    "compiled_loop",
    "compiled_method",
    "sparsity_pattern",
]

#: SciPy method names that have a compiled port here.
COMPILED_METHODS = ("RK45", "BDF")

# SciPy's constants (scipy/integrate/_ivp/rk.py and bdf.py).
_RK_SAFETY, _RK_MIN_FACTOR, _RK_MAX_FACTOR = 0.9, 0.2, 10.0
_BDF_MAX_ORDER, _NEWTON_MAXITER = 5, 4
_BDF_MIN_FACTOR, _BDF_MAX_FACTOR = 0.2, 10.0
_EPS = float(np.finfo(float).eps)

_KAPPA = np.array([0.0, -0.1850, -1.0 / 9.0, -0.0823, -0.0415, 0.0])
_GAMMA = np.hstack((0.0, np.cumsum(1.0 / np.arange(1, _BDF_MAX_ORDER + 1))))
_ALPHA = (1.0 - _KAPPA) * _GAMMA
_ERROR_CONST = _KAPPA * _GAMMA + 1.0 / np.arange(1, _BDF_MAX_ORDER + 2)

#: Status codes of the compiled loops: ``OUT_OF_BOUNDS`` when an accepted
#: state leaves its bound or is not finite (its index in ``counters[3]``),
#: ``BUDGET_EXHAUSTED`` when the evaluations reach ``fev_budget``.
RUNNING, FINISHED, STEP_TOO_SMALL, OUT_OF_BOUNDS, BUDGET_EXHAUSTED = 0, 1, -1, -2, -3

#: Evaluations after which a compiled loop returns to Python at the next
#: accepted step (the wall-time budget is checked there): at a few
#: microseconds per evaluation about 0.1 s of work.  Normal steps return
#: sooner, after ``chunk`` accepted steps.
PAUSE_EVALUATIONS = 20_000

# numba caches optimised code only: unoptimised code (NUMBA_OPT=0) refers to
# run-time addresses, and numba would warn for every function it cannot cache.
_CACHE = int(getattr(numba.config, "OPT", 3)) > 0
# error_model="numpy": a division by zero gives inf or nan, as in SciPy's
# numpy code (a zero error norm, say), instead of raising.
_jit = numba.njit(cache=_CACHE, error_model="numpy")
# Helpers of the loops that take the evaluation as an argument: inlined
# into the loops (compiled apart only when called from Python).
_jit_generic = numba.njit(error_model="numpy", inline="always")
# Copies written as loops and inlined into the loops: numba compiles an
# array assigned to a slice (``a[:] = b``, ``K[0] = f``) with a formatted
# shape-error message, and compiling that string formatting took 12-15 s in
# every process.
_jit_inline = numba.njit(cache=_CACHE, error_model="numpy", inline="always")


_F8, _I8, _BOOL = numba.types.float64, numba.types.int64, numba.types.boolean
_VEC, _IVEC = numba.types.float64[::1], numba.types.int64[::1]
_MAT, _CUBE = numba.types.float64[:, ::1], numba.types.float64[:, :, ::1]

#: numba type of the evaluation the compiled loops call,
#: ``evaluate(t, x, u, TH) -> (dx, y)``: float64 C-contiguous vectors, ``u``
#: the (empty) inputs, ``TH`` the flat parameters, ``y`` the outputs (unused).
#: A fused system's ``fused_eval`` has this form.
EVALUATION_TYPE = numba.types.FunctionType(numba.types.UniTuple(_VEC, 2)(_F8, _VEC, _VEC, _VEC))
#: numba type of an analytic Jacobian, ``jacobian(t, x, u, TH) -> ndarray (n, n)``.
JACOBIAN_TYPE = numba.types.FunctionType(_MAT(_F8, _VEC, _VEC, _VEC))

# The loops take the evaluation as a function pointer (a value of type
# EVALUATION_TYPE), not as a dispatcher: with a dispatcher argument numba
# specialises the loop for each system, compiling it again -- and, with it,
# optimising and emitting the whole evaluation it calls again -- for every
# closed loop (about 10 s each).  Explicit signatures fix the one
# specialisation, which numba caches on disk.
_LOOP_SIGNATURES = {
    "RK45": numba.types.Tuple((_I8, _I8, _F8, _F8))(
        EVALUATION_TYPE, _BOOL, _F8, _VEC, _VEC, _F8, _F8, _F8, _F8, _VEC, _VEC,
        _MAT, _VEC, _VEC, _VEC, _MAT, _MAT, _I8, _VEC, _VEC, _MAT, _CUBE, _IVEC,
        _VEC, _I8, _I8,
    ),
    "BDF": numba.types.Tuple((_I8, _I8, _F8, _I8, _I8, _F8, _BOOL))(
        EVALUATION_TYPE, JACOBIAN_TYPE, _BOOL, _BOOL, _F8, _MAT, _I8, _I8, _F8, _MAT, _MAT,
        numba.types.int32[::1], _BOOL, _F8, _F8, _F8, _VEC, _F8, _VEC, _IVEC, _IVEC, _IVEC,
        _VEC, _VEC, _VEC, _I8, _VEC, _VEC, _VEC, _IVEC, _CUBE, _IVEC,
        _VEC, _I8, _I8,
    ),
}


@_jit_inline
def _copy(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:] = src`` for 1-D arrays of equal length."""
    for i in range(src.shape[0]):
        dst[i] = src[i]


@_jit_inline
def _copy2(dst: np.ndarray, src: np.ndarray) -> None:
    """``dst[:, :] = src`` for 2-D arrays of equal shape."""
    for i in range(src.shape[0]):
        for j in range(src.shape[1]):
            dst[i, j] = src[i, j]


@_jit
def _rms(v: np.ndarray, scale: np.ndarray) -> float:
    """RMS norm of ``v / scale`` (``scipy.integrate._ivp.common.norm``)."""
    acc = 0.0
    for i in range(v.shape[0]):
        r = v[i] / scale[i]
        acc += r * r
    return np.sqrt(acc / v.shape[0])


@_jit_inline
def _first_out_of_bounds(y: np.ndarray, bound: np.ndarray) -> int:
    """Index of the first ``|y[i]| > bound[i]`` or non-finite ``y[i]``, or -1.

    One compare per state (``not <=`` is also true for NaN).
    """
    for i in range(y.shape[0]):
        if not abs(y[i]) <= bound[i]:
            return i
    return -1


@_jit
def _min_step(t: float) -> float:
    return 10.0 * abs(np.nextafter(t, np.inf) - t)


@_jit_generic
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
    d0 = _rms(y0, scale)
    d1 = _rms(f0, scale)
    h0 = 1e-6 if (d0 < 1e-5 or d1 < 1e-5) else 0.01 * d0 / d1
    h0 = min(h0, interval)
    f1 = fun(t0 + h0, y0 + h0 * f0, U, TH)[0]
    d2 = _rms(f1 - f0, scale) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / (order + 1))
    return min(100.0 * h0, h1, interval, max_step)


def rk45_advance(
    fun, start, t, y, f, h_abs, t_bound, max_step, rtol, atol, TH,
    A, B, C, E, P, K, max_steps, t_old_out, t_out, y_old_out, q_out, counters,
    bound, fev_pause, fev_budget,
):
    """Up to ``max_steps`` accepted steps of ``RK45._step_impl``.

    With ``start`` it first does what ``RK45.__init__`` does: ``f =
    fun(t, y)`` and the initial step (so that one compiled function holds
    the whole integration).  ``fun(t, x, u, TH)`` returns ``(dx, y)``
    (:data:`EVALUATION_TYPE`); ``u`` is empty.  ``y`` and ``f`` are updated in place; the
    dense output of step ``k``
    is ``(t_old_out[k], t_out[k], y_old_out[k], q_out[k])`` as in
    ``RkDenseOutput``.  ``counters[0]`` counts evaluations of ``fun``.

    Limits (not in SciPy): every accepted state is compared with ``bound``
    (``|y| <= bound``; ``inf`` for none); on the first state outside, or not
    finite, the loop returns ``OUT_OF_BOUNDS`` with the step taken and the
    state's index in ``counters[3]``.  With ``spent = counters[0] +
    counters[4]`` (``counters[4]``: evaluations inside finite-difference
    Jacobians, BDF only), it returns ``BUDGET_EXHAUSTED`` before a step
    attempt once ``spent >= fev_budget``, and ``RUNNING`` after an accepted
    step once ``spent >= fev_pause`` (so that Python can check the time).

    Returns
    -------
    (status, steps, t, h_abs)
        ``status`` is ``RUNNING``, ``FINISHED``, ``STEP_TOO_SMALL``,
        ``OUT_OF_BOUNDS`` or ``BUDGET_EXHAUSTED``.
    """
    n = y.shape[0]
    n_stages = B.shape[0]
    error_exponent = -1.0 / 5.0  # error estimator of order 4
    U = np.zeros(0)  # no inputs
    if start:
        _copy(f, fun(t, y, U, TH)[0])
        h_abs = initial_step(fun, t, y, f, t_bound, max_step, 4, rtol, atol, U, TH)
        counters[0] += 2
    y_new = np.empty(n)
    ys = np.empty(n)
    scale = np.empty(n)
    err = np.empty(n)
    for k in range(max_steps):
        min_step = _min_step(t)
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < min_step:
            h_abs = min_step
        step_rejected = False
        while True:
            if counters[0] + counters[4] >= fev_budget:
                return BUDGET_EXHAUSTED, k, t, h_abs
            if h_abs < min_step:
                return STEP_TOO_SMALL, k, t, h_abs
            t_new = t + h_abs
            if t_new - t_bound > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            # rk_step: stages in the rows of K, K[0] = f, K[-1] = f_new
            _copy(K[0], f)
            for s in range(1, n_stages):
                # ys = y + h sum_j A[s, j] K[j], in place (no temporaries per stage)
                for i in range(n):
                    acc = y[i]
                    for j in range(s):
                        a = A[s, j] * h
                        if a != 0.0:
                            acc += a * K[j, i]
                    ys[i] = acc
                _copy(K[s], fun(t + C[s] * h, ys, U, TH)[0])
            for i in range(n):
                acc = 0.0
                for j in range(n_stages):
                    acc += K[j, i] * B[j]
                y_new[i] = y[i] + h * acc
            f_new = fun(t + h, y_new, U, TH)[0]
            counters[0] += n_stages
            _copy(K[n_stages], f_new)
            for i in range(n):
                scale[i] = atol[i] + max(abs(y[i]), abs(y_new[i])) * rtol
                acc = 0.0
                for j in range(n_stages + 1):
                    acc += K[j, i] * E[j]
                err[i] = acc * h
            error_norm = _rms(err, scale)
            if error_norm < 1.0:
                if error_norm == 0.0:
                    factor = _RK_MAX_FACTOR
                else:
                    factor = min(_RK_MAX_FACTOR, _RK_SAFETY * error_norm**error_exponent)
                if step_rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(_RK_MIN_FACTOR, _RK_SAFETY * error_norm**error_exponent)
            step_rejected = True
        t_old_out[k] = t
        t_out[k] = t_new
        _copy(y_old_out[k], y)
        for i in range(n):  # Q = K^T P (RK45._dense_output_impl)
            for j in range(P.shape[1]):
                acc = 0.0
                for s in range(n_stages + 1):
                    acc += K[s, i] * P[s, j]
                q_out[k, i, j] = acc
        t = t_new
        _copy(y, y_new)
        _copy(f, f_new)
        bad = _first_out_of_bounds(y, bound)
        if bad >= 0:
            counters[3] = bad
            return OUT_OF_BOUNDS, k + 1, t, h_abs
        if t - t_bound >= 0:
            return FINISHED, k + 1, t, h_abs
        if counters[0] + counters[4] >= fev_pause:
            return RUNNING, k + 1, t, h_abs
    return RUNNING, max_steps, t, h_abs


@_jit
def rk_dense_eval(ts, t_old, t_new, y_old, q, out):
    """Evaluate piecewise ``RkDenseOutput`` interpolants at sorted times ``ts``.

    Row ``out[m]`` receives the solution at ``ts[m]``, taken from the first
    step whose interval ``[t_old, t_new]`` contains it (rows, not columns:
    writing a C-ordered array column by column was 90 times slower).
    """
    n = y_old.shape[1]
    order = q.shape[2] - 1
    k = 0
    for m in range(ts.shape[0]):
        tm = ts[m]
        while k < t_new.shape[0] - 1 and tm > t_new[k]:
            k += 1
        h = t_new[k] - t_old[k]
        x = (tm - t_old[k]) / h
        row = out[m]
        for i in range(n):
            acc = 0.0
            p = 1.0
            for j in range(order + 1):
                p *= x
                acc += q[k, i, j] * p
            row[i] = y_old[k, i] + h * acc


try:
    # numba's own binding of LAPACK ?getrf (through SciPy's cython_lapack):
    # a named symbol, so functions calling it can be cached on disk, unlike
    # a ctypes pointer.  It is not public numba API; without it the
    # factorisation falls back to loops, about 4 times slower at n = 100.
    from numba import types as _nb_types
    from numba.np.linalg import _LAPACK

    _xxgetrf = _LAPACK().numba_xxgetrf(_nb_types.float64)
    _HAVE_GETRF = True
except Exception:  # pragma: no cover - depends on numba internals
    _xxgetrf = None
    _HAVE_GETRF = False


@_jit
def _lu_factor_loops(a, piv):
    """LU with partial pivoting of ``a.T``, in place, in LAPACK's layout.

    ``a`` is C-ordered, hence read as the Fortran matrix ``a.T``; ``piv``
    holds 1-based row interchanges, as ``dgetrf`` returns them.
    """
    n = a.shape[0]
    for c in range(n):  # column c of the Fortran matrix is row c of a
        p = c
        big = abs(a[c, c])
        for r in range(c + 1, n):
            if abs(a[c, r]) > big:
                big = abs(a[c, r])
                p = r
        piv[c] = p + 1
        if p != c:
            for j in range(n):
                tmp = a[j, c]
                a[j, c] = a[j, p]
                a[j, p] = tmp
        pivot = a[c, c]
        if pivot == 0.0:
            continue  # singular: the solve gives inf/nan, and Newton fails
        for r in range(c + 1, n):
            a[c, r] /= pivot
        for j in range(c + 1, n):
            w = a[j, c]
            if w != 0.0:
                for r in range(c + 1, n):
                    a[j, r] -= a[c, r] * w


@_jit
def _lu_factor(a, piv):
    """Factor the Fortran matrix ``a.T`` in place (``dgetrf``); returns LAPACK's info."""
    n = a.shape[0]
    if _HAVE_GETRF:
        return _xxgetrf(100, n, n, a.ctypes, n, piv.ctypes)  # 100 = ord("d")
    _lu_factor_loops(a, piv)
    return 0


@_jit
def _lu_solve(lu, piv, b):
    """Solve ``M x = b`` in place, ``lu`` holding the factors of ``M`` from :func:`_lu_factor`.

    ``lu`` is C-ordered and stores the Fortran factors of ``M`` (element
    ``(i, j)`` of ``L`` or ``U`` is ``lu[j, i]``).
    """
    n = lu.shape[0]
    for c in range(n):
        p = piv[c] - 1
        if p != c:
            tmp = b[c]
            b[c] = b[p]
            b[p] = tmp
    for j in range(n):  # L y = b, column by column (rows of lu)
        bj = b[j]
        if bj != 0.0:
            for i in range(j + 1, n):
                b[i] -= lu[j, i] * bj
    for j in range(n - 1, -1, -1):  # U x = y
        b[j] /= lu[j, j]
        bj = b[j]
        for i in range(j):
            b[i] -= lu[j, i] * bj
    return b


@_jit
def _change_d(D, order, factor):
    """``scipy.integrate._ivp.bdf.change_D``: rescale the differences to a new step."""
    m = order + 1
    R = np.zeros((m, m))
    U = np.zeros((m, m))
    for which in range(2):
        M = np.zeros((m, m))
        fac = factor if which == 0 else 1.0
        for j in range(m):
            M[0, j] = 1.0
        for i in range(1, m):
            for j in range(1, m):
                M[i, j] = (i - 1 - fac * j) / i
        for i in range(1, m):  # cumulative product down the columns
            for j in range(m):
                M[i, j] *= M[i - 1, j]
        if which == 0:
            _copy2(R, M)
        else:
            _copy2(U, M)
    RU = np.zeros((m, m))
    for i in range(m):
        for j in range(m):
            acc = 0.0
            for s in range(m):
                acc += R[i, s] * U[s, j]
            RU[i, j] = acc
    new = np.zeros((m, D.shape[1]))
    for j in range(m):  # D[:m] = RU^T D[:m]
        for s in range(m):
            w = RU[s, j]
            if w != 0.0:
                for i in range(D.shape[1]):
                    new[j, i] += w * D[s, i]
    _copy2(D[:m], new)


def bdf_advance(
    fun, jac, analytic_jac, start, t, D, order, n_equal_steps, h_abs, J, LU, piv, have_lu,
    t_bound, max_step, rtol, atol, newton_tol, TH, col_ptr, rows, group,
    alpha, gamma, error_const, max_steps, t_old_out, t_out, h_out, order_out, d_out, counters,
    bound, fev_pause, fev_budget,
):
    """Up to ``max_steps`` accepted steps of ``BDF._step_impl``.

    ``D`` (differences), ``J`` (Jacobian), ``LU``/``piv`` (factors of
    ``I - c J``, valid when ``have_lu``) are updated in place.  The dense
    output of step ``k`` is ``BdfDenseOutput(t_old_out[k], t_out[k],
    h_out[k], order_out[k], d_out[k, :order_out[k] + 1])``.
    ``counters`` counts ``[fun evaluations, Jacobians, LU factorisations]``.
    ``fun(t, x, u, TH)`` returns ``(dx, y)`` (:data:`EVALUATION_TYPE`), ``u``
    being empty.  The Jacobian is ``jac(t, x, u, TH)`` when
    ``analytic_jac``, otherwise the forward differences of
    :func:`grouped_fd_jacobian` with the pattern ``(col_ptr, rows, group)``
    (``jac`` is then not called).
    With ``start`` (``D[0]`` holding the initial state) it first does what
    ``BDF.__init__`` does: the derivative, the initial step, ``D[1]`` and
    the Jacobian.  ``bound``, ``fev_pause`` and ``fev_budget`` limit the
    states and evaluations as in :func:`rk45_advance` (``counters[3]`` the
    index of a state out of bounds, ``counters[4]`` the evaluations made by
    finite-difference Jacobians, ``1 + group.max() + 1`` each).

    Returns
    -------
    (status, steps, t, order, n_equal_steps, h_abs, have_lu)
    """
    n = D.shape[1]
    y_predict = np.empty(n)
    scale = np.empty(n)
    psi = np.empty(n)
    y_new = np.empty(n)
    d = np.empty(n)
    dy = np.empty(n)
    err = np.empty(n)
    U = np.zeros(0)  # no inputs
    jac_evals = 0  # evaluations per Jacobian (grouped_fd_jacobian's count)
    if not analytic_jac:
        jac_evals = 1
        for j in range(group.shape[0]):
            jac_evals = max(jac_evals, group[j] + 2)
    if start:
        f0 = fun(t, D[0], U, TH)[0]
        h_abs = initial_step(fun, t, D[0], f0, t_bound, max_step, 1, rtol, atol, U, TH)
        for i in range(n):
            D[1, i] = f0[i] * h_abs
        _copy2(J, _bdf_jacobian(fun, jac, analytic_jac, t, D[0], U, TH, col_ptr, rows, group))
        counters[0] += 2
        counters[1] += 1
        counters[4] += jac_evals
    for k in range(max_steps):
        min_step = _min_step(t)
        if h_abs > max_step:
            _change_d(D, order, max_step / h_abs)
            h_abs = max_step
            n_equal_steps = 0
        elif h_abs < min_step:
            _change_d(D, order, min_step / h_abs)
            h_abs = min_step
            n_equal_steps = 0
        current_jac = False
        n_iter = 0
        while True:  # until a step is accepted
            if counters[0] + counters[4] >= fev_budget:
                return BUDGET_EXHAUSTED, k, t, order, n_equal_steps, h_abs, have_lu
            if h_abs < min_step:
                return STEP_TOO_SMALL, k, t, order, n_equal_steps, h_abs, have_lu
            t_new = t + h_abs
            if t_new - t_bound > 0:
                t_new = t_bound
                _change_d(D, order, abs(t_new - t) / h_abs)
                n_equal_steps = 0
                have_lu = False
            h = t_new - t
            h_abs = abs(h)
            for i in range(n):
                acc = 0.0
                for j in range(order + 1):
                    acc += D[j, i]
                y_predict[i] = acc
                scale[i] = atol[i] + rtol * abs(acc)
                acc = 0.0
                for j in range(1, order + 1):
                    acc += D[j, i] * gamma[j]
                psi[i] = acc / alpha[order]
            converged = False
            c = h / alpha[order]
            while not converged:
                if not have_lu:
                    # I - c J, transposed: LAPACK reads the C array as Fortran
                    for r in range(n):
                        for s in range(n):
                            LU[s, r] = -c * J[r, s]
                        LU[r, r] += 1.0
                    _lu_factor(LU, piv)
                    counters[2] += 1
                    have_lu = True
                # solve_bdf_system: simplified Newton iterations
                _copy(y_new, y_predict)
                d[:] = 0.0
                dy_norm_old = -1.0
                for it in range(_NEWTON_MAXITER):
                    n_iter = it + 1
                    f = fun(t_new, y_new, U, TH)[0]
                    counters[0] += 1
                    if not np.all(np.isfinite(f)):
                        break
                    for i in range(n):
                        dy[i] = c * f[i] - psi[i] - d[i]
                    _lu_solve(LU, piv, dy)
                    dy_norm = _rms(dy, scale)
                    rate = -1.0 if dy_norm_old < 0 else dy_norm / dy_norm_old
                    if rate >= 0 and (
                        rate >= 1
                        or rate ** (_NEWTON_MAXITER - it) / (1 - rate) * dy_norm > newton_tol
                    ):
                        break
                    y_new += dy
                    d += dy
                    if dy_norm == 0 or (rate >= 0 and rate / (1 - rate) * dy_norm < newton_tol):
                        converged = True
                        break
                    dy_norm_old = dy_norm
                if not converged:
                    if current_jac:
                        break
                    _copy2(J, _bdf_jacobian(fun, jac, analytic_jac, t_new, y_predict, U, TH,
                                        col_ptr, rows, group))
                    counters[1] += 1
                    counters[4] += jac_evals
                    have_lu = False
                    current_jac = True
            if not converged:
                factor = 0.5
                h_abs *= factor
                _change_d(D, order, factor)
                n_equal_steps = 0
                have_lu = False
                continue
            safety = 0.9 * (2 * _NEWTON_MAXITER + 1) / (2 * _NEWTON_MAXITER + n_iter)
            for i in range(n):
                scale[i] = atol[i] + rtol * abs(y_new[i])
                err[i] = error_const[order] * d[i]
            error_norm = _rms(err, scale)
            if error_norm > 1:
                factor = max(_BDF_MIN_FACTOR, safety * error_norm ** (-1.0 / (order + 1)))
                h_abs *= factor
                _change_d(D, order, factor)
                n_equal_steps = 0
            else:
                break
        n_equal_steps += 1
        t_old_out[k] = t
        t = t_new
        # D^{j+1} y_n = D^j y_n - D^j y_{n-1}; d = D^{k+1} y_n
        for i in range(n):
            D[order + 2, i] = d[i] - D[order + 1, i]
            D[order + 1, i] = d[i]
        for j in range(order, -1, -1):
            for i in range(n):
                D[j, i] += D[j + 1, i]
        if n_equal_steps >= order + 1:
            error_m_norm = np.inf
            error_p_norm = np.inf
            if order > 1:
                for i in range(n):
                    err[i] = error_const[order - 1] * D[order, i]
                error_m_norm = _rms(err, scale)
            if order < _BDF_MAX_ORDER:
                for i in range(n):
                    err[i] = error_const[order + 1] * D[order + 2, i]
                error_p_norm = _rms(err, scale)
            norms = (error_m_norm, error_norm, error_p_norm)
            best, best_factor = 0, -1.0
            for j in range(3):
                e = norms[j]
                fac = np.inf if e == 0.0 else e ** (-1.0 / (order + j))
                if fac > best_factor:  # np.argmax: first maximum
                    best, best_factor = j, fac
            order += best - 1
            factor = min(_BDF_MAX_FACTOR, safety * best_factor)
            h_abs *= factor
            _change_d(D, order, factor)
            n_equal_steps = 0
            have_lu = False
        t_out[k] = t
        h_out[k] = h_abs
        order_out[k] = order
        _copy2(d_out[k, : order + 1], D[: order + 1])
        bad = _first_out_of_bounds(D[0], bound)
        if bad >= 0:
            counters[3] = bad
            return OUT_OF_BOUNDS, k + 1, t, order, n_equal_steps, h_abs, have_lu
        if t - t_bound >= 0:
            return FINISHED, k + 1, t, order, n_equal_steps, h_abs, have_lu
        if counters[0] + counters[4] >= fev_pause:
            return RUNNING, k + 1, t, order, n_equal_steps, h_abs, have_lu
    return RUNNING, max_steps, t, order, n_equal_steps, h_abs, have_lu


@_jit_generic
def _bdf_jacobian(fun, jac, analytic, t, x, U, TH, col_ptr, rows, group):
    """The Jacobian BDF uses: ``jac``'s, or grouped forward differences of ``fun``."""
    if analytic:
        return jac(t, x, U, TH)
    return grouped_fd_jacobian(fun, t, x, U, TH, col_ptr, rows, group)


@_jit_generic
def grouped_fd_jacobian(fun, t, x, U, TH, col_ptr, rows, group):
    """Forward-difference Jacobian of the derivative ``fun(t, x, U, TH)[0]`` with a known sparsity.

    Columns in one group (``group[j]``) have no row in common, so one
    evaluation perturbs all of them (Curtis, Powell and Reid, 1974).  The
    pattern is in compressed-column form: the rows of column ``j`` are
    ``rows[col_ptr[j]:col_ptr[j + 1]]``; entries outside it are zero.  The
    step is ``sqrt(eps) * max(|x_j|, 1)``, rounded so that ``x_j + h`` is exact.
    Costs ``1 + group.max() + 1`` evaluations.
    """
    n = x.shape[0]
    f0 = fun(t, x, U, TH)[0]
    jac_out = np.zeros((n, n))
    step = np.empty(n)
    for j in range(n):
        step[j] = (x[j] + 1.4901161193847656e-08 * max(abs(x[j]), 1.0)) - x[j]
    n_groups = 0
    for j in range(n):
        n_groups = max(n_groups, group[j] + 1)
    xp = x.copy()
    for g in range(n_groups):
        for j in range(n):
            if group[j] == g:
                xp[j] = x[j] + step[j]
        f = fun(t, xp, U, TH)[0]
        for j in range(n):
            if group[j] == g:
                xp[j] = x[j]
                for k in range(col_ptr[j], col_ptr[j + 1]):
                    i = rows[k]
                    jac_out[i, j] = (f[i] - f0[i]) / step[j]
    return jac_out


def sparsity_pattern(nonzero: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compressed-column pattern and greedy column groups of a boolean Jacobian pattern.

    Parameters
    ----------
    nonzero : ndarray of bool, shape (n, n)
        ``nonzero[i, j]``: entry ``(i, j)`` may be non-zero.

    Returns
    -------
    col_ptr, rows, group : ndarray of int64
        As :func:`grouped_fd_jacobian` takes them.  Columns are grouped
        greedily, the columns with most non-zeros first (the largest-first
        ordering of Coleman and More, 1983; ties in column order): a column
        joins the first group none of whose columns shares a row with it.
        On the paper's loop with the new-state EKF that makes 38 groups of
        74 columns, where column order made 43.
    """
    nonzero = np.asarray(nonzero, dtype=bool)
    if nonzero.ndim != 2 or nonzero.shape[0] != nonzero.shape[1]:
        raise ValueError(f"nonzero must be a square boolean matrix, got shape {nonzero.shape}")
    n = nonzero.shape[0]
    counts = nonzero.sum(axis=0)
    col_ptr = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    rows = np.concatenate(
        [np.flatnonzero(nonzero[:, j]) for j in range(n)] or [np.zeros(0, dtype=np.int64)]
    )
    group = np.empty(n, dtype=np.int64)
    taken: list[np.ndarray] = []  # rows covered by each group so far
    for j in np.argsort(-counts, kind="stable"):
        for g, covered in enumerate(taken):
            if not np.any(covered & nonzero[:, j]):
                covered |= nonzero[:, j]
                group[j] = g
                break
        else:
            group[j] = len(taken)
            taken.append(nonzero[:, j].copy())
    return col_ptr, rows.astype(np.int64), group


@_jit
def bdf_dense_eval(ts, t_old, t_new, h, order, d, out):
    """Evaluate piecewise ``BdfDenseOutput`` interpolants at sorted ``ts``, into rows of ``out``."""
    n = d.shape[2]
    k = 0
    for m in range(ts.shape[0]):
        tm = ts[m]
        while k < t_new.shape[0] - 1 and tm > t_new[k]:
            k += 1
        row = out[m]
        for i in range(n):
            row[i] = d[k, 0, i]
        p = 1.0
        for j in range(order[k]):
            p *= (tm - (t_new[k] - h[k] * j)) / (h[k] * (1 + j))
            dj = d[k, j + 1]
            for i in range(n):
                row[i] += dj[i] * p


def compiled_loop(method: str) -> Any:
    """The compiled step loop of ``method`` (:func:`rk45_advance` or :func:`bdf_advance`).

    Compiled on first use in a process, or loaded from numba's disk cache
    (one specialisation: the evaluation is a function pointer of
    :data:`EVALUATION_TYPE`, so every system shares it).

    Parameters
    ----------
    method : {"RK45", "BDF"}

    Returns
    -------
    numba dispatcher
    """
    if method not in _LOOP_SIGNATURES:
        raise ValueError(f"method must be one of {COMPILED_METHODS}, got {method!r}")
    return _compiled_loop(method)


@functools.cache
def _compiled_loop(method: str) -> Any:
    py_func = rk45_advance if method == "RK45" else bdf_advance
    return numba.njit(_LOOP_SIGNATURES[method], cache=_CACHE, error_model="numpy")(py_func)


@_jit
def _no_jacobian(t, x, u, TH):
    """Placeholder of :data:`JACOBIAN_TYPE` for BDF with forward differences (never called)."""
    return np.zeros((0, 0))


def dense_pattern(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(col_ptr, rows, group)`` of a dense ``n x n`` Jacobian, one column per group.

    Parameters
    ----------
    n : int
        Number of states.

    Returns
    -------
    col_ptr, rows, group : ndarray of int64
        As :func:`sparsity_pattern` returns them.
    """
    return sparsity_pattern(np.ones((n, n), dtype=bool))


class IntegrationStopped(RuntimeError):
    """An integration stopped by one of its :class:`IntegrationLimits`.

    Parameters
    ----------
    reason : {"bound", "non-finite", "rhs_calls", "wall_time"}
        Which limit: a state left its bound, a state is not finite, or a
        budget (right-hand-side evaluations, wall time) is exhausted.
    t : float
        Time reached (s): that of the offending state, or of the last
        accepted step when a budget ran out.
    index : int
        Index of the offending state (-1 for a budget).
    value : float
        The offending state's value (NaN for a budget).
    bound : float
        Its bound (NaN for a budget).
    used, limit : float
        Budget used and allowed (0 for a state).
    """

    def __init__(
        self, reason: str, t: float, *, index: int = -1, value: float = np.nan,
        bound: float = np.nan, used: float = 0.0, limit: float = 0.0,
    ) -> None:
        self.reason, self.t, self.index = reason, float(t), int(index)
        self.value, self.bound = float(value), float(bound)
        self.used, self.limit = used, limit
        if reason in ("bound", "non-finite"):
            text = (f"state {index} = {value:.6g} (bound {bound:.6g}) at t = {t:.6g} s")
        else:
            text = f"{reason} budget exhausted ({used:.6g} of {limit:.6g}) at t = {t:.6g} s"
        super().__init__(text)


@dataclass(frozen=True)
class IntegrationLimits:
    """Bounds on the states and budgets of one integration.

    Parameters
    ----------
    state_bound : ndarray, shape (n,), optional
        ``|y[i]| <= state_bound[i]`` for every accepted state (``inf``: no
        bound).  A non-finite state is out of bounds for any bound.  Default:
        no bounds, only the finiteness check.
    max_rhs_calls : int, optional
        Largest number of right-hand-side evaluations, those of a compiled
        BDF's finite-difference Jacobians included (default: none).
    max_wall_time : float, optional
        Largest wall time (s) of the integration (default: none).  The
        compiled loops check it each time they return to Python (after
        ``chunk`` accepted steps or :data:`PAUSE_EVALUATIONS` evaluations).

    Raises
    ------
    ValueError
        If a bound or budget is not positive (or NaN).
    """

    state_bound: np.ndarray | None = None
    max_rhs_calls: int | None = None
    max_wall_time: float | None = None

    def __post_init__(self) -> None:
        if self.state_bound is not None:
            bound = np.asarray(self.state_bound, dtype=float).reshape(-1)
            if not np.all(bound > 0):
                raise ValueError(f"state_bound must be positive (inf for none), got {bound}")
            object.__setattr__(self, "state_bound", bound)
        if self.max_rhs_calls is not None and not (
            isinstance(self.max_rhs_calls, (int, np.integer))
            and not isinstance(self.max_rhs_calls, bool) and self.max_rhs_calls > 0
        ):
            raise ValueError(
                f"max_rhs_calls must be a positive integer, got {self.max_rhs_calls!r}"
            )
        if self.max_wall_time is not None and not float(self.max_wall_time) > 0:
            raise ValueError(f"max_wall_time must be positive, got {self.max_wall_time!r}")

    def bound_vector(self, n: int) -> np.ndarray:
        """``state_bound`` as a contiguous vector of ``n`` entries (``inf`` if unset)."""
        if self.state_bound is None:
            return np.full(n, np.inf)
        if self.state_bound.shape != (n,):
            raise ValueError(
                f"state_bound must have {n} entries (one per state), got {self.state_bound.size}"
            )
        return np.ascontiguousarray(self.state_bound)

    def rhs_budget(self) -> int:
        """``max_rhs_calls``, or the largest int64 when unset."""
        return int(np.iinfo(np.int64).max if self.max_rhs_calls is None else self.max_rhs_calls)

    def check_state(self, t: float, y: np.ndarray) -> None:
        """Raise :class:`IntegrationStopped` if ``y`` is out of bounds or not finite."""
        y = np.asarray(y, dtype=float)
        bound = self.bound_vector(y.size)
        bad = ~(np.abs(y) <= bound)
        if np.any(bad):
            i = int(np.argmax(bad))
            reason = "bound" if np.isfinite(y[i]) else "non-finite"
            raise IntegrationStopped(reason, t, index=i, value=float(y[i]), bound=float(bound[i]))

    def check_budgets(self, t: float, calls: int, elapsed: float) -> None:
        """Raise :class:`IntegrationStopped` if a budget is exhausted."""
        if calls >= self.rhs_budget():
            raise IntegrationStopped("rhs_calls", t, used=calls, limit=self.rhs_budget())
        if self.max_wall_time is not None and elapsed > self.max_wall_time:
            raise IntegrationStopped(
                "wall_time", t, used=elapsed, limit=float(self.max_wall_time)
            )


class _PiecewiseDense(DenseOutput):
    """Dense output of one ``step`` call: one SciPy interpolant per internal step."""

    def __init__(self, t_old: float, t: float, evaluate: Any, n: int) -> None:
        super().__init__(t_old, t)
        self._evaluate = evaluate
        self._n = n

    def _call_impl(self, t: np.ndarray) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        order = np.argsort(ts, kind="stable")
        out = np.empty((ts.size, self._n))  # one row per time
        self._evaluate(np.ascontiguousarray(ts[order]), out)
        y = np.empty((self._n, ts.size))
        y[:, order] = out.T
        return y[:, 0] if np.ndim(t) == 0 else y


class _CompiledSolver(OdeSolver):
    """Common part of the compiled solvers: validation, binding and counters.

    Subclasses are made by :func:`compiled_method`, which sets the class
    attributes ``_evaluate`` (the compiled evaluation), ``_jacobian`` (an
    analytic Jacobian or None), ``_jac_setup`` and ``_theta_source``.
    """

    t: float
    y: np.ndarray
    _evaluate: ClassVar[Any] = None
    _jacobian: ClassVar[Any] = None
    _jac_setup: ClassVar[Any] = None
    _theta_source: ClassVar[Any] = np.zeros(0)
    #: Accepted steps advanced in compiled code per ``step`` call.
    chunk: ClassVar[int] = 256

    def __init__(
        self, fun: Any, t0: float, y0: Any, t_bound: float, vectorized: bool = False,
        max_step: float = np.inf, rtol: float = 1e-3, atol: Any = 1e-6,
        first_step: float | None = None, limits: IntegrationLimits | None = None,
        **extraneous: Any,
    ) -> None:
        if self._evaluate is None:
            raise TypeError(
                f"{type(self).__name__} must be bound to a fused system: use "
                "fjctl.integrators.compiled_method(evaluate, method) or FusedSystem.ode_method"
            )
        extraneous.pop("jac", None)  # the compiled Jacobian is used instead
        if extraneous:
            raise TypeError(f"unexpected solver options: {sorted(extraneous)}")
        super().__init__(fun, t0, y0, t_bound, vectorized, support_complex=False)
        if self.direction < 0:
            raise ValueError("the compiled solvers integrate forward in time only (t_bound > t0)")
        if not np.isinf(max_step) and not max_step > 0:
            raise ValueError(f"max_step must be positive, got {max_step!r}")
        if first_step is not None:
            raise ValueError("first_step is not supported by the compiled solvers")
        self.max_step = float(max_step)
        rtol = float(rtol)
        if rtol < 100 * _EPS:  # as scipy.integrate._ivp.common.validate_tol
            warnings.warn(f"rtol is too low, setting it to {100 * _EPS}", stacklevel=3)
            rtol = 100 * _EPS
        self.rtol = rtol
        atol_arr = np.broadcast_to(np.asarray(atol, dtype=float), (self.n,)).copy()
        if np.any(atol_arr < 0):
            raise ValueError("atol must be non-negative")
        self.atol = atol_arr
        self.y = np.array(self.y, dtype=np.float64)
        # Read now, not when the class was made: input_output_response
        # updates the system's parameters just before it integrates.
        theta = type(self)._theta_source
        self._theta = np.ascontiguousarray(
            np.asarray(theta() if callable(theta) else theta, dtype=float).reshape(-1)
        )
        # fun, Jacobian, LU; [3]: index of a state out of bounds; [4]:
        # evaluations inside finite-difference Jacobians
        self.counters = np.zeros(5, dtype=np.int64)
        if limits is None:
            limits = IntegrationLimits()
        elif not isinstance(limits, IntegrationLimits):
            raise TypeError(f"limits must be IntegrationLimits, got {type(limits).__name__}")
        self.limits = limits
        self._bound = limits.bound_vector(self.n)
        self._started: float | None = None  # wall clock, from the first step
        self._dense: DenseOutput | None = None
        self._start_pending = True  # the first compiled call initialises
        self._failed = False

    def _sync_counters(self) -> None:
        self.nfev, self.njev, self.nlu = (int(c) for c in self.counters[:3])

    @property
    def evaluations(self) -> int:
        """Evaluations so far, the finite-difference Jacobians' included (the budgeted count)."""
        return int(self.counters[0] + self.counters[4])

    def _fev_limits(self) -> tuple[int, int]:
        """``(fev_pause, fev_budget)`` for the next compiled call; starts the clock."""
        if self._started is None:
            self._started = time.perf_counter()
        budget = self.limits.rhs_budget()
        return min(budget, self.evaluations + PAUSE_EVALUATIONS), budget

    def _check_limits(self, status: int, t: float, y: np.ndarray) -> None:
        """Raise :class:`IntegrationStopped` for a state out of bounds or a spent budget."""
        if status == OUT_OF_BOUNDS:
            i = int(self.counters[3])
            reason = "bound" if np.isfinite(y[i]) else "non-finite"
            raise IntegrationStopped(
                reason, t, index=i, value=float(y[i]), bound=float(self._bound[i])
            )
        assert self._started is not None
        if status == FINISHED:
            return
        self.limits.check_budgets(t, self.evaluations, time.perf_counter() - self._started)

    def _dense_output_impl(self) -> DenseOutput:
        assert self._dense is not None
        return self._dense


class CompiledRK45(_CompiledSolver):
    """:class:`scipy.integrate.RK45` with its step loop compiled (see the module doc).
    """

    def __init__(self, fun: Any, t0: float, y0: Any, t_bound: float, **options: Any) -> None:
        super().__init__(fun, t0, y0, t_bound, **options)
        # f and the initial step are computed by the first compiled call
        self.f = np.zeros(self.n)
        self.h_abs = 0.0
        stages = RK45.n_stages
        self._tableau = tuple(
            np.ascontiguousarray(a, dtype=float) for a in (RK45.A, RK45.B, RK45.C, RK45.E, RK45.P)
        )
        self._K = np.empty((stages + 1, self.n))
        m = self.chunk
        self._t_old = np.empty(m)
        self._t_new = np.empty(m)
        self._y_old = np.empty((m, self.n))
        self._q = np.empty((m, self.n, RK45.P.shape[1]))

    def _step_impl(self) -> tuple[bool, str | None]:
        if self._failed:
            return False, self.TOO_SMALL_STEP
        A, B, C, E, P = self._tableau
        loop = compiled_loop("RK45")  # compiled (or loaded) before the clock starts
        fev_pause, fev_budget = self._fev_limits()
        status, steps, t, h_abs = loop(
            self._evaluate, self._start_pending, float(self.t), self.y, self.f, self.h_abs,
            float(self.t_bound), self.max_step, self.rtol, self.atol, self._theta,
            A, B, C, E, P, self._K, self.chunk, self._t_old, self._t_new, self._y_old,
            self._q, self.counters, self._bound, fev_pause, fev_budget,
        )
        self._sync_counters()
        self._check_limits(status, float(t), self.y)
        self._start_pending = False
        self.h_abs = float(h_abs)
        if steps == 0:
            return False, self.TOO_SMALL_STEP
        self.t = float(t)
        t_old, t_new = self._t_old[:steps].copy(), self._t_new[:steps].copy()
        y_old, q = self._y_old[:steps].copy(), self._q[:steps].copy()

        def evaluate(ts: np.ndarray, out: np.ndarray) -> None:
            rk_dense_eval(ts, t_old, t_new, y_old, q, out)

        self._dense = _PiecewiseDense(float(t_old[0]), self.t, evaluate, self.n)
        # the steps before a failure are kept; the next call fails at once
        self._failed = status == STEP_TOO_SMALL
        return True, None


#: Constructor arguments of both compiled solvers, appended to their docstrings.
_CONSTRUCTOR_DOC = """
    Parameters
    ----------
    fun : callable
        The right-hand side :func:`scipy.integrate.solve_ivp` passes; not
        called (the compiled loop calls the bound derivative instead).
    t0 : float
        Initial time.
    y0 : array_like, shape (n,)
        Initial state.
    t_bound : float
        Final time, larger than ``t0``.
    **options
        ``rtol``, ``atol`` (scalar or per state), ``max_step`` and
        ``vectorized`` (ignored), as for SciPy's solver; ``jac`` is ignored.
        ``limits`` (:class:`IntegrationLimits`): state bounds and budgets,
        checked in the compiled loop (bounds, evaluations) and after each
        compiled call (wall time); exceeding one raises
        :class:`IntegrationStopped`.

    Raises
    ------
    TypeError
        If the class is not bound (use :func:`compiled_method`), an option
        is unknown or ``limits`` is not :class:`IntegrationLimits`.
    ValueError
        If ``t_bound <= t0``, ``max_step`` is not positive, ``atol`` is
        negative or ``first_step`` is given.
"""


class CompiledBDF(_CompiledSolver):
    """:class:`scipy.integrate.BDF` with its step loop compiled (see the module doc).

    The Jacobian is the bound analytic one, or forward differences of the
    evaluation grouped by its sparsity (``jac`` options are ignored); it is
    evaluated at the start and again only when Newton's iterations
    fail to converge, as in SciPy.
    """

    def __init__(self, fun: Any, t0: float, y0: Any, t_bound: float, **options: Any) -> None:
        super().__init__(fun, t0, y0, t_bound, **options)
        TH = self._theta
        self.newton_tol = max(10 * _EPS / self.rtol, min(0.03, self.rtol**0.5))
        if self._jacobian is None:
            # forward differences grouped by the pattern jac_setup finds
            self.jac_args = tuple(
                np.ascontiguousarray(a, dtype=np.int64)
                for a in self._jac_setup(float(t0), self.y, TH)
            )
        else:
            self.jac_args = (np.zeros(0, dtype=np.int64),) * 3
        # the derivative, the initial step, D[1] and the Jacobian are
        # computed by the first compiled call
        self.h_abs = 0.0
        self.J = np.zeros((self.n, self.n))
        self.D = np.zeros((_BDF_MAX_ORDER + 3, self.n))
        self.D[0] = self.y
        self.order = 1
        self.n_equal_steps = 0
        self._LU = np.empty((self.n, self.n))
        self._piv = np.empty(self.n, dtype=np.int32)
        self._have_lu = False
        m = self.chunk
        self._t_old = np.empty(m)
        self._t_new = np.empty(m)
        self._h = np.empty(m)
        self._orders = np.empty(m, dtype=np.int64)
        self._d = np.zeros((m, _BDF_MAX_ORDER + 1, self.n))

    def _step_impl(self) -> tuple[bool, str | None]:
        if self._failed:
            return False, self.TOO_SMALL_STEP
        analytic = self._jacobian is not None
        loop = compiled_loop("BDF")  # compiled (or loaded) before the clock starts
        fev_pause, fev_budget = self._fev_limits()
        status, steps, t, order, n_equal, h_abs, have_lu = loop(
            self._evaluate, self._jacobian if analytic else _no_jacobian, analytic,
            self._start_pending, float(self.t), self.D, self.order, self.n_equal_steps,
            self.h_abs, self.J, self._LU, self._piv, self._have_lu, float(self.t_bound),
            self.max_step, self.rtol, self.atol, self.newton_tol, self._theta, *self.jac_args,
            _ALPHA, _GAMMA, _ERROR_CONST, self.chunk, self._t_old, self._t_new, self._h,
            self._orders, self._d, self.counters, self._bound, fev_pause, fev_budget,
        )
        self._sync_counters()
        self._check_limits(status, float(t), self.D[0])
        self._start_pending = False
        self.order, self.n_equal_steps = int(order), int(n_equal)
        self.h_abs, self._have_lu = float(h_abs), bool(have_lu)
        if steps == 0:
            return False, self.TOO_SMALL_STEP
        self.t = float(t)
        self.y = self.D[0].copy()
        t_old, t_new = self._t_old[:steps].copy(), self._t_new[:steps].copy()
        h, orders, d = self._h[:steps].copy(), self._orders[:steps].copy(), self._d[:steps].copy()

        def evaluate(ts: np.ndarray, out: np.ndarray) -> None:
            bdf_dense_eval(ts, t_old, t_new, h, orders, d, out)

        self._dense = _PiecewiseDense(float(t_old[0]), self.t, evaluate, self.n)
        self._failed = status == STEP_TOO_SMALL
        return True, None


for _solver in (CompiledRK45, CompiledBDF):
    _solver.__doc__ = (_solver.__doc__ or "") + _CONSTRUCTOR_DOC


def compiled_method(
    evaluate: Any,
    method: str,
    theta: Any = (),
    *,
    jacobian: Any = None,
    jac_setup: Any = None,
) -> type[_CompiledSolver]:
    """An :class:`~scipy.integrate.OdeSolver` class bound to a compiled evaluation.

    Parameters
    ----------
    evaluate : numba dispatcher
        ``evaluate(t, x, u, TH) -> (dx, y)`` (:data:`EVALUATION_TYPE`): the
        compiled derivative ``dx`` (and outputs ``y``, unused), called with
        an empty ``u``.  A fused system's ``fused_eval``.
    method : {"RK45", "BDF"}
        The SciPy method to run compiled.
    theta : array_like or callable
        The parameter vector ``TH`` passed to ``evaluate``, or a function
        without arguments returning it when the solver is created (a fused
        system's parameters change when a simulation overrides them).
    jacobian : numba dispatcher, optional
        ``jacobian(t, x, u, TH) -> ndarray (n, n)`` (:data:`JACOBIAN_TYPE`),
        for BDF.  By default BDF takes forward differences of ``evaluate``,
        grouped by the sparsity pattern ``jac_setup`` returns.
    jac_setup : callable, optional
        ``jac_setup(t0, y0, TH) -> (col_ptr, rows, group)``, called once when
        a BDF solver without ``jacobian`` is created (a fused system detects
        its Jacobian's sparsity there); by default :func:`dense_pattern`.

    Returns
    -------
    type
        A subclass of :class:`CompiledRK45` or :class:`CompiledBDF`, to pass
        as ``method`` to :func:`scipy.integrate.solve_ivp` (or as
        ``solve_ivp_method`` to :func:`control.input_output_response`).

    Raises
    ------
    ValueError
        If ``method`` has no compiled port.
    TypeError
        If ``evaluate`` or ``jacobian`` is not a numba dispatcher.
    """
    from numba.core.dispatcher import Dispatcher

    bases = {"RK45": CompiledRK45, "BDF": CompiledBDF}
    if method not in bases:
        raise ValueError(f"method must be one of {COMPILED_METHODS}, got {method!r}")
    for name, fn in (("evaluate", evaluate), ("jacobian", jacobian)):
        if fn is not None and not isinstance(fn, Dispatcher):
            raise TypeError(
                f"{name} must be a numba-compiled function (numba.njit), got {type(fn).__name__}"
            )
    if jac_setup is None:
        def jac_setup(t0: float, y0: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, ...]:
            return dense_pattern(y0.size)
    attrs = {
        "_evaluate": staticmethod(evaluate),
        "_jacobian": None if jacobian is None else staticmethod(jacobian),
        "_jac_setup": staticmethod(jac_setup),
        "_theta_source": staticmethod(theta) if callable(theta) else np.asarray(theta, float),
    }
    return type(f"Compiled{method}Bound", (bases[method],), attrs)
