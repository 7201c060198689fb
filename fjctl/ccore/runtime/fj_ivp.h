/*
 * fj_ivp.h -- what fjctl's C integrators (rk45.c, bdf.c) share: the
 * callback types, the options and statistics structs, the status codes, and
 * the helpers ported from scipy/integrate/_ivp/common.py (the RMS norm,
 * Hairer's initial step, the smallest step).
 *
 * Plain C99 on <math.h>, <string.h> and <stddef.h>: no allocation, no global
 * state (the only file-scope data are the constant Butcher tableau), no
 * recursion.  Every array is the caller's; the integrators work in
 * a caller-owned array of doubles whose length fj_rk45_work_size(n) or
 * fj_bdf_work_size(n) gives.  Every symbol starts with fj_ (FJ_ for macros);
 * the helpers here are static, so a translation unit may hold both
 * integrators.
 *
 * Public interface
 * ----------------
 * int fj_rk45_solve(fj_rhs_fn rhs, void *ctx, int n, double t0,
 *                   const double *y0, double t_end, int n_eval,
 *                   const double *t_eval, double *y_eval,
 *                   const fj_ivp_options *opt, double *work,
 *                   fj_ivp_stats *stats);
 * int fj_bdf_solve(...same arguments...);
 * size_t fj_rk45_work_size(int n), fj_bdf_work_size(int n);
 * int fj_fd_jacobian(...), size_t fj_fd_jacobian_work_size(int n)  (bdf.c)
 *
 * Both solvers integrate forward from t0 to t_end and write the state at
 * t_eval[m] (non-decreasing, inside [t0, t_end]) into y_eval[m * n + i]
 * from the dense output of the step whose interval (t_old, t_new] holds it
 * (the first step also covers t0), as scipy.integrate.solve_ivp does.
 * They return one of the FJ_IVP_* status codes below and fill *stats.
 * When they stop early, y_eval holds the points up to the last accepted
 * state inside its bounds (stats->n_eval of them), the rest is untouched.
 *
 * Limits, checked in C (SciPy has none of them):
 * - bounds: after each accepted step, the first state with !(|y_i| <=
 *   bound_i) stops the integration: OUT_OF_BOUNDS, or NON_FINITE for an
 *   inf/NaN state, with its index, its value and its value at the step
 *   before (stats->index, value, last_value; stats->t, t_last);
 * - non-finite right-hand side: SciPy rejects such steps and shrinks the
 *   step until it is too small; that failure is then NON_FINITE, with the
 *   first component that was not finite;
 * - budget: an RHS call (RK45: a step attempt of 6 calls; BDF: one call or
 *   one forward-difference Jacobian) is made only if the calls so far plus
 *   its own stay within opt->max_rhs, so n_rhs + n_jac_rhs <= max_rhs;
 *   opt->poll, if set, is asked about every FJ_POLL_EVERY calls whether to
 *   stop as well (the caller's wall-time budget).
 * On return, work[0 .. n) holds the last accepted state (RK45's y, BDF's
 * D[0]), at stats->t for BUDGET and STEP_TOO_SMALL.
 */
#ifndef FJ_IVP_H
#define FJ_IVP_H

#include <math.h>
#include <stddef.h>
#include <string.h>

/* Status codes returned by fj_rk45_solve and fj_bdf_solve. */
#define FJ_IVP_SUCCESS 0         /* reached t_end; every t_eval point written */
#define FJ_IVP_STEP_TOO_SMALL 1  /* the step fell below 10 ulp(t), as SciPy's failure */
#define FJ_IVP_OUT_OF_BOUNDS 2   /* an accepted state has |y_i| > bound_i */
#define FJ_IVP_NON_FINITE 3      /* a state or the right-hand side is not finite */
#define FJ_IVP_BUDGET 4          /* the next evaluation would exceed max_rhs */
#define FJ_IVP_BAD_INPUT 5       /* an argument is invalid (nothing integrated) */

/* Right-hand side: dx[0..n) = f(t, x[0..n)); ctx is passed through. */
typedef void (*fj_rhs_fn)(void *ctx, double t, const double *x, double *dx);

/* Analytic Jacobian for BDF: jac[i * n + j] = d f_i / d x_j (row-major). */
typedef void (*fj_jac_fn)(void *ctx, double t, const double *x, double *jac);

/* Asked, about every FJ_POLL_EVERY RHS calls, whether to stop (nonzero: stop,
 * with FJ_IVP_BUDGET and stats->interrupted set): the caller's wall-time
 * budget, which C99 cannot read itself. */
typedef int (*fj_poll_fn)(void *poll_ctx);
#define FJ_POLL_EVERY 4096

/* Options of one integration.  Pointers are read, never written, except
 * step_times. */
typedef struct fj_ivp_options {
    double rtol;           /* relative tolerance (raised to 100 eps if below, as SciPy) */
    const double *atol;    /* n absolute tolerances, each >= 0 */
    double max_step;       /* largest step, > 0; INFINITY for none */
    const double *bound;   /* n bounds on |y_i| (INFINITY: none); NULL: no bounds */
    long long max_rhs;     /* budget of RHS calls, the FD Jacobian's included; <= 0: none */
    fj_jac_fn jac;         /* BDF: analytic Jacobian; NULL: forward differences */
    const int *col_ptr;    /* BDF forward differences: compressed-column pattern */
    const int *rows;       /*   (rows of column j: rows[col_ptr[j] .. col_ptr[j+1]))  */
    const int *group;      /*   and column groups; all NULL: dense differences     */
    double *step_times;    /* if not NULL: end time of accepted step k written to */
    long long step_capacity; /*   step_times[k] for k < step_capacity             */
    fj_poll_fn poll;       /* if not NULL: asked whether to stop (see fj_poll_fn) */
    void *poll_ctx;        /*   passed to poll */
} fj_ivp_options;

/* What one integration did, and where it stopped. */
typedef struct fj_ivp_stats {
    double t;              /* time reached: t_end, the time of the offending state, or of
                              the last accepted step (budget, step too small) */
    double t_last;         /* time of the last accepted state inside its bounds */
    double h;              /* the step size proposed for the next step */
    long long n_steps;     /* accepted steps */
    long long n_rejected;  /* rejected step attempts (step size reduced) */
    long long n_rhs;       /* RHS calls, FD Jacobians' excluded (SciPy's nfev) */
    long long n_jac_rhs;   /* RHS calls made by forward-difference Jacobians */
    long long n_jac;       /* Jacobian evaluations (SciPy's njev) */
    long long n_lu;        /* LU decompositions (SciPy's nlu) */
    int n_eval;            /* t_eval points written to y_eval (a prefix) */
    int index;             /* OUT_OF_BOUNDS / NON_FINITE: the state's index, else -1 */
    double value;          /* its value at t (NaN when not known) */
    double last_value;     /* its value at t_last: the last finite one */
    int interrupted;       /* FJ_IVP_BUDGET because poll said stop, not max_rhs */
    long long next_poll;   /* RHS calls at which poll is asked next */
} fj_ivp_stats;

/* The public functions (defined in rk45.c and bdf.c). */
size_t fj_rk45_work_size(int n);
int fj_rk45_solve(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0, double t_end,
                  int n_eval, const double *t_eval, double *y_eval, const fj_ivp_options *opt,
                  double *work, fj_ivp_stats *stats);
size_t fj_bdf_work_size(int n);
int fj_bdf_solve(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0, double t_end,
                 int n_eval, const double *t_eval, double *y_eval, const fj_ivp_options *opt,
                 double *work, fj_ivp_stats *stats);
size_t fj_fd_jacobian_work_size(int n);
int fj_fd_jacobian(fj_rhs_fn rhs, void *ctx, int n, double t, const double *x,
                   const int *col_ptr, const int *rows, const int *group, double *jac,
                   double *work);

#define FJ_EPS 0x1p-52   /* machine epsilon of double */

/* Python's min(a, b) and max(a, b): the first argument unless the second is
 * strictly smaller (larger), so NaN arguments behave as in SciPy's code. */
static double fj_pymin(double a, double b) { return b < a ? b : a; }
static double fj_pymax(double a, double b) { return b > a ? b : a; }

/* RMS norm of v / scale, as scipy's norm(v / scale): sqrt(sum) / sqrt(n). */
static double fj_rms_norm(int n, const double *v, const double *scale)
{
    double acc = 0.0;
    int i;
    for (i = 0; i < n; i++) {
        double r = v[i] / scale[i];
        acc += r * r;
    }
    return sqrt(acc) / sqrt((double)n);
}

/* Smallest step SciPy's solvers take at t: ten spacings of doubles there. */
static double fj_min_step(double t)
{
    return 10.0 * fabs(nextafter(t, INFINITY) - t);
}

/* Index of the first |y_i| > bound_i or non-finite y_i, or -1. */
static int fj_first_out_of_bounds(int n, const double *y, const double *bound)
{
    int i;
    for (i = 0; i < n; i++) {
        double b = bound != NULL ? bound[i] : (double)INFINITY;
        if (!(fabs(y[i]) <= b))
            return i;
    }
    return -1;
}

/* Index of the first non-finite v_i, or -1. */
static int fj_first_non_finite(int n, const double *v)
{
    int i;
    for (i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return i;
    return -1;
}

/* Hairer's initial step, scipy.integrate._ivp.common.select_initial_step
 * (forward direction).  f0 = f(t0, y0); scale, y1 and f1 are n-vectors of
 * scratch.  Costs one RHS call. */
static double fj_initial_step(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0,
                              const double *f0, double t_bound, double max_step, int order,
                              double rtol, const double *atol, double *scale, double *y1,
                              double *f1)
{
    double interval, d0, d1, d2, h0, h1, h;
    int i;
    if (n == 0)
        return INFINITY;
    interval = fabs(t_bound - t0);
    if (interval == 0.0)
        return 0.0;
    for (i = 0; i < n; i++)
        scale[i] = atol[i] + fabs(y0[i]) * rtol;
    d0 = fj_rms_norm(n, y0, scale);
    d1 = fj_rms_norm(n, f0, scale);
    if (d0 < 1e-5 || d1 < 1e-5)
        h0 = 1e-6;
    else
        h0 = 0.01 * d0 / d1;
    h0 = fj_pymin(h0, interval);
    for (i = 0; i < n; i++)
        y1[i] = y0[i] + h0 * f0[i];
    rhs(ctx, t0 + h0, y1, f1);
    for (i = 0; i < n; i++)
        y1[i] = f1[i] - f0[i];
    d2 = fj_rms_norm(n, y1, scale) / h0;
    if (d1 <= 1e-15 && d2 <= 1e-15)
        h1 = fj_pymax(1e-6, h0 * 1e-3);
    else
        h1 = pow(0.01 / fj_pymax(d1, d2), 1.0 / (order + 1));
    h = fj_pymin(100 * h0, h1);
    h = fj_pymin(h, interval);
    return fj_pymin(h, max_step);
}

/* Checks the arguments both solvers share; fills *stats with the start.
 * Returns FJ_IVP_SUCCESS or FJ_IVP_BAD_INPUT. */
static int fj_check_arguments(fj_rhs_fn rhs, int n, double t0, const double *y0, double t_end,
                              int n_eval, const double *t_eval, const double *y_eval,
                              const fj_ivp_options *opt, const double *work,
                              fj_ivp_stats *stats)
{
    int i;
    stats->t = t0;
    stats->t_last = t0;
    stats->h = 0.0;
    stats->n_steps = stats->n_rejected = stats->n_rhs = 0;
    stats->n_jac_rhs = stats->n_jac = stats->n_lu = 0;
    stats->n_eval = 0;
    stats->index = -1;
    stats->interrupted = 0;
    stats->next_poll = FJ_POLL_EVERY;
    stats->value = NAN;
    stats->last_value = NAN;
    if (rhs == NULL || opt == NULL || n < 0 || n_eval < 0)
        return FJ_IVP_BAD_INPUT;
    if (n > 0 && (y0 == NULL || work == NULL || opt->atol == NULL))
        return FJ_IVP_BAD_INPUT;
    if (n_eval > 0 && (t_eval == NULL || (n > 0 && y_eval == NULL)))
        return FJ_IVP_BAD_INPUT;
    if (!(t0 <= t_end) || !isfinite(t0) || !isfinite(t_end))
        return FJ_IVP_BAD_INPUT;
    if (!(opt->rtol >= 0.0) || !(opt->max_step > 0.0))
        return FJ_IVP_BAD_INPUT;
    for (i = 0; i < n; i++)
        if (!(opt->atol[i] >= 0.0))
            return FJ_IVP_BAD_INPUT;
    for (i = 0; i < n_eval; i++) {
        if (!(t_eval[i] >= t0 && t_eval[i] <= t_end))
            return FJ_IVP_BAD_INPUT;
        if (i > 0 && !(t_eval[i] >= t_eval[i - 1]))
            return FJ_IVP_BAD_INPUT;
    }
    return FJ_IVP_SUCCESS;
}

/* Records a state out of bounds (or not finite) at index i. */
static int fj_stop_on_state(fj_ivp_stats *stats, double t, int i, const double *y,
                            const double *y_last)
{
    stats->t = t;
    stats->index = i;
    stats->value = y[i];
    stats->last_value = y_last[i];
    return isfinite(y[i]) ? FJ_IVP_OUT_OF_BOUNDS : FJ_IVP_NON_FINITE;
}

/* Records the end time t of the accepted step stats->n_steps - 1. */
static void fj_record_step(const fj_ivp_options *opt, const fj_ivp_stats *stats, double t)
{
    if (opt->step_times != NULL && stats->n_steps <= opt->step_capacity)
        opt->step_times[stats->n_steps - 1] = t;
}

/* Whether `calls` more RHS calls would exceed the budget, or the caller's
 * poll (asked every FJ_POLL_EVERY calls) says stop. */
static int fj_over_budget(const fj_ivp_options *opt, fj_ivp_stats *stats, long long calls)
{
    long long used = stats->n_rhs + stats->n_jac_rhs;
    if (opt->max_rhs > 0 && used + calls > opt->max_rhs)
        return 1;
    if (opt->poll != NULL && used >= stats->next_poll) {
        stats->next_poll = used + FJ_POLL_EVERY;
        if (opt->poll(opt->poll_ctx)) {
            stats->interrupted = 1;
            return 1;
        }
    }
    return 0;
}

#endif /* FJ_IVP_H */
