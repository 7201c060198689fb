/* Composition kernels of the flexible-joint model (appended to generated C).
 *
 * This file is a template: fjctl.symbolic.ccode appends it after the
 * generated pieces (mass_matrix, coriolis_matrix, gravity, d_mass_a_dq,
 * d_coriolis_dq, d_coriolis_ddq, d_gravity_dq), with its placeholder prefix
 * replaced by the model's (and the size macros by the model's).  It is the C twin of
 * fjctl/arm_kernels.py, function for function and operation for operation, so
 * the two agree to rounding; it is never compiled on its own.
 *
 * Matrices are row-major; every output is caller-owned and must not overlap
 * an input.  The trailing arguments (p, k, j, scale) are the arm's parameter
 * vector, the diagonals k of K and j of J, and scale = [s_M, s_C, s_G].
 */

#define FJPFX_NX (4 * FJPFX_N)

/* LU factorisation with partial pivoting, in place; piv receives the row
 * permutation.  The pivot of column c is the first row of largest |a[r][c]|,
 * as in fjctl/arm_kernels.py. */
static void FJPFX_lu_factor_in_place(double *a, int *piv)
{
    int r, c, cc, best;
    for (r = 0; r < FJPFX_N; ++r) {
        piv[r] = r;
    }
    for (c = 0; c < FJPFX_N; ++c) {
        best = c;
        for (r = c + 1; r < FJPFX_N; ++r) {
            if (fabs(a[r * FJPFX_N + c]) > fabs(a[best * FJPFX_N + c])) {
                best = r;
            }
        }
        if (best != c) {
            int tmp_i;
            for (cc = 0; cc < FJPFX_N; ++cc) {
                double tmp = a[c * FJPFX_N + cc];
                a[c * FJPFX_N + cc] = a[best * FJPFX_N + cc];
                a[best * FJPFX_N + cc] = tmp;
            }
            tmp_i = piv[c];
            piv[c] = piv[best];
            piv[best] = tmp_i;
        }
        for (r = c + 1; r < FJPFX_N; ++r) {
            a[r * FJPFX_N + c] = a[r * FJPFX_N + c] / a[c * FJPFX_N + c];
            for (cc = c + 1; cc < FJPFX_N; ++cc) {
                a[r * FJPFX_N + cc] -= a[r * FJPFX_N + c] * a[c * FJPFX_N + cc];
            }
        }
    }
}

/* lu = the factors of a (a is left unchanged). */
static void FJPFX_lu_factor(const double *a, double *lu, int *piv)
{
    int i;
    for (i = 0; i < FJPFX_N * FJPFX_N; ++i) {
        lu[i] = a[i];
    }
    FJPFX_lu_factor_in_place(lu, piv);
}

/* out = A^-1 b, A factored by lu_factor_in_place. */
static void FJPFX_lu_solve_vector(const double *lu, const int *piv, const double *b, double *out)
{
    int r, c;
    for (r = 0; r < FJPFX_N; ++r) {
        double acc = b[piv[r]];
        for (c = 0; c < r; ++c) {
            acc -= lu[r * FJPFX_N + c] * out[c];
        }
        out[r] = acc;
    }
    for (r = FJPFX_N - 1; r >= 0; --r) {
        double acc = out[r];
        for (c = r + 1; c < FJPFX_N; ++c) {
            acc -= lu[r * FJPFX_N + c] * out[c];
        }
        out[r] = acc / lu[r * FJPFX_N + r];
    }
}

/* Overwrite b (n x m, row-major) with A^-1 b, A factored by lu_factor_in_place. */
static void FJPFX_lu_solve_columns_in_place(const double *lu, const int *piv, double *b, int m)
{
    double x[FJPFX_N];
    int r, s, c;
    for (c = 0; c < m; ++c) {
        for (r = 0; r < FJPFX_N; ++r) {
            double acc = b[piv[r] * m + c];
            for (s = 0; s < r; ++s) {
                acc -= lu[r * FJPFX_N + s] * x[s];
            }
            x[r] = acc;
        }
        for (r = FJPFX_N - 1; r >= 0; --r) {
            double acc = x[r];
            for (s = r + 1; s < FJPFX_N; ++s) {
                acc -= lu[r * FJPFX_N + s] * x[s];
            }
            x[r] = acc / lu[r * FJPFX_N + r];
        }
        for (r = 0; r < FJPFX_N; ++r) {
            b[r * m + c] = x[r];
        }
    }
}

/* out = A^-1 b. */
static void FJPFX_solve(const double *a, const double *b, double *out)
{
    double lu[FJPFX_N * FJPFX_N];
    int piv[FJPFX_N];
    FJPFX_lu_factor(a, lu, piv);
    FJPFX_lu_solve_vector(lu, piv, b, out);
}

/* out = A^-1 b for an A the caller no longer needs (it is overwritten). */
static void FJPFX_solve_owned(double *a, const double *b, double *out)
{
    int piv[FJPFX_N];
    FJPFX_lu_factor_in_place(a, piv);
    FJPFX_lu_solve_vector(a, piv, b, out);
}

/* out = A^-1, overwriting A with its LU factors. */
static void FJPFX_inverse_owned(double *a, double *out)
{
    int piv[FJPFX_N];
    int r, c;
    FJPFX_lu_factor_in_place(a, piv);
    for (r = 0; r < FJPFX_N; ++r) {
        for (c = 0; c < FJPFX_N; ++c) {
            out[r * FJPFX_N + c] = r == c ? 1.0 : 0.0;
        }
    }
    FJPFX_lu_solve_columns_in_place(a, piv, out, FJPFX_N);
}

/* out = A x for an n x n A. */
static void FJPFX_matvec(const double *a, const double *x, double *out)
{
    int r, c;
    for (r = 0; r < FJPFX_N; ++r) {
        double acc = 0.0;
        for (c = 0; c < FJPFX_N; ++c) {
            acc += a[r * FJPFX_N + c] * x[c];
        }
        out[r] = acc;
    }
}

/* M(q), scaled by s_M. */
static void FJPFX_scaled_mass_matrix(const double *q, const double *p, const double *scale,
                                     double *out)
{
    int i;
    FJPFX_mass_matrix(q, p, out);
    for (i = 0; i < FJPFX_N * FJPFX_N; ++i) {
        out[i] *= scale[0];
    }
}

/* C(q, dq) dq + G(q), scaled by s_C and s_G; from C dq itself where the
 * model has it (a Newton-Euler arm: two passes, where the matrix takes n). */
static void FJPFX_bias(const double *q, const double *dq, const double *p, const double *scale,
                       double *out)
{
#if FJPFX_HAS_CORIOLIS_VECTOR
    double cdq[FJPFX_N];
    int r;
    FJPFX_coriolis_vector(q, dq, p, cdq);
    FJPFX_gravity(q, p, out);
    for (r = 0; r < FJPFX_N; ++r) {
        out[r] = scale[1] * cdq[r] + scale[2] * out[r];
    }
#else
    double cm[FJPFX_N * FJPFX_N];
    int r, c;
    FJPFX_coriolis_matrix(q, dq, p, cm);
    FJPFX_gravity(q, p, out);
    for (r = 0; r < FJPFX_N; ++r) {
        double acc = 0.0;
        for (c = 0; c < FJPFX_N; ++c) {
            acc += cm[r * FJPFX_N + c] * dq[c];
        }
        out[r] = scale[1] * acc + scale[2] * out[r];
    }
#endif
}

/* ddq = -M^-1 (C dq + G + Z), from (1). */
static void FJPFX_link_acceleration(const double *q, const double *dq, const double *z,
                                    const double *p, const double *scale, double *out)
{
    double rhs[FJPFX_N];
    double m[FJPFX_N * FJPFX_N];
    int i;
    FJPFX_bias(q, dq, p, scale, rhs);
    for (i = 0; i < FJPFX_N; ++i) {
        rhs[i] = -(rhs[i] + z[i]);
    }
    FJPFX_scaled_mass_matrix(q, p, scale, m);
    FJPFX_solve_owned(m, rhs, out);
}

/* d ddq/dq (out_q) and d ddq/d dq (out_dq) at fixed Z, by implicit
 * differentiation of M ddq + C dq + G + Z = 0; out_m = the scaled M(q). */
static void FJPFX_link_acceleration_partials(const double *q, const double *dq,
                                             const double *ddq, const double *p,
                                             const double *scale, double *out_q,
                                             double *out_dq, double *out_m)
{
    double dc[FJPFX_N * FJPFX_N];
    double dg[FJPFX_N * FJPFX_N];
    double lu[FJPFX_N * FJPFX_N];
    int piv[FJPFX_N];
    int i;
    FJPFX_scaled_mass_matrix(q, p, scale, out_m);
    FJPFX_d_mass_a_dq(q, ddq, p, out_q);
    FJPFX_d_coriolis_dq(q, dq, p, dc);
    FJPFX_d_gravity_dq(q, p, dg);
    FJPFX_d_coriolis_ddq(q, dq, p, out_dq);
    for (i = 0; i < FJPFX_N * FJPFX_N; ++i) {
        out_q[i] = -(scale[0] * out_q[i] + scale[1] * dc[i] + scale[2] * dg[i]);
        out_dq[i] = -scale[1] * out_dq[i];
    }
    for (i = 0; i < FJPFX_N * FJPFX_N; ++i) {
        lu[i] = out_m[i];
    }
    FJPFX_lu_factor_in_place(lu, piv);
    FJPFX_lu_solve_columns_in_place(lu, piv, out_q, FJPFX_N);
    FJPFX_lu_solve_columns_in_place(lu, piv, out_dq, FJPFX_N);
}

/* f(x) of (39), x = [q, dq, theta, dtheta]. */
static void FJPFX_dynamics_conventional(const double *x, const double *u, const double *p,
                                        const double *k, const double *j,
                                        const double *scale, double *out)
{
    const double *q = x;
    const double *dq = x + FJPFX_N;
    double z[FJPFX_N];
    double ddq[FJPFX_N];
    int i;
    for (i = 0; i < FJPFX_N; ++i) {
        z[i] = k[i] * (q[i] - x[2 * FJPFX_N + i]);
    }
    FJPFX_link_acceleration(q, dq, z, p, scale, ddq);
    for (i = 0; i < FJPFX_N; ++i) {
        out[i] = dq[i];
        out[FJPFX_N + i] = ddq[i];
        out[2 * FJPFX_N + i] = x[3 * FJPFX_N + i];
        out[3 * FJPFX_N + i] = (u[i] + z[i]) / j[i];
    }
}

/* f(x) of (46), x = [Z, dZ, theta, dtheta], q = theta + Z/K. */
static void FJPFX_dynamics_new(const double *x, const double *u, const double *p,
                               const double *k, const double *j, const double *scale,
                               double *out)
{
    const double *z = x;
    double q[FJPFX_N];
    double dq[FJPFX_N];
    double ddq[FJPFX_N];
    int i;
    for (i = 0; i < FJPFX_N; ++i) {
        q[i] = x[2 * FJPFX_N + i] + z[i] / k[i];
        dq[i] = x[3 * FJPFX_N + i] + x[FJPFX_N + i] / k[i];
    }
    FJPFX_link_acceleration(q, dq, z, p, scale, ddq);
    for (i = 0; i < FJPFX_N; ++i) {
        double ddtheta = (u[i] + z[i]) / j[i];
        out[i] = x[FJPFX_N + i];
        /* (46): ddZ = K (ddq - ddtheta) */
        out[FJPFX_N + i] = k[i] * (ddq[i] - ddtheta);
        out[2 * FJPFX_N + i] = x[3 * FJPFX_N + i];
        out[3 * FJPFX_N + i] = ddtheta;
    }
}

/* Exact F of (40): the derivative of (39); out is 4n x 4n, row-major. */
static void FJPFX_jacobian_conventional(const double *x, const double *u, const double *p,
                                        const double *k, const double *j,
                                        const double *scale, double *out)
{
    const double *q = x;
    const double *dq = x + FJPFX_N;
    double z[FJPFX_N];
    double ddq[FJPFX_N];
    double a_q[FJPFX_N * FJPFX_N];
    double a_dq[FJPFX_N * FJPFX_N];
    double mq[FJPFX_N * FJPFX_N];
    double minv_k[FJPFX_N * FJPFX_N];
    int i, r, c;
    (void)u;
    for (i = 0; i < FJPFX_N; ++i) {
        z[i] = k[i] * (q[i] - x[2 * FJPFX_N + i]);
    }
    FJPFX_link_acceleration(q, dq, z, p, scale, ddq);
    FJPFX_link_acceleration_partials(q, dq, ddq, p, scale, a_q, a_dq, mq);
    FJPFX_inverse_owned(mq, minv_k); /* M^-1, then M^-1 K column by column */
    for (r = 0; r < FJPFX_N; ++r) {
        for (c = 0; c < FJPFX_N; ++c) {
            minv_k[r * FJPFX_N + c] *= k[c];
        }
    }
    for (i = 0; i < FJPFX_NX * FJPFX_NX; ++i) {
        out[i] = 0.0;
    }
    for (i = 0; i < FJPFX_N; ++i) {
        out[i * FJPFX_NX + FJPFX_N + i] = 1.0;
        out[(2 * FJPFX_N + i) * FJPFX_NX + 3 * FJPFX_N + i] = 1.0;
        out[(3 * FJPFX_N + i) * FJPFX_NX + i] = k[i] / j[i];
        out[(3 * FJPFX_N + i) * FJPFX_NX + 2 * FJPFX_N + i] = -k[i] / j[i];
    }
    for (r = 0; r < FJPFX_N; ++r) {
        double *row = out + (FJPFX_N + r) * FJPFX_NX;
        for (c = 0; c < FJPFX_N; ++c) {
            row[c] = a_q[r * FJPFX_N + c] - minv_k[r * FJPFX_N + c];
            row[FJPFX_N + c] = a_dq[r * FJPFX_N + c];
            row[2 * FJPFX_N + c] = minv_k[r * FJPFX_N + c];
        }
    }
}

/* Exact df/dx of (46): M, C, G depend on q = theta + Z/K, dq = dtheta + dZ/K. */
static void FJPFX_jacobian_new_exact(const double *x, const double *u, const double *p,
                                     const double *k, const double *j, const double *scale,
                                     double *out)
{
    const double *z = x;
    double q[FJPFX_N];
    double dq[FJPFX_N];
    double ddq[FJPFX_N];
    double a_q[FJPFX_N * FJPFX_N];
    double a_dq[FJPFX_N * FJPFX_N];
    double mq[FJPFX_N * FJPFX_N];
    double minv[FJPFX_N * FJPFX_N];
    int i, r, c;
    (void)u;
    for (i = 0; i < FJPFX_N; ++i) {
        q[i] = x[2 * FJPFX_N + i] + z[i] / k[i];
        dq[i] = x[3 * FJPFX_N + i] + x[FJPFX_N + i] / k[i];
    }
    FJPFX_link_acceleration(q, dq, z, p, scale, ddq);
    FJPFX_link_acceleration_partials(q, dq, ddq, p, scale, a_q, a_dq, mq);
    FJPFX_inverse_owned(mq, minv);
    for (i = 0; i < FJPFX_NX * FJPFX_NX; ++i) {
        out[i] = 0.0;
    }
    for (i = 0; i < FJPFX_N; ++i) {
        out[i * FJPFX_NX + FJPFX_N + i] = 1.0;
        out[(2 * FJPFX_N + i) * FJPFX_NX + 3 * FJPFX_N + i] = 1.0;
        out[(3 * FJPFX_N + i) * FJPFX_NX + i] = 1.0 / j[i];
    }
    for (r = 0; r < FJPFX_N; ++r) {
        double *row = out + (FJPFX_N + r) * FJPFX_NX;
        for (c = 0; c < FJPFX_N; ++c) {
            /* ddZ = K (ddq(q, dq, Z) - J^-1 (u + Z)); chain rule through q and dq */
            row[c] = k[r] * (a_q[r * FJPFX_N + c] / k[c] - minv[r * FJPFX_N + c]);
            row[FJPFX_N + c] = k[r] * a_dq[r * FJPFX_N + c] / k[c];
            row[2 * FJPFX_N + c] = k[r] * a_q[r * FJPFX_N + c];
            row[3 * FJPFX_N + c] = k[r] * a_dq[r * FJPFX_N + c];
        }
        row[r] -= k[r] / j[r];
    }
}

/* The new-state Jacobian (47) as printed: M^-1, C, G held constant. */
static void FJPFX_jacobian_new_paper(const double *x, const double *u, const double *p,
                                     const double *k, const double *j, const double *scale,
                                     double *out)
{
    double q[FJPFX_N];
    double m[FJPFX_N * FJPFX_N];
    double minv[FJPFX_N * FJPFX_N];
    int i, r, c;
    (void)u;
    for (i = 0; i < FJPFX_N; ++i) {
        q[i] = x[2 * FJPFX_N + i] + x[i] / k[i];
    }
    FJPFX_scaled_mass_matrix(q, p, scale, m);
    FJPFX_inverse_owned(m, minv);
    for (i = 0; i < FJPFX_NX * FJPFX_NX; ++i) {
        out[i] = 0.0;
    }
    for (i = 0; i < FJPFX_N; ++i) {
        out[i * FJPFX_NX + FJPFX_N + i] = 1.0;
        out[(2 * FJPFX_N + i) * FJPFX_NX + 3 * FJPFX_N + i] = 1.0;
        out[(3 * FJPFX_N + i) * FJPFX_NX + i] = 1.0 / j[i];
    }
    for (r = 0; r < FJPFX_N; ++r) {
        double *row = out + (FJPFX_N + r) * FJPFX_NX;
        for (c = 0; c < FJPFX_N; ++c) {
            row[c] = -k[r] * minv[r * FJPFX_N + c];
        }
        row[r] -= k[r] / j[r];
    }
}

/* h_s of (11), using (M^-1 + J^-1)^-1 = J (M + J)^-1 M:
 * h_s = -J (M + J)^-1 [C dq + G + M J^-1 u_s]. */
static void FJPFX_slow_manifold(const double *q, const double *dq, const double *u_s,
                                const double *p, const double *j, const double *scale,
                                double *out)
{
    double mj[FJPFX_N * FJPFX_N];
    double rhs[FJPFX_N];
    int r, c;
    FJPFX_scaled_mass_matrix(q, p, scale, mj);
    FJPFX_bias(q, dq, p, scale, rhs);
    for (r = 0; r < FJPFX_N; ++r) {
        double acc = 0.0;
        for (c = 0; c < FJPFX_N; ++c) {
            acc += mj[r * FJPFX_N + c] * (u_s[c] / j[c]);
        }
        rhs[r] += acc;
    }
    for (r = 0; r < FJPFX_N; ++r) {
        mj[r * FJPFX_N + r] += j[r];
    }
    FJPFX_solve_owned(mj, rhs, out);
    for (r = 0; r < FJPFX_N; ++r) {
        out[r] = -j[r] * out[r];
    }
}
