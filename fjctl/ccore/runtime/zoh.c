/* One sampling period of a continuous model with its input held (zero-order
 * hold): the C twin of fjctl.digital.zoh.period_solver.
 *
 * fj_zoh_period integrates dx/dt = fun(ctx, t, x) over [t, t + Ts] with the
 * Dormand-Prince RK5(4)7M pair: the same coefficients, error norm, step
 * control, initial step, landing rule on the intersample instants and the
 * same handling of breakpoints (steps end on them, the stages of such a step
 * see the left limit, the next step starts from the right limit) as the
 * Python solver, operation for operation, so that both take the same steps
 * and agree to rounding.  The held input and any forcing are the callback's
 * business (its context).  Sizes are arguments; the caller passes the work
 * buffers (fj_zoh_work_size doubles) and a scratch of n_breaks doubles. */
#include <math.h>

#define FJ_ZOH_OK 0
#define FJ_ZOH_NONFINITE 1
#define FJ_ZOH_MAX_STEPS 2
#define FJ_ZOH_STEP_UNDERFLOW 3
#define FJ_ZOH_BAD_ARGUMENT 4

typedef void (*fj_zoh_rhs)(void *ctx, double t, const double *y, double *dy);

/* Doubles of work fj_zoh_period needs for a state of n entries. */
#define FJ_ZOH_WORK(n) (12 * (n))

static double fj_zoh_rms(int n, const double *v, const double *scale) {
    double total = 0.0;
    for (int i = 0; i < n; ++i) {
        double r = v[i] / scale[i];
        total += r * r;
    }
    return n > 0 ? sqrt(total / n) : 0.0;
}

static int fj_zoh_finite(int n, const double *v) {
    for (int i = 0; i < n; ++i)
        if (!isfinite(v[i])) return 0;
    return 1;
}

static double fj_zoh_min_step(double t, double Ts) {
    double a = 10.0 * 2.220446049250313e-16 * fabs(t), b = 1e-14 * Ts;
    return a >= b ? a : b;
}

/* Python's min(a, b) and max(a, b): the first argument unless the second is
 * strictly smaller (larger). */
static double fj_zoh_min(double a, double b) { return b < a ? b : a; }
static double fj_zoh_max(double a, double b) { return b > a ? b : a; }

/* X (m rows of n) holds the state at t + j Ts / m, j = 1..m (all NaN on a
 * failure); returns the status, *steps the attempted steps. */
static int fj_zoh_period(int n, fj_zoh_rhs fun, void *ctx, double t, const double *x,
                         double Ts, double rtol, double atol, int m, long max_steps,
                         const double *breaks, int n_breaks, double *cuts, double *work,
                         double *X, long *steps_out) {
    const double C2 = 1.0 / 5.0, C3 = 3.0 / 10.0, C4 = 4.0 / 5.0, C5 = 8.0 / 9.0;
    const double A21 = 1.0 / 5.0;
    const double A31 = 3.0 / 40.0, A32 = 9.0 / 40.0;
    const double A41 = 44.0 / 45.0, A42 = -56.0 / 15.0, A43 = 32.0 / 9.0;
    const double A51 = 19372.0 / 6561.0, A52 = -25360.0 / 2187.0, A53 = 64448.0 / 6561.0,
                 A54 = -212.0 / 729.0;
    const double A61 = 9017.0 / 3168.0, A62 = -355.0 / 33.0, A63 = 46732.0 / 5247.0,
                 A64 = 49.0 / 176.0, A65 = -5103.0 / 18656.0;
    const double B1 = 35.0 / 384.0, B3 = 500.0 / 1113.0, B4 = 125.0 / 192.0,
                 B5 = -2187.0 / 6784.0, B6 = 11.0 / 84.0;
    const double E1 = -71.0 / 57600.0, E3 = 71.0 / 16695.0, E4 = -71.0 / 1920.0,
                 E5 = 17253.0 / 339200.0, E6 = -22.0 / 525.0, E7 = 1.0 / 40.0;
    const double SAFETY = 0.9, MIN_FACTOR = 0.2, MAX_FACTOR = 10.0, EXPONENT = -1.0 / 5.0;
    double *y = work, *ys = work + n, *yn = work + 2 * n, *err = work + 3 * n,
           *scale = work + 4 * n;
    double *f = work + 5 * n, *k2 = work + 6 * n, *k3 = work + 7 * n, *k4 = work + 8 * n,
           *k5 = work + 9 * n, *k6 = work + 10 * n, *k7 = work + 11 * n;
    double t_end, tc, d0, d1, d2, h0, h1, h_abs, span;
    int count = 0, cut = 0, rows = m > 1 ? m : 1;
    long steps = 0;
    *steps_out = 0;
    for (int i = 0; i < rows * n; ++i) X[i] = NAN;
    if (!(Ts > 0.0 && rtol > 0.0 && atol > 0.0 && m >= 1)) return FJ_ZOH_BAD_ARGUMENT;
    if (!fj_zoh_finite(n, x)) return FJ_ZOH_NONFINITE;
    t_end = t + Ts;
    /* The forcing's discontinuities inside (t, t + Ts], in order. */
    for (int i = 0; i < n_breaks; ++i)
        if (t < breaks[i] && breaks[i] <= t_end) cuts[count++] = breaks[i];
    for (int i = 1; i < count; ++i) {
        double v = cuts[i];
        int j = i - 1;
        for (; j >= 0 && cuts[j] > v; --j) cuts[j + 1] = cuts[j];
        cuts[j + 1] = v;
    }
    for (int i = 0; i < n; ++i) y[i] = x[i];
    tc = t;
    /* An edge a sliver after the period's start is an edge at its start. */
    while (cut < count && cuts[cut] - t <= fj_zoh_min_step(t, Ts)) {
        tc = cuts[cut];
        cut += 1;
    }
    fun(ctx, tc, y, f);
    if (!fj_zoh_finite(n, f)) return FJ_ZOH_NONFINITE;
    for (int i = 0; i < n; ++i) scale[i] = atol + fabs(y[i]) * rtol;
    /* Initial step (Hairer, Norsett and Wanner II.4; SciPy's select_initial_step). */
    d0 = fj_zoh_rms(n, y, scale);
    d1 = fj_zoh_rms(n, f, scale);
    span = Ts / m;
    if (cut < count) span = fj_zoh_min(span, cuts[cut] - tc);
    h0 = (d0 < 1e-5 || d1 < 1e-5) ? 1e-6 : 0.01 * d0 / d1;
    h0 = fj_zoh_min(h0, span);
    for (int i = 0; i < n; ++i) ys[i] = y[i] + h0 * f[i];
    fun(ctx, tc + h0, ys, k2);
    for (int i = 0; i < n; ++i) err[i] = k2[i] - f[i];
    d2 = fj_zoh_finite(n, k2) ? fj_zoh_rms(n, err, scale) / h0 : INFINITY;
    if (d1 <= 1e-15 && d2 <= 1e-15)
        h1 = fj_zoh_max(1e-6, h0 * 1e-3);
    else
        h1 = pow(0.01 / fj_zoh_max(d1, d2), 1.0 / 5.0);
    h_abs = fj_zoh_min(fj_zoh_min(100.0 * h0, h1), span);
    for (int j = 0; j < m; ++j) {
        double t_sample = j == m - 1 ? t_end : t + Ts * (j + 1) / m;
        while (tc < t_sample) {
            int at_break = cut < count && cuts[cut] <= t_sample;
            double t_bound = at_break ? cuts[cut] : t_sample;
            double t_new, h, t_last;
            int rejected = 0, nonfinite = 0;
            for (;;) {
                double error_norm, factor;
                if (steps >= max_steps) {
                    for (int i = 0; i < rows * n; ++i) X[i] = NAN;
                    *steps_out = steps;
                    return FJ_ZOH_MAX_STEPS;
                }
                if (h_abs < fj_zoh_min_step(tc, Ts)) {
                    for (int i = 0; i < rows * n; ++i) X[i] = NAN;
                    *steps_out = steps;
                    return nonfinite ? FJ_ZOH_NONFINITE : FJ_ZOH_STEP_UNDERFLOW;
                }
                steps += 1;
                t_new = tc + h_abs;
                /* Land exactly on the instant; no sliver step before it. */
                if (t_new + 0.01 * h_abs >= t_bound) t_new = t_bound;
                h = t_new - tc;
                t_last = (t_new == t_bound && at_break) ? nextafter(t_new, -INFINITY) : t_new;
                for (int i = 0; i < n; ++i) ys[i] = y[i] + h * (A21 * f[i]);
                fun(ctx, tc + C2 * h, ys, k2);
                for (int i = 0; i < n; ++i) ys[i] = y[i] + h * (A31 * f[i] + A32 * k2[i]);
                fun(ctx, tc + C3 * h, ys, k3);
                for (int i = 0; i < n; ++i)
                    ys[i] = y[i] + h * (A41 * f[i] + A42 * k2[i] + A43 * k3[i]);
                fun(ctx, tc + C4 * h, ys, k4);
                for (int i = 0; i < n; ++i)
                    ys[i] = y[i] + h * (A51 * f[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]);
                fun(ctx, tc + C5 * h, ys, k5);
                for (int i = 0; i < n; ++i)
                    ys[i] = y[i] + h * (A61 * f[i] + A62 * k2[i] + A63 * k3[i] + A64 * k4[i]
                                        + A65 * k5[i]);
                fun(ctx, t_last, ys, k6);
                for (int i = 0; i < n; ++i)
                    yn[i] = y[i] + h * (B1 * f[i] + B3 * k3[i] + B4 * k4[i] + B5 * k5[i]
                                        + B6 * k6[i]);
                fun(ctx, t_last, yn, k7);
                for (int i = 0; i < n; ++i) {
                    double ay = fabs(y[i]), an = fabs(yn[i]);
                    err[i] = h * (E1 * f[i] + E3 * k3[i] + E4 * k4[i] + E5 * k5[i]
                                  + E6 * k6[i] + E7 * k7[i]);
                    scale[i] = atol + fj_zoh_max(ay, an) * rtol;
                }
                error_norm = fj_zoh_rms(n, err, scale);
                if (!(isfinite(error_norm) && fj_zoh_finite(n, yn))) {
                    /* A step into a blow-up: retry smaller. */
                    nonfinite = 1;
                    rejected = 1;
                    h_abs *= MIN_FACTOR;
                    continue;
                }
                if (error_norm < 1.0) {
                    if (error_norm == 0.0)
                        factor = MAX_FACTOR;
                    else
                        factor = fj_zoh_min(MAX_FACTOR, SAFETY * pow(error_norm, EXPONENT));
                    if (rejected) factor = fj_zoh_min(1.0, factor);
                    /* A step clipped short to land on an instant says nothing
                     * against the step proposed before it. */
                    h_abs = h < h_abs ? fj_zoh_max(h_abs, h * factor) : h * factor;
                    break;
                }
                h_abs *= fj_zoh_max(MIN_FACTOR, SAFETY * pow(error_norm, EXPONENT));
                rejected = 1;
            }
            tc = t_new;
            for (int i = 0; i < n; ++i) y[i] = yn[i];
            if (t_new == t_bound && at_break) {
                /* Past the edge: the next step starts from the right limit. */
                while (cut < count && cuts[cut] <= tc) cut += 1;
                fun(ctx, tc, y, f);
            } else {
                double *swap = f;
                f = k7;
                k7 = swap;
            }
        }
        for (int i = 0; i < n; ++i) X[j * n + i] = y[i];
    }
    *steps_out = steps;
    return FJ_ZOH_OK;
}
