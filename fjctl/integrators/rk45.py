"""The step loop of :class:`scipy.integrate.RK45`, compiled.

Dormand-Prince 5(4) with SciPy's step-size control, Hairer's initial step
and the quartic dense output, statement for statement from
``scipy/integrate/_ivp/rk.py``; the Butcher tableau is SciPy's own
(``RK45.A``, ``B``, ``C``, ``E``, ``P``), passed in as arrays.
:func:`rk45_advance` is compiled with one explicit signature by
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
    first_out_of_bounds,
    initial_step,
    jit,
    min_step,
    rms_norm,
)

__all__: list[str] = []

# SciPy's constants (scipy/integrate/_ivp/rk.py).
SAFETY, MIN_FACTOR, MAX_FACTOR = 0.9, 0.2, 10.0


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
        copy1(f, fun(t, y, U, TH)[0])
        h_abs = initial_step(fun, t, y, f, t_bound, max_step, 4, rtol, atol, U, TH)
        counters[0] += 2
    y_new = np.empty(n)
    ys = np.empty(n)
    scale = np.empty(n)
    err = np.empty(n)
    for k in range(max_steps):
        h_min = min_step(t)
        if h_abs > max_step:
            h_abs = max_step
        elif h_abs < h_min:
            h_abs = h_min
        step_rejected = False
        while True:
            if counters[0] + counters[4] >= fev_budget:
                return BUDGET_EXHAUSTED, k, t, h_abs
            if h_abs < h_min:
                return STEP_TOO_SMALL, k, t, h_abs
            t_new = t + h_abs
            if t_new - t_bound > 0:
                t_new = t_bound
            h = t_new - t
            h_abs = abs(h)
            # rk_step: stages in the rows of K, K[0] = f, K[-1] = f_new
            copy1(K[0], f)
            for s in range(1, n_stages):
                # ys = y + h sum_j A[s, j] K[j], in place (no temporaries per stage)
                for i in range(n):
                    acc = y[i]
                    for j in range(s):
                        a = A[s, j] * h
                        if a != 0.0:
                            acc += a * K[j, i]
                    ys[i] = acc
                copy1(K[s], fun(t + C[s] * h, ys, U, TH)[0])
            for i in range(n):
                acc = 0.0
                for j in range(n_stages):
                    acc += K[j, i] * B[j]
                y_new[i] = y[i] + h * acc
            f_new = fun(t + h, y_new, U, TH)[0]
            counters[0] += n_stages
            copy1(K[n_stages], f_new)
            for i in range(n):
                scale[i] = atol[i] + max(abs(y[i]), abs(y_new[i])) * rtol
                acc = 0.0
                for j in range(n_stages + 1):
                    acc += K[j, i] * E[j]
                err[i] = acc * h
            error_norm = rms_norm(err, scale)
            if error_norm < 1.0:
                if error_norm == 0.0:
                    factor = MAX_FACTOR
                else:
                    factor = min(MAX_FACTOR, SAFETY * error_norm**error_exponent)
                if step_rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            h_abs *= max(MIN_FACTOR, SAFETY * error_norm**error_exponent)
            step_rejected = True
        t_old_out[k] = t
        t_out[k] = t_new
        copy1(y_old_out[k], y)
        for i in range(n):  # Q = K^T P (RK45._dense_output_impl)
            for j in range(P.shape[1]):
                acc = 0.0
                for s in range(n_stages + 1):
                    acc += K[s, i] * P[s, j]
                q_out[k, i, j] = acc
        t = t_new
        copy1(y, y_new)
        copy1(f, f_new)
        bad = first_out_of_bounds(y, bound)
        if bad >= 0:
            counters[3] = bad
            return OUT_OF_BOUNDS, k + 1, t, h_abs
        if t - t_bound >= 0:
            return FINISHED, k + 1, t, h_abs
        if counters[0] + counters[4] >= fev_pause:
            return RUNNING, k + 1, t, h_abs
    return RUNNING, max_steps, t, h_abs


@jit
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
