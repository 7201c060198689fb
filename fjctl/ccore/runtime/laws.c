/* Pieces of fjctl's control laws in C99: saturation (21), (25) and the RBF
 * networks (32)-(35) with their robust modifications.  Each is the C twin of
 * a numpy kernel (fjctl.saturation.saturate, fjctl.rbf.rbf_*), written with
 * the same operations in the same order; the twin tests compare them.
 * Sizes are arguments: the laws pass compile-time constants. */
#include <math.h>

#define FJ_KIND_ATAN 0
#define FJ_KIND_TANH 1
#define FJ_KIND_SAT 2
#define FJ_KIND_SIGMOID 3
#define FJ_KIND_SIGN 4

static double fj_saturate(double s, int kind, double factor) {
    double v;
    switch (kind) {
    case FJ_KIND_ATAN: return atan(factor * s);
    case FJ_KIND_TANH: return tanh(factor * s);
    case FJ_KIND_SAT:
        v = factor * s;
        return v < -1.0 ? -1.0 : (v > 1.0 ? 1.0 : v);
    case FJ_KIND_SIGMOID: return tanh(0.5 * factor * s);
    default: return s > 0.0 ? 1.0 : (s < 0.0 ? -1.0 : s);
    }
}

/* phi[i m + j] = exp(-||E_i - T_j||^2 / (2 U_i^2)), (33); T is (2, m) row-major. */
static void fj_rbf_activations(int n, int m, const double *x1, const double *x2,
                               const double *T, const double *U, double *phi) {
    for (int i = 0; i < n; ++i) {
        double scale = -0.5 / (U[i] * U[i]);
        for (int j = 0; j < m; ++j) {
            double d1 = x1[i] - T[j], d2 = x2[i] - T[m + j];
            phi[i * m + j] = exp(scale * (d1 * d1 + d2 * d2));
        }
    }
}

/* delta_hat_i = W_i^T phi_i, (34). */
static void fj_rbf_output(int n, int m, const double *W, const double *phi, double *out) {
    for (int i = 0; i < n; ++i) {
        double acc = 0.0;
        for (int j = 0; j < m; ++j) acc += W[i * m + j] * phi[i * m + j];
        out[i] = acc;
    }
}

/* dW_i/dt = gamma_i s_i phi_i, (35). */
static void fj_rbf_weight_rate(int n, int m, const double *s, const double *phi,
                               const double *gain, double *out) {
    for (int i = 0; i < n; ++i) {
        double g = gain[i] * s[i];
        for (int j = 0; j < m; ++j) out[i * m + j] = g * phi[i * m + j];
    }
}

/* sigma- and e-modification, in place (fjctl.rbf.rbf_leakage). */
static void fj_rbf_leakage(int n, int m, double *rate, const double *W, const double *s,
                           const double *sigma, const double *sigma_e) {
    for (int i = 0; i < n; ++i) {
        double leak = sigma[i] + sigma_e[i] * fabs(s[i]);
        if (leak != 0.0)
            for (int j = 0; j < m; ++j) rate[i * m + j] -= leak * W[i * m + j];
    }
}

/* Projection onto ||W_i|| <= W_max_i, in place (fjctl.rbf.rbf_projection). */
static void fj_rbf_projection(int n, int m, double *rate, const double *W, const double *bound) {
    for (int i = 0; i < n; ++i) {
        double norm2 = 0.0, radial = 0.0;
        for (int j = 0; j < m; ++j) {
            norm2 += W[i * m + j] * W[i * m + j];
            radial += W[i * m + j] * rate[i * m + j];
        }
        if (norm2 >= bound[i] * bound[i] && radial > 0.0) {
            double c = radial / norm2;
            for (int j = 0; j < m; ++j) rate[i * m + j] -= c * W[i * m + j];
        }
    }
}

/* out = A x for a row-major (n, m) matrix (fjctl.laws.matvec). */
static void fj_matvec(int n, int m, const double *A, const double *x, double *out) {
    for (int r = 0; r < n; ++r) {
        double acc = 0.0;
        for (int c = 0; c < m; ++c) acc += A[r * m + c] * x[c];
        out[r] = acc;
    }
}

/* LU with partial pivoting of the row-major (n, n) matrix a, in place; the
 * elimination of the robot modules' lu_factor_in_place (same pivot choice). */
static void fj_pivoted_lu(int n, double *a, int *piv) {
    for (int i = 0; i < n; ++i) piv[i] = i;
    for (int c = 0; c < n; ++c) {
        int best = c;
        for (int r = c + 1; r < n; ++r)
            if (fabs(a[r * n + c]) > fabs(a[best * n + c])) best = r;
        if (best != c) {
            for (int cc = 0; cc < n; ++cc) {
                double tmp = a[c * n + cc];
                a[c * n + cc] = a[best * n + cc];
                a[best * n + cc] = tmp;
            }
            int tmp_i = piv[c];
            piv[c] = piv[best];
            piv[best] = tmp_i;
        }
        for (int r = c + 1; r < n; ++r) {
            a[r * n + c] = a[r * n + c] / a[c * n + c];
            for (int cc = c + 1; cc < n; ++cc) a[r * n + cc] -= a[r * n + c] * a[c * n + cc];
        }
    }
}

/* X = A^-1 P[offset:offset + k, :] from the LU factors of the (k, k) matrix A;
 * P is (., m) row-major. */
static void fj_pivoted_lu_solve_rows(int k, int m, const double *lu, const int *piv, const double *P,
                             int offset, double *X) {
    for (int r = 0; r < k; ++r) {
        for (int c = 0; c < m; ++c) X[r * m + c] = P[(offset + piv[r]) * m + c];
        for (int s = 0; s < r; ++s) {
            double a = lu[r * k + s];
            for (int c = 0; c < m; ++c) X[r * m + c] -= a * X[s * m + c];
        }
    }
    for (int r = k - 1; r >= 0; --r) {
        for (int s = r + 1; s < k; ++s) {
            double a = lu[r * k + s];
            for (int c = 0; c < m; ++c) X[r * m + c] -= a * X[s * m + c];
        }
        double d = lu[r * k + r];
        for (int c = 0; c < m; ++c) X[r * m + c] /= d;
    }
}
