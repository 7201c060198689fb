/*
 * rk45.c -- scipy.integrate.RK45 in C99: the Dormand-Prince 5(4) pair with
 * SciPy's step-size control, Hairer's initial step, FSAL and the quartic
 * dense output, statement for statement from scipy/integrate/_ivp/rk.py, so
 * that the accepted steps are SciPy's up to round-off (sums of products
 * are taken in index order here, in BLAS's order there).
 *
 * Public:
 *   size_t fj_rk45_work_size(int n);
 *   int fj_rk45_solve(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0,
 *                     double t_end, int n_eval, const double *t_eval, double *y_eval,
 *                     const fj_ivp_options *opt, double *work, fj_ivp_stats *stats);
 * (fj_ivp.h documents the arguments, the status codes and the statistics.)
 *
 * Stops (not in SciPy): after each accepted step the state is compared with
 * opt->bound, so OUT_OF_BOUNDS / NON_FINITE report the first accepted state
 * outside (stats->t its time, stats->t_last that of the state before).
 * A step attempt (6 RHS calls) is made only if it fits in opt->max_rhs, so the
 * calls never exceed the budget.  SciPy rejects a step whose error estimate is
 * not finite and shrinks the step; when the step becomes too small right
 * after such a rejection, the status here is NON_FINITE instead of
 * STEP_TOO_SMALL, stats->index the first component of the error estimate
 * that is not finite.
 */
#include "fj_ivp.h"

#define FJ_RK45_STAGES 6
#define FJ_RK45_DENSE 4

/* Butcher tableau of scipy's RK45 (C, A, B, E, P), the same decimal
 * fractions, so the compiler rounds them as Python does. */
static const double fj_rk45_c[FJ_RK45_STAGES] = {0.0, 1.0 / 5, 3.0 / 10, 4.0 / 5, 8.0 / 9, 1.0};
static const double fj_rk45_a[FJ_RK45_STAGES][FJ_RK45_STAGES - 1] = {
    {0.0, 0.0, 0.0, 0.0, 0.0},
    {1.0 / 5, 0.0, 0.0, 0.0, 0.0},
    {3.0 / 40, 9.0 / 40, 0.0, 0.0, 0.0},
    {44.0 / 45, -56.0 / 15, 32.0 / 9, 0.0, 0.0},
    {19372.0 / 6561, -25360.0 / 2187, 64448.0 / 6561, -212.0 / 729, 0.0},
    {9017.0 / 3168, -355.0 / 33, 46732.0 / 5247, 49.0 / 176, -5103.0 / 18656},
};
static const double fj_rk45_b[FJ_RK45_STAGES] = {
    35.0 / 384, 0.0, 500.0 / 1113, 125.0 / 192, -2187.0 / 6784, 11.0 / 84};
static const double fj_rk45_e[FJ_RK45_STAGES + 1] = {
    -71.0 / 57600, 0.0, 71.0 / 16695, -71.0 / 1920, 17253.0 / 339200, -22.0 / 525, 1.0 / 40};
static const double fj_rk45_p[FJ_RK45_STAGES + 1][FJ_RK45_DENSE] = {
    {1.0, -8048581381.0 / 2820520608, 8663915743.0 / 2820520608, -12715105075.0 / 11282082432},
    {0.0, 0.0, 0.0, 0.0},
    {0.0, 131558114200.0 / 32700410799, -68118460800.0 / 10900136933,
     87487479700.0 / 32700410799},
    {0.0, -1754552775.0 / 470086768, 14199869525.0 / 1410260304, -10690763975.0 / 1880347072},
    {0.0, 127303824393.0 / 49829197408, -318862633887.0 / 49829197408,
     701980252875.0 / 199316789632},
    {0.0, -282668133.0 / 205662961, 2019193451.0 / 616988883, -1453857185.0 / 822651844},
    {0.0, 40617522.0 / 29380423, -110615467.0 / 29380423, 69997945.0 / 29380423},
};

/* np.maximum(a, b): NaN if either is NaN. */
static double fj_np_maximum(double a, double b)
{
    if (isnan(a) || isnan(b))
        return NAN;
    return b > a ? b : a;
}

/* Doubles of work fj_rk45_solve needs for n states. */
size_t fj_rk45_work_size(int n)
{
    return n > 0 ? (size_t)n * (7 + FJ_RK45_DENSE + FJ_RK45_STAGES + 1) : 0;
}

/* Writes the dense output of the step (t_old, t_new] (y_old, q) at the
 * t_eval points it covers; returns the index of the next point. */
static int fj_rk45_dense(int n, double t_old, double t_new, const double *y_old,
                         const double *q, int m, int n_eval, const double *t_eval,
                         double *y_eval)
{
    double h = t_new - t_old;
    for (; m < n_eval && t_eval[m] <= t_new; m++) {
        double x = (t_eval[m] - t_old) / h, p[FJ_RK45_DENSE];
        int i, j;
        p[0] = x;
        for (j = 1; j < FJ_RK45_DENSE; j++)
            p[j] = p[j - 1] * x;
        for (i = 0; i < n; i++) {
            double acc = 0.0;
            for (j = 0; j < FJ_RK45_DENSE; j++)
                acc += q[i * FJ_RK45_DENSE + j] * p[j];
            y_eval[(size_t)m * n + i] = h * acc + y_old[i];
        }
    }
    return m;
}

int fj_rk45_solve(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0, double t_end,
                  int n_eval, const double *t_eval, double *y_eval, const fj_ivp_options *opt,
                  double *work, fj_ivp_stats *stats)
{
    const double error_exponent = -1.0 / (4 + 1); /* error estimator of order 4 */
    const double safety = 0.9, min_factor = 0.2, max_factor = 10.0;
    double *y, *f, *y_old, *y_new, *ys, *err, *scale, *k, *q;
    double t, h_abs, rtol, max_step = opt != NULL ? opt->max_step : 0.0;
    const double *atol = opt != NULL ? opt->atol : NULL;
    int status, m = 0, i, j, s;

    status = fj_check_arguments(rhs, n, t0, y0, t_end, n_eval, t_eval, y_eval, opt, work, stats);
    if (status != FJ_IVP_SUCCESS)
        return status;
    if (n == 0) {
        stats->t = stats->t_last = t_end;
        stats->n_eval = n_eval;
        return FJ_IVP_SUCCESS;
    }
    rtol = opt->rtol < 100 * FJ_EPS ? 100 * FJ_EPS : opt->rtol;
    y = work;
    f = y + n;
    y_old = f + n;
    y_new = y_old + n;
    ys = y_new + n;
    err = ys + n;
    scale = err + n;
    q = scale + n;                 /* n x 4, row-major: Q = K^T P */
    k = q + FJ_RK45_DENSE * n;     /* 7 x n: the stages, k[6] = f_new */
    memcpy(y, y0, (size_t)n * sizeof(double));
    i = fj_first_out_of_bounds(n, y, opt->bound);
    if (i >= 0)
        return fj_stop_on_state(stats, t0, i, y, y);
    t = t0;
    if (t0 == t_end) { /* SciPy's corner case: no step, the constant solution */
        for (; m < n_eval; m++)
            memcpy(y_eval + (size_t)m * n, y, (size_t)n * sizeof(double));
        stats->n_eval = m;
        return FJ_IVP_SUCCESS;
    }
    if (fj_over_budget(opt, stats, 2))
        return FJ_IVP_BUDGET;
    rhs(ctx, t, y, f);
    stats->n_rhs += 1;
    i = fj_first_non_finite(n, f);
    if (i >= 0) {
        stats->index = i;
        stats->last_value = stats->value = y[i];
        return FJ_IVP_NON_FINITE;
    }
    h_abs = fj_initial_step(rhs, ctx, n, t, y, f, t_end, max_step, 4, rtol, atol, scale, ys,
                            y_new);
    stats->n_rhs += 1;

    for (;;) { /* one accepted step */
        double h_min = fj_min_step(t), t_new, h, error_norm;
        int step_rejected = 0, bad_index = -1;
        if (h_abs > max_step)
            h_abs = max_step;
        else if (h_abs < h_min)
            h_abs = h_min;
        for (;;) { /* attempts */
            if (h_abs < h_min) {
                stats->h = h_abs;
                if (bad_index >= 0) {
                    stats->index = bad_index;
                    stats->last_value = y[bad_index];
                    return FJ_IVP_NON_FINITE;
                }
                return FJ_IVP_STEP_TOO_SMALL;
            }
            if (fj_over_budget(opt, stats, FJ_RK45_STAGES)) {
                stats->h = h_abs;
                return FJ_IVP_BUDGET;
            }
            t_new = t + h_abs;
            if (t_new - t_end > 0)
                t_new = t_end;
            h = t_new - t;
            h_abs = fabs(h);
            /* rk_step: K[0] = f, K[s] = f(t + c_s h, y + h sum_j a_sj K[j]) */
            memcpy(k, f, (size_t)n * sizeof(double));
            for (s = 1; s < FJ_RK45_STAGES; s++) {
                for (i = 0; i < n; i++) {
                    double acc = 0.0;
                    for (j = 0; j < s; j++)
                        acc += k[(size_t)j * n + i] * fj_rk45_a[s][j];
                    ys[i] = y[i] + acc * h;
                }
                rhs(ctx, t + fj_rk45_c[s] * h, ys, k + (size_t)s * n);
            }
            for (i = 0; i < n; i++) {
                double acc = 0.0;
                for (j = 0; j < FJ_RK45_STAGES; j++)
                    acc += k[(size_t)j * n + i] * fj_rk45_b[j];
                y_new[i] = y[i] + h * acc;
            }
            rhs(ctx, t + h, y_new, k + (size_t)FJ_RK45_STAGES * n);
            stats->n_rhs += FJ_RK45_STAGES;
            for (i = 0; i < n; i++) {
                double acc = 0.0;
                scale[i] = atol[i] + fj_np_maximum(fabs(y[i]), fabs(y_new[i])) * rtol;
                for (j = 0; j <= FJ_RK45_STAGES; j++)
                    acc += k[(size_t)j * n + i] * fj_rk45_e[j];
                err[i] = acc * h;
            }
            error_norm = fj_rms_norm(n, err, scale);
            if (error_norm < 1.0) {
                double factor;
                if (error_norm == 0.0)
                    factor = max_factor;
                else
                    factor = fj_pymin(max_factor, safety * pow(error_norm, error_exponent));
                if (step_rejected)
                    factor = fj_pymin(1.0, factor);
                h_abs *= factor;
                break;
            }
            bad_index = isfinite(error_norm) ? -1 : fj_first_non_finite(n, err);
            h_abs *= fj_pymax(min_factor, safety * pow(error_norm, error_exponent));
            step_rejected = 1;
            stats->n_rejected += 1;
        }
        /* dense output of the step: Q = K^T P */
        for (i = 0; i < n; i++)
            for (j = 0; j < FJ_RK45_DENSE; j++) {
                double acc = 0.0;
                for (s = 0; s <= FJ_RK45_STAGES; s++)
                    acc += k[(size_t)s * n + i] * fj_rk45_p[s][j];
                q[i * FJ_RK45_DENSE + j] = acc;
            }
        memcpy(y_old, y, (size_t)n * sizeof(double));
        memcpy(y, y_new, (size_t)n * sizeof(double));
        memcpy(f, k + (size_t)FJ_RK45_STAGES * n, (size_t)n * sizeof(double));
        stats->n_steps += 1;
        fj_record_step(opt, stats, t_new);
        stats->h = h_abs;
        i = fj_first_out_of_bounds(n, y, opt->bound);
        if (i >= 0)
            return fj_stop_on_state(stats, t_new, i, y, y_old);
        m = fj_rk45_dense(n, t, t_new, y_old, q, m, n_eval, t_eval, y_eval);
        stats->n_eval = m;
        t = t_new;
        stats->t = stats->t_last = t;
        if (t - t_end >= 0)
            return FJ_IVP_SUCCESS;
    }
}
