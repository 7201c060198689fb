/*
 * bdf.c -- scipy.integrate.BDF in C99: variable order 1-5 with the NDF
 * (kappa) coefficients, the quasi-constant step size of the difference
 * array D, simplified Newton iterations with SciPy's convergence test, the
 * LU factors of I - c J (partial pivoting) reused until SciPy would refresh
 * them, and the dense output, statement for statement from
 * scipy/integrate/_ivp/bdf.py.
 *
 * Public:
 *   size_t fj_bdf_work_size(int n);
 *   int fj_bdf_solve(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0,
 *                    double t_end, int n_eval, const double *t_eval, double *y_eval,
 *                    const fj_ivp_options *opt, double *work, fj_ivp_stats *stats);
 *   size_t fj_fd_jacobian_work_size(int n);
 *   int fj_fd_jacobian(fj_rhs_fn rhs, void *ctx, int n, double t, const double *x,
 *                      const int *col_ptr, const int *rows, const int *group,
 *                      double *jac, double *work);
 * (fj_ivp.h documents the solver's arguments, status codes and statistics.)
 *
 * The Jacobian is opt->jac, or else forward differences (fj_fd_jacobian)
 * with fjctl's step rule (fjctl/integrators/jacobian.py), not SciPy's
 * num_jac: state j is perturbed by h_j = sqrt(eps) max(|x_j|, 1), rounded to
 * h_j = (x_j + h_j) - x_j so that the step divided by is the step taken;
 * with a pattern (opt->col_ptr, rows, group) the columns of one group are
 * perturbed together.  A Jacobian costs 1 + (number of groups) RHS calls, n
 * groups when dense; they count in stats->n_jac_rhs and in the budget.
 *
 * Stops (not in SciPy) are those of rk45.c: the accepted state (SciPy's
 * y_new) is compared with the bounds; every RHS call or Jacobian is made
 * only if it fits in opt->max_rhs; and when the step becomes too small in a
 * step whose Newton iterations met a right-hand side that was not finite at
 * a finite state, the status is NON_FINITE, stats->index the first such
 * component.  (A Jacobian refreshed there may be NaN; SciPy keeps it while
 * it halves the step, and so does this port, so the stop can come before
 * the time from which the right-hand side is not finite.)
 */
#include "fj_ivp.h"

#define FJ_BDF_MAX_ORDER 5
#define FJ_BDF_NEWTON_MAXITER 4
#define FJ_BDF_ROWS (FJ_BDF_MAX_ORDER + 3) /* rows of the difference array D */

/* Doubles of work fj_fd_jacobian needs for n states. */
size_t fj_fd_jacobian_work_size(int n)
{
    return n > 0 ? (size_t)n * 4 : 0;
}

/* RHS calls of one fj_fd_jacobian: 1 + the number of groups (n when dense). */
static int fj_fd_jacobian_calls(int n, const int *group)
{
    int j, groups = group == NULL ? n : 0;
    if (group != NULL)
        for (j = 0; j < n; j++)
            if (group[j] + 1 > groups)
                groups = group[j] + 1;
    return 1 + groups;
}

/* Forward-difference Jacobian of rhs at (t, x) into jac (row-major n x n):
 * jac[i * n + j] = (f(x + h_j e_j)_i - f(x)_i) / h_j with the step of the
 * file comment.  With col_ptr, rows and group all non-NULL, only the
 * entries of the compressed-column pattern are computed (the others are
 * zero) and the columns of one group, which must share no row, are
 * perturbed in one call.  work holds fj_fd_jacobian_work_size(n) doubles.
 * Returns the number of RHS calls made. */
int fj_fd_jacobian(fj_rhs_fn rhs, void *ctx, int n, double t, const double *x,
                   const int *col_ptr, const int *rows, const int *group, double *jac,
                   double *work)
{
    double *f0 = work, *fp = work + n, *xp = work + 2 * (size_t)n, *step = work + 3 * (size_t)n;
    int i, j, g, p, calls = 1, sparse = col_ptr != NULL && rows != NULL && group != NULL;
    int n_groups = sparse ? fj_fd_jacobian_calls(n, group) - 1 : n;
    if (n <= 0)
        return 0;
    rhs(ctx, t, x, f0);
    for (j = 0; j < n; j++) {
        double h = 0x1p-26 * fj_pymax(fabs(x[j]), 1.0); /* sqrt(eps) */
        step[j] = (x[j] + h) - x[j];
        xp[j] = x[j];
    }
    if (sparse)
        memset(jac, 0, (size_t)n * (size_t)n * sizeof(double));
    for (g = 0; g < n_groups; g++) {
        for (j = 0; j < n; j++)
            if (sparse ? group[j] == g : j == g)
                xp[j] = x[j] + step[j];
        rhs(ctx, t, xp, fp);
        calls += 1;
        for (j = 0; j < n; j++) {
            if (!(sparse ? group[j] == g : j == g))
                continue;
            xp[j] = x[j];
            if (sparse) {
                for (p = col_ptr[j]; p < col_ptr[j + 1]; p++) {
                    i = rows[p];
                    jac[(size_t)i * n + j] = (fp[i] - f0[i]) / step[j];
                }
            } else {
                for (i = 0; i < n; i++)
                    jac[(size_t)i * n + j] = (fp[i] - f0[i]) / step[j];
            }
        }
    }
    return calls;
}

/* Doubles of work fj_bdf_solve needs for n states. */
size_t fj_bdf_work_size(int n)
{
    size_t m = n > 0 ? (size_t)n : 0;
    /* D, 8 vectors, the pivots, J and LU, the forward differences' work */
    return m * (FJ_BDF_ROWS + 8 + 1) + 2 * m * m + fj_fd_jacobian_work_size(n);
}

/* scipy's compute_R(order, factor) into r ((order + 1) x (order + 1)). */
static void fj_bdf_compute_r(int order, double factor, double r[6][6])
{
    int i, j, m = order + 1;
    for (j = 0; j < m; j++)
        r[0][j] = 1.0;
    for (i = 1; i < m; i++) {
        r[i][0] = 0.0;
        for (j = 1; j < m; j++)
            r[i][j] = ((double)(i - 1) - factor * j) / i;
    }
    for (i = 1; i < m; i++) /* cumulative product down the columns */
        for (j = 0; j < m; j++)
            r[i][j] *= r[i - 1][j];
}

/* scipy's change_D: rescale the differences D[0..order] to a step changed
 * by `factor`, D[:m] = (R U)^T D[:m]. */
static void fj_bdf_change_d(int n, double *d, int order, double factor)
{
    double r[6][6], u[6][6], ru[6][6], col[6];
    int i, j, s, m = order + 1;
    fj_bdf_compute_r(order, factor, r);
    fj_bdf_compute_r(order, 1.0, u);
    for (i = 0; i < m; i++)
        for (j = 0; j < m; j++) {
            double acc = 0.0;
            for (s = 0; s < m; s++)
                acc += r[i][s] * u[s][j];
            ru[i][j] = acc;
        }
    for (i = 0; i < n; i++) {
        for (s = 0; s < m; s++)
            col[s] = d[(size_t)s * n + i];
        for (j = 0; j < m; j++) {
            double acc = 0.0;
            for (s = 0; s < m; s++)
                acc += ru[s][j] * col[s];
            d[(size_t)j * n + i] = acc;
        }
    }
}

/* LU with partial pivoting of the row-major n x n matrix a, in place
 * (unit lower L below the diagonal, U on and above): row c was swapped with
 * row piv[c] (stored as a double).  The first largest |pivot| is taken, and
 * the column below it is scaled by the pivot's reciprocal, as LAPACK's
 * getf2 does.  A zero pivot is left in place (the solve then gives inf or
 * NaN and Newton's iterations fail, as with SciPy's singular matrix). */
static void fj_lu_factor(int n, double *a, double *piv)
{
    int c, r, j, p;
    for (c = 0; c < n; c++) {
        double big = fabs(a[(size_t)c * n + c]), pivot;
        p = c;
        for (r = c + 1; r < n; r++)
            if (fabs(a[(size_t)r * n + c]) > big) {
                big = fabs(a[(size_t)r * n + c]);
                p = r;
            }
        piv[c] = (double)p;
        if (p != c)
            for (j = 0; j < n; j++) {
                double tmp = a[(size_t)c * n + j];
                a[(size_t)c * n + j] = a[(size_t)p * n + j];
                a[(size_t)p * n + j] = tmp;
            }
        pivot = a[(size_t)c * n + c];
        if (pivot == 0.0)
            continue;
        if (fabs(pivot) >= 0x1p-1022) {
            double inv = 1.0 / pivot;
            for (r = c + 1; r < n; r++)
                a[(size_t)r * n + c] *= inv;
        } else {
            for (r = c + 1; r < n; r++)
                a[(size_t)r * n + c] /= pivot;
        }
        for (r = c + 1; r < n; r++) {
            double l = a[(size_t)r * n + c];
            if (l != 0.0)
                for (j = c + 1; j < n; j++)
                    a[(size_t)r * n + j] -= l * a[(size_t)c * n + j];
        }
    }
}

/* Solves (L U) x = P b in place, with the factors of fj_lu_factor. */
static void fj_lu_solve(int n, const double *lu, const double *piv, double *b)
{
    int c, i, j;
    for (c = 0; c < n; c++) {
        int p = (int)piv[c];
        if (p != c) {
            double tmp = b[c];
            b[c] = b[p];
            b[p] = tmp;
        }
    }
    for (i = 1; i < n; i++) {
        double acc = b[i];
        for (j = 0; j < i; j++)
            acc -= lu[(size_t)i * n + j] * b[j];
        b[i] = acc;
    }
    for (i = n - 1; i >= 0; i--) {
        double acc = b[i];
        for (j = i + 1; j < n; j++)
            acc -= lu[(size_t)i * n + j] * b[j];
        b[i] = acc / lu[(size_t)i * n + i];
    }
}

/* The Jacobian at (t, x) into jac; counts it.  Returns 0, or FJ_IVP_BUDGET
 * (nothing evaluated) when its calls would exceed the budget. */
static int fj_bdf_jacobian(fj_rhs_fn rhs, void *ctx, int n, double t, const double *x,
                           const fj_ivp_options *opt, double *jac, double *fd_work,
                           fj_ivp_stats *stats)
{
    if (opt->jac != NULL) {
        opt->jac(ctx, t, x, jac);
    } else {
        if (fj_over_budget(opt, stats, fj_fd_jacobian_calls(n, opt->group)))
            return FJ_IVP_BUDGET;
        stats->n_jac_rhs += fj_fd_jacobian(rhs, ctx, n, t, x, opt->col_ptr, opt->rows,
                                           opt->group, jac, fd_work);
    }
    stats->n_jac += 1;
    return 0;
}

/* Writes the dense output of the step ending at t_new (differences d, step
 * h, order) at the t_eval points up to t_new; returns the next point. */
static int fj_bdf_dense(int n, double t_new, double h, int order, const double *d, int m,
                        int n_eval, const double *t_eval, double *y_eval)
{
    for (; m < n_eval && t_eval[m] <= t_new; m++) {
        double p[FJ_BDF_MAX_ORDER], te = t_eval[m];
        int i, j;
        for (j = 0; j < order; j++) {
            double x = (te - (t_new - h * j)) / (h * (1 + j));
            p[j] = j == 0 ? x : p[j - 1] * x;
        }
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (j = 0; j < order; j++)
                acc += d[(size_t)(j + 1) * n + i] * p[j];
            y_eval[(size_t)m * n + i] = acc + d[i];
        }
    }
    return m;
}

int fj_bdf_solve(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0, double t_end,
                 int n_eval, const double *t_eval, double *y_eval, const fj_ivp_options *opt,
                 double *work, fj_ivp_stats *stats)
{
    const double kappa[FJ_BDF_MAX_ORDER + 1] = {0.0, -0.1850, -1.0 / 9, -0.0823, -0.0415, 0.0};
    const double min_factor = 0.2, max_factor = 10.0;
    double gamma[FJ_BDF_MAX_ORDER + 1], alpha[FJ_BDF_MAX_ORDER + 1];
    double error_const[FJ_BDF_MAX_ORDER + 1];
    double *D, *y_predict, *scale, *psi, *y_new, *d, *dy, *err, *f, *piv, *J, *LU, *fd_work;
    double t, h_abs, rtol, newton_tol, max_step = opt != NULL ? opt->max_step : 0.0;
    const double *atol = opt != NULL ? opt->atol : NULL;
    int status, m = 0, i, j, order = 1, n_equal_steps = 0, have_lu = 0;

    status = fj_check_arguments(rhs, n, t0, y0, t_end, n_eval, t_eval, y_eval, opt, work, stats);
    if (status != FJ_IVP_SUCCESS)
        return status;
    if (n == 0) {
        stats->t = stats->t_last = t_end;
        stats->n_eval = n_eval;
        return FJ_IVP_SUCCESS;
    }
    gamma[0] = 0.0;
    for (j = 1; j <= FJ_BDF_MAX_ORDER; j++)
        gamma[j] = gamma[j - 1] + 1.0 / j;
    for (j = 0; j <= FJ_BDF_MAX_ORDER; j++) {
        alpha[j] = (1.0 - kappa[j]) * gamma[j];
        error_const[j] = kappa[j] * gamma[j] + 1.0 / (j + 1);
    }
    rtol = opt->rtol < 100 * FJ_EPS ? 100 * FJ_EPS : opt->rtol;
    newton_tol = fj_pymax(10 * FJ_EPS / rtol, fj_pymin(0.03, pow(rtol, 0.5)));
    D = work;
    y_predict = D + (size_t)FJ_BDF_ROWS * n;
    scale = y_predict + n;
    psi = scale + n;
    y_new = psi + n;
    d = y_new + n;
    dy = d + n;
    err = dy + n;
    f = err + n;
    piv = f + n;
    J = piv + n;
    LU = J + (size_t)n * n;
    fd_work = LU + (size_t)n * n;

    memcpy(D, y0, (size_t)n * sizeof(double));
    i = fj_first_out_of_bounds(n, D, opt->bound);
    if (i >= 0)
        return fj_stop_on_state(stats, t0, i, D, D);
    t = t0;
    if (t0 == t_end) { /* SciPy's corner case: no step, the constant solution */
        for (; m < n_eval; m++)
            memcpy(y_eval + (size_t)m * n, D, (size_t)n * sizeof(double));
        stats->n_eval = m;
        return FJ_IVP_SUCCESS;
    }
    if (fj_over_budget(opt, stats, 2))
        return FJ_IVP_BUDGET;
    rhs(ctx, t, D, f);
    stats->n_rhs += 1;
    i = fj_first_non_finite(n, f);
    if (i >= 0) {
        stats->index = i;
        stats->last_value = stats->value = D[i];
        return FJ_IVP_NON_FINITE;
    }
    h_abs = fj_initial_step(rhs, ctx, n, t, D, f, t_end, max_step, 1, rtol, atol, scale,
                            y_new, dy);
    stats->n_rhs += 1;
    for (i = 0; i < n; i++)
        D[n + i] = f[i] * h_abs;
    if (fj_bdf_jacobian(rhs, ctx, n, t, D, opt, J, fd_work, stats) != 0)
        return FJ_IVP_BUDGET;

    for (;;) { /* one accepted step */
        double h_min = fj_min_step(t), t_new, h, c, error_norm = 0.0, safety;
        int current_jac = 0, n_iter = 0, converged = 0, bad_index = -1;
        if (h_abs > max_step) {
            fj_bdf_change_d(n, D, order, max_step / h_abs);
            h_abs = max_step;
            n_equal_steps = 0;
        } else if (h_abs < h_min) {
            fj_bdf_change_d(n, D, order, h_min / h_abs);
            h_abs = h_min;
            n_equal_steps = 0;
        }
        for (;;) { /* attempts, until one is accepted */
            if (h_abs < h_min) {
                stats->h = h_abs;
                if (bad_index >= 0) {
                    stats->index = bad_index;
                    stats->last_value = D[bad_index];
                    return FJ_IVP_NON_FINITE;
                }
                return FJ_IVP_STEP_TOO_SMALL;
            }
            t_new = t + h_abs;
            if (t_new - t_end > 0) {
                t_new = t_end;
                fj_bdf_change_d(n, D, order, fabs(t_new - t) / h_abs);
                n_equal_steps = 0;
                have_lu = 0;
            }
            h = t_new - t;
            h_abs = fabs(h);
            for (i = 0; i < n; i++) {
                double acc = 0.0;
                for (j = 0; j <= order; j++)
                    acc += D[(size_t)j * n + i];
                y_predict[i] = acc;
                scale[i] = atol[i] + rtol * fabs(acc);
                acc = 0.0;
                for (j = 1; j <= order; j++)
                    acc += D[(size_t)j * n + i] * gamma[j];
                psi[i] = acc / alpha[order];
            }
            converged = 0;
            c = h / alpha[order];
            while (!converged) {
                int k;
                double dy_norm_old = -1.0;
                if (!have_lu) {
                    for (i = 0; i < n; i++)
                        for (j = 0; j < n; j++)
                            LU[(size_t)i * n + j] = (i == j ? 1.0 : 0.0) - c * J[(size_t)i * n + j];
                    fj_lu_factor(n, LU, piv);
                    stats->n_lu += 1;
                    have_lu = 1;
                }
                /* solve_bdf_system: simplified Newton iterations */
                memcpy(y_new, y_predict, (size_t)n * sizeof(double));
                memset(d, 0, (size_t)n * sizeof(double));
                for (k = 0; k < FJ_BDF_NEWTON_MAXITER; k++) {
                    double dy_norm, rate;
                    n_iter = k + 1;
                    if (fj_over_budget(opt, stats, 1)) {
                        stats->h = h_abs;
                        return FJ_IVP_BUDGET;
                    }
                    rhs(ctx, t_new, y_new, f);
                    stats->n_rhs += 1;
                    i = fj_first_non_finite(n, f);
                    if (i >= 0) {
                        /* the first RHS value not finite at a finite state */
                        if (bad_index < 0 && fj_first_non_finite(n, y_new) < 0)
                            bad_index = i;
                        break;
                    }
                    for (i = 0; i < n; i++)
                        dy[i] = c * f[i] - psi[i] - d[i];
                    fj_lu_solve(n, LU, piv, dy);
                    dy_norm = fj_rms_norm(n, dy, scale);
                    rate = dy_norm_old < 0.0 ? -1.0 : dy_norm / dy_norm_old;
                    if (dy_norm_old >= 0.0
                        && (rate >= 1
                            || pow(rate, FJ_BDF_NEWTON_MAXITER - k) / (1 - rate) * dy_norm
                                   > newton_tol))
                        break;
                    for (i = 0; i < n; i++) {
                        y_new[i] += dy[i];
                        d[i] += dy[i];
                    }
                    if (dy_norm == 0
                        || (dy_norm_old >= 0.0 && rate / (1 - rate) * dy_norm < newton_tol)) {
                        converged = 1;
                        break;
                    }
                    dy_norm_old = dy_norm;
                }
                if (!converged) {
                    if (current_jac)
                        break;
                    if (fj_bdf_jacobian(rhs, ctx, n, t_new, y_predict, opt, J, fd_work, stats)
                        != 0) {
                        stats->h = h_abs;
                        return FJ_IVP_BUDGET;
                    }
                    have_lu = 0;
                    current_jac = 1;
                }
            }
            if (!converged) {
                h_abs *= 0.5;
                fj_bdf_change_d(n, D, order, 0.5);
                n_equal_steps = 0;
                have_lu = 0;
                stats->n_rejected += 1;
                continue;
            }
            bad_index = -1;
            safety = 0.9 * (2 * FJ_BDF_NEWTON_MAXITER + 1) / (2 * FJ_BDF_NEWTON_MAXITER + n_iter);
            for (i = 0; i < n; i++) {
                scale[i] = atol[i] + rtol * fabs(y_new[i]);
                err[i] = error_const[order] * d[i];
            }
            error_norm = fj_rms_norm(n, err, scale);
            if (error_norm > 1) {
                double factor = fj_pymax(min_factor,
                                         safety * pow(error_norm, -1.0 / (order + 1)));
                h_abs *= factor;
                fj_bdf_change_d(n, D, order, factor);
                n_equal_steps = 0;
                stats->n_rejected += 1;
                /* as SciPy: Newton converged, so the LU factors are kept */
            } else {
                break;
            }
        }
        n_equal_steps += 1;
        stats->n_steps += 1;
        fj_record_step(opt, stats, t_new);
        i = fj_first_out_of_bounds(n, y_new, opt->bound);
        if (i >= 0) {
            stats->h = h_abs;
            return fj_stop_on_state(stats, t_new, i, y_new, D);
        }
        /* D^{j+1} y_n = D^j y_n - D^j y_{n-1}; d = D^{order+1} y_n */
        for (i = 0; i < n; i++) {
            D[(size_t)(order + 2) * n + i] = d[i] - D[(size_t)(order + 1) * n + i];
            D[(size_t)(order + 1) * n + i] = d[i];
        }
        for (j = order; j >= 0; j--)
            for (i = 0; i < n; i++)
                D[(size_t)j * n + i] += D[(size_t)(j + 1) * n + i];
        if (n_equal_steps >= order + 1) {
            double norms[3], factors[3], best_factor;
            int best = 0;
            norms[0] = norms[2] = INFINITY;
            if (order > 1) {
                for (i = 0; i < n; i++)
                    err[i] = error_const[order - 1] * D[(size_t)order * n + i];
                norms[0] = fj_rms_norm(n, err, scale);
            }
            norms[1] = error_norm;
            if (order < FJ_BDF_MAX_ORDER) {
                for (i = 0; i < n; i++)
                    err[i] = error_const[order + 1] * D[(size_t)(order + 2) * n + i];
                norms[2] = fj_rms_norm(n, err, scale);
            }
            for (j = 0; j < 3; j++)
                factors[j] = pow(norms[j], -1.0 / (order + j));
            best_factor = factors[0];
            for (j = 1; j < 3; j++) /* np.argmax: the first largest */
                if (factors[j] > best_factor) {
                    best = j;
                    best_factor = factors[j];
                }
            order += best - 1;
            h_abs *= fj_pymin(max_factor, safety * best_factor);
            fj_bdf_change_d(n, D, order, fj_pymin(max_factor, safety * best_factor));
            n_equal_steps = 0;
            have_lu = 0;
        }
        stats->h = h_abs;
        m = fj_bdf_dense(n, t_new, h_abs, order, D, m, n_eval, t_eval, y_eval);
        stats->n_eval = m;
        t = t_new;
        stats->t = stats->t_last = t;
        if (t - t_end >= 0)
            return FJ_IVP_SUCCESS;
    }
}
