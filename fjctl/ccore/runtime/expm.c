/* The matrix exponential by scaling and squaring with Pade approximants
 * (Al-Mohy and Higham 2009, Algorithm 3.1, exact 1-norms): the C twin of
 * fjctl.digital.expm.expm_numpy, the same degree and squarings chosen from
 * the norms of the same powers, the same evaluation (Higham 2005,
 * (2.9)-(2.10)), elimination and squarings in the same order.  Matrices
 * are row-major (m, m); the caller passes a work buffer of FJ_EXPM_WORK(m)
 * doubles. */
#include <math.h>

#define FJ_EXPM_WORK(m) (12 * (m) * (m) + 2 * (m))

/* theta_3 ... theta_9 of Higham (2005), Table 2.3; theta_13 of Al-Mohy and
 * Higham (2009), Table 3.1. */
static const double fj_expm_theta[5] = {
    1.495585217958292e-2, 2.539398330063230e-1, 9.504178996162932e-1,
    2.097847961257068e0, 4.25,
};
/* |c_{2m+1}|^-1 of the test ell(A, m), m = 3, 5, 7, 9, 13. */
static const double fj_expm_ell_c[5] = {
    100800.0, 10059033600.0, 4487938430976000.0, 5914384781877411840000.0,
    113250775606021113483283660800000000.0,
};
static const double fj_expm_b3[4] = {120.0, 60.0, 12.0, 1.0};
static const double fj_expm_b5[6] = {30240.0, 15120.0, 3360.0, 420.0, 30.0, 1.0};
static const double fj_expm_b7[8] = {17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0,
                                     1512.0, 56.0, 1.0};
static const double fj_expm_b9[10] = {17643225600.0, 8821612800.0, 2075673600.0,
                                      302702400.0, 30270240.0, 2162160.0, 110880.0, 3960.0,
                                      90.0, 1.0};
static const double fj_expm_b13[14] = {
    64764752532480000.0, 32382376266240000.0, 7771770303897600.0, 1187353796428800.0,
    129060195264000.0, 10559470521600.0, 670442572800.0, 33522128640.0, 1323241920.0,
    40840800.0, 960960.0, 16380.0, 182.0, 1.0,
};

/* The 1-norm (largest absolute column sum). */
static double fj_expm_norm1(int m, const double *A) {
    double best = 0.0;
    for (int c = 0; c < m; ++c) {
        double acc = 0.0;
        for (int r = 0; r < m; ++r) acc += fabs(A[r * m + c]);
        if (acc > best) best = acc;
    }
    return best;
}

/* C = A B along contiguous rows, zero entries of A skipped. */
static void fj_expm_matmul(int m, const double *A, const double *B, double *C) {
    for (int i = 0; i < m * m; ++i) C[i] = 0.0;
    for (int r = 0; r < m; ++r)
        for (int k = 0; k < m; ++k) {
            double a = A[r * m + k];
            if (a != 0.0)
                for (int c = 0; c < m; ++c) C[r * m + c] += a * B[k * m + c];
        }
}

/* ell(A, m) of Al-Mohy and Higham (2009), (3.14)-(3.15), for A scaled by
 * 2^-s: the exact 1-norm of |A|^(2m+1) by 2m + 1 products with a vector,
 * index the position of m in 3..13; scratch holds m^2 + 2m doubles. */
static int fj_expm_ell(int m, const double *A, double scale, int degree, int index,
                       double *scratch) {
    double *absolute = scratch, *v = scratch + m * m, *w = v + m;
    double power_norm = 0.0, norm = 0.0, alpha, value;
    /* |A|^T, so that each entry of |A|^T v is a sum along a contiguous row */
    for (int r = 0; r < m; ++r)
        for (int c = 0; c < m; ++c) absolute[c * m + r] = fabs(A[r * m + c] * scale);
    for (int i = 0; i < m; ++i) v[i] = 1.0;
    for (int p = 0; p < 2 * degree + 1; ++p) {
        for (int r = 0; r < m; ++r) {
            double acc = 0.0;
            for (int c = 0; c < m; ++c) acc += absolute[r * m + c] * v[c];
            w[r] = acc;
        }
        for (int i = 0; i < m; ++i) v[i] = w[i];
    }
    for (int i = 0; i < m; ++i)
        if (v[i] > power_norm) power_norm = v[i];
    if (power_norm == 0.0) return 0;
    for (int c = 0; c < m; ++c) {
        double acc = 0.0;
        for (int r = 0; r < m; ++r) acc += absolute[c * m + r];
        if (acc > norm) norm = acc;
    }
    alpha = power_norm / (norm * fj_expm_ell_c[index]);
    value = ceil(log2(alpha / 1.1102230246251565e-16) / (2 * degree));
    return value > 0.0 ? (int)value : 0;
}

/* ||A^p||_1^(1/p) of the p-th power A. */
static double fj_expm_root_norm(int m, const double *A, int p) {
    return pow(fj_expm_norm1(m, A), 1.0 / p);
}

/* out = c2 A2 + c4 A4 + c6 A6 + c0 I; a zero c4 or c6 drops its term. */
static void fj_expm_lincomb(int m, const double *A2, const double *A4, const double *A6,
                            double c2, double c4, double c6, double c0, double *out) {
    for (int r = 0; r < m; ++r) {
        for (int c = 0; c < m; ++c) {
            double v = c2 * A2[r * m + c];
            if (c4 != 0.0) v += c4 * A4[r * m + c];
            if (c6 != 0.0) v += c6 * A6[r * m + c];
            out[r * m + c] = v;
        }
        out[r * m + r] += c0;
    }
}

/* x = A^-1 B by Gaussian elimination with partial pivoting; a and x are
 * overwritten (copies of A and B). */
static void fj_expm_solve(int m, double *a, double *x) {
    for (int c = 0; c < m; ++c) {
        int best = c;
        double d;
        for (int r = c + 1; r < m; ++r)
            if (fabs(a[r * m + c]) > fabs(a[best * m + c])) best = r;
        if (best != c)
            for (int cc = 0; cc < m; ++cc) {
                double tmp = a[c * m + cc];
                a[c * m + cc] = a[best * m + cc];
                a[best * m + cc] = tmp;
                tmp = x[c * m + cc];
                x[c * m + cc] = x[best * m + cc];
                x[best * m + cc] = tmp;
            }
        d = a[c * m + c];
        for (int r = c + 1; r < m; ++r) {
            double f = a[r * m + c] / d;
            if (f != 0.0) {
                for (int cc = c + 1; cc < m; ++cc) a[r * m + cc] -= f * a[c * m + cc];
                for (int cc = 0; cc < m; ++cc) x[r * m + cc] -= f * x[c * m + cc];
            }
        }
    }
    for (int r = m - 1; r >= 0; --r) {
        double d;
        for (int s = r + 1; s < m; ++s) {
            double f = a[r * m + s];
            if (f != 0.0)
                for (int cc = 0; cc < m; ++cc) x[r * m + cc] -= f * x[s * m + cc];
        }
        d = a[r * m + r];
        for (int cc = 0; cc < m; ++cc) x[r * m + cc] /= d;
    }
}

/* X = exp(A) for a finite A (fjctl.digital.expm.expm_numpy). */
static void fj_expm(int m, const double *A, double *X, double *work) {
    int mm = m * m, s = 0, deg;
    double *As = work, *A2 = work + mm, *A4 = work + 2 * mm, *A6 = work + 3 * mm;
    double *U = work + 4 * mm, *V = work + 5 * mm, *T1 = work + 6 * mm, *T2 = work + 7 * mm;
    double *Pm = work + 8 * mm, *Qm = work + 9 * mm, *A8 = work + 10 * mm;
    double *vec = work + 11 * mm;  /* m^2 + 2 m for ell */
    double d6, eta1;
    /* Degree and squarings from the norms of the powers (Algorithm 3.1). */
    fj_expm_matmul(m, A, A, A2);
    fj_expm_matmul(m, A2, A2, A4);
    fj_expm_matmul(m, A4, A2, A6);
    d6 = fj_expm_root_norm(m, A6, 6);
    eta1 = fj_expm_root_norm(m, A4, 4);
    if (d6 > eta1) eta1 = d6;
    if (eta1 <= fj_expm_theta[0] && fj_expm_ell(m, A, 1.0, 3, 0, vec) == 0) deg = 3;
    else if (eta1 <= fj_expm_theta[1] && fj_expm_ell(m, A, 1.0, 5, 1, vec) == 0) deg = 5;
    else {
        double d8, eta3, eta4, eta5;
        fj_expm_matmul(m, A6, A2, A8);
        d8 = fj_expm_root_norm(m, A8, 8);
        eta3 = d6 > d8 ? d6 : d8;
        if (eta3 <= fj_expm_theta[2] && fj_expm_ell(m, A, 1.0, 7, 2, vec) == 0) deg = 7;
        else if (eta3 <= fj_expm_theta[3] && fj_expm_ell(m, A, 1.0, 9, 3, vec) == 0) deg = 9;
        else {
            double d10;
            deg = 13;
            fj_expm_matmul(m, A4, A6, T1);
            d10 = fj_expm_root_norm(m, T1, 10);
            eta4 = d8 > d10 ? d8 : d10;
            eta5 = eta3 < eta4 ? eta3 : eta4;
            if (eta5 > fj_expm_theta[4]) {
                s = (int)ceil(log2(eta5 / fj_expm_theta[4]));
                /* log2 of a ratio just above a power of two may round down. */
                while (eta5 / ldexp(1.0, s) > fj_expm_theta[4]) s += 1;
            }
            s += fj_expm_ell(m, A, ldexp(1.0, -s), 13, 4, vec);
        }
    }
    if (deg == 13) {
        const double *b = fj_expm_b13;
        /* The powers of A 2^-s, scaled exactly by powers of two. */
        for (int i = 0; i < mm; ++i) {
            As[i] = A[i] * ldexp(1.0, -s);
            A2[i] *= ldexp(1.0, -2 * s);
            A4[i] *= ldexp(1.0, -4 * s);
            A6[i] *= ldexp(1.0, -6 * s);
        }
        /* (2.10): U = A [A6 (b13 A6 + b11 A4 + b9 A2) + b7 A6 + b5 A4 + b3 A2 + b1 I],
         *         V = A6 (b12 A6 + b10 A4 + b8 A2) + b6 A6 + b4 A4 + b2 A2 + b0 I. */
        fj_expm_lincomb(m, A2, A4, A6, b[9], b[11], b[13], 0.0, T1);
        fj_expm_matmul(m, A6, T1, T2);                           /* inner_u */
        fj_expm_lincomb(m, A2, A4, A6, b[3], b[5], b[7], b[1], Pm); /* outer_u */
        fj_expm_lincomb(m, A2, A4, A6, b[8], b[10], b[12], 0.0, T1);
        fj_expm_matmul(m, A6, T1, Qm);                           /* inner_v */
        fj_expm_lincomb(m, A2, A4, A6, b[2], b[4], b[6], b[0], V);
        for (int i = 0; i < mm; ++i) {
            Pm[i] += T2[i];
            V[i] += Qm[i];
        }
        fj_expm_matmul(m, As, Pm, U);
    } else {
        /* (2.9): U = A sum_{j odd} b_j A^{j-1}, V = sum_{j even} b_j A^j, j <= deg. */
        const double *b = deg == 3 ? fj_expm_b3 : deg == 5 ? fj_expm_b5
                          : deg == 7 ? fj_expm_b7 : fj_expm_b9;
        const double *powers[4];
        int npow = (deg - 1) / 2;
        double *odd = T1;
        powers[0] = A2;
        powers[1] = A4;
        powers[2] = A6;
        powers[3] = A8;
        for (int i = 0; i < mm; ++i) odd[i] = V[i] = 0.0;
        for (int r = 0; r < m; ++r) {
            odd[r * m + r] = b[1];
            V[r * m + r] = b[0];
        }
        for (int i = 0; i < npow; ++i) {
            double bo = b[2 * i + 3], be = b[2 * i + 2];
            for (int k = 0; k < mm; ++k) {
                odd[k] += bo * powers[i][k];
                V[k] += be * powers[i][k];
            }
        }
        fj_expm_matmul(m, A, odd, U);
    }
    for (int i = 0; i < mm; ++i) {
        Pm[i] = V[i] + U[i];
        Qm[i] = V[i] - U[i];
    }
    fj_expm_solve(m, Qm, Pm);
    /* s squarings, alternating between two buffers: the last lands in X. */
    {
        double *from = Pm, *to = s % 2 ? X : T1;
        if (s == 0) to = X;
        for (int i = 0; i < mm && s == 0; ++i) X[i] = Pm[i];
        for (int k = 0; k < s; ++k) {
            fj_expm_matmul(m, from, from, to);
            from = to;
            to = to == X ? T1 : X;
        }
    }
}
