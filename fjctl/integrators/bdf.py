"""The step loop of :class:`scipy.integrate.BDF`, compiled.

Variable order 1-5 with the NDF coefficients, quasi-constant step size in
the difference array ``D`` and simplified Newton iterations with a reused
Jacobian and LU factorisation, statement for statement from
``scipy/integrate/_ivp/bdf.py``.  The Jacobian is an analytic one or the
grouped forward differences of :mod:`fjctl.integrators.jacobian`.
:func:`bdf_advance` is compiled with one explicit signature by
:func:`fjctl.integrators.compiled_loop`.
"""

from __future__ import annotations

import numpy as np

from .common import (
    BUDGET_EXHAUSTED,
    FINISHED,
    OUT_OF_BOUNDS,
    RUNNING,
    STEP_TOO_SMALL,
    copy1,
    copy2,
    first_out_of_bounds,
    initial_step,
    jit,
    jit_generic,
    min_step,
    rms_norm,
)
from .jacobian import grouped_fd_jacobian
from .linalg import lu_factor, lu_solve

__all__: list[str] = []

# SciPy's constants (scipy/integrate/_ivp/bdf.py).
MAX_ORDER, NEWTON_MAXITER = 5, 4
MIN_FACTOR, MAX_FACTOR = 0.2, 10.0

KAPPA = np.array([0.0, -0.1850, -1.0 / 9.0, -0.0823, -0.0415, 0.0])
GAMMA = np.hstack((0.0, np.cumsum(1.0 / np.arange(1, MAX_ORDER + 1))))
ALPHA = (1.0 - KAPPA) * GAMMA
ERROR_CONST = KAPPA * GAMMA + 1.0 / np.arange(1, MAX_ORDER + 2)


@jit
def change_d(D, order, factor):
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
            copy2(R, M)
        else:
            copy2(U, M)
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
    copy2(D[:m], new)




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
    :func:`~fjctl.integrators.grouped_fd_jacobian` with the pattern ``(col_ptr, rows, group)``
    (``jac`` is then not called).
    With ``start`` (``D[0]`` holding the initial state) it first does what
    ``BDF.__init__`` does: the derivative, the initial step, ``D[1]`` and
    the Jacobian.  ``bound``, ``fev_pause`` and ``fev_budget`` limit the
    states and evaluations as in :func:`~fjctl.integrators.rk45.rk45_advance` (``counters[3]`` the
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
        copy2(J, bdf_jacobian(fun, jac, analytic_jac, t, D[0], U, TH, col_ptr, rows, group))
        counters[0] += 2
        counters[1] += 1
        counters[4] += jac_evals
    for k in range(max_steps):
        h_min = min_step(t)
        if h_abs > max_step:
            change_d(D, order, max_step / h_abs)
            h_abs = max_step
            n_equal_steps = 0
        elif h_abs < h_min:
            change_d(D, order, h_min / h_abs)
            h_abs = h_min
            n_equal_steps = 0
        current_jac = False
        n_iter = 0
        while True:  # until a step is accepted
            if counters[0] + counters[4] >= fev_budget:
                return BUDGET_EXHAUSTED, k, t, order, n_equal_steps, h_abs, have_lu
            if h_abs < h_min:
                return STEP_TOO_SMALL, k, t, order, n_equal_steps, h_abs, have_lu
            t_new = t + h_abs
            if t_new - t_bound > 0:
                t_new = t_bound
                change_d(D, order, abs(t_new - t) / h_abs)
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
                    lu_factor(LU, piv)
                    counters[2] += 1
                    have_lu = True
                # solve_bdf_system: simplified Newton iterations
                copy1(y_new, y_predict)
                d[:] = 0.0
                dy_norm_old = -1.0
                for it in range(NEWTON_MAXITER):
                    n_iter = it + 1
                    f = fun(t_new, y_new, U, TH)[0]
                    counters[0] += 1
                    if not np.all(np.isfinite(f)):
                        break
                    for i in range(n):
                        dy[i] = c * f[i] - psi[i] - d[i]
                    lu_solve(LU, piv, dy)
                    dy_norm = rms_norm(dy, scale)
                    rate = -1.0 if dy_norm_old < 0 else dy_norm / dy_norm_old
                    if rate >= 0 and (
                        rate >= 1
                        or rate ** (NEWTON_MAXITER - it) / (1 - rate) * dy_norm > newton_tol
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
                    copy2(J, bdf_jacobian(fun, jac, analytic_jac, t_new, y_predict, U, TH,
                                        col_ptr, rows, group))
                    counters[1] += 1
                    counters[4] += jac_evals
                    have_lu = False
                    current_jac = True
            if not converged:
                factor = 0.5
                h_abs *= factor
                change_d(D, order, factor)
                n_equal_steps = 0
                have_lu = False
                continue
            safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + n_iter)
            for i in range(n):
                scale[i] = atol[i] + rtol * abs(y_new[i])
                err[i] = error_const[order] * d[i]
            error_norm = rms_norm(err, scale)
            if error_norm > 1:
                factor = max(MIN_FACTOR, safety * error_norm ** (-1.0 / (order + 1)))
                h_abs *= factor
                change_d(D, order, factor)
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
                error_m_norm = rms_norm(err, scale)
            if order < MAX_ORDER:
                for i in range(n):
                    err[i] = error_const[order + 1] * D[order + 2, i]
                error_p_norm = rms_norm(err, scale)
            norms = (error_m_norm, error_norm, error_p_norm)
            best, best_factor = 0, -1.0
            for j in range(3):
                e = norms[j]
                fac = np.inf if e == 0.0 else e ** (-1.0 / (order + j))
                if fac > best_factor:  # np.argmax: first maximum
                    best, best_factor = j, fac
            order += best - 1
            factor = min(MAX_FACTOR, safety * best_factor)
            h_abs *= factor
            change_d(D, order, factor)
            n_equal_steps = 0
            have_lu = False
        t_out[k] = t
        h_out[k] = h_abs
        order_out[k] = order
        copy2(d_out[k, : order + 1], D[: order + 1])
        bad = first_out_of_bounds(D[0], bound)
        if bad >= 0:
            counters[3] = bad
            return OUT_OF_BOUNDS, k + 1, t, order, n_equal_steps, h_abs, have_lu
        if t - t_bound >= 0:
            return FINISHED, k + 1, t, order, n_equal_steps, h_abs, have_lu
        if counters[0] + counters[4] >= fev_pause:
            return RUNNING, k + 1, t, order, n_equal_steps, h_abs, have_lu
    return RUNNING, max_steps, t, order, n_equal_steps, h_abs, have_lu


@jit_generic
def bdf_jacobian(fun, jac, analytic, t, x, U, TH, col_ptr, rows, group):
    """The Jacobian BDF uses: ``jac``'s, or grouped forward differences of ``fun``."""
    if analytic:
        return jac(t, x, U, TH)
    return grouped_fd_jacobian(fun, t, x, U, TH, col_ptr, rows, group)


@jit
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


@jit
def no_jacobian(t, x, u, TH):
    """Placeholder of :data:`JACOBIAN_TYPE` for BDF with forward differences (never called)."""
    return np.zeros((0, 0))
