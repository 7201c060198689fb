"""Composition kernels of the flexible-joint model, shared by every generated arm module.

A generated module (:mod:`fjctl.symbolic.codegen`, ``fjctl/_generated/<name>.py``)
holds the pieces SymPy derives for one arm -- ``mass_matrix``,
``coriolis_matrix``, ``gravity`` and the partial derivatives
``d_mass_a_dq``, ``d_coriolis_dq``, ``d_coriolis_ddq``, ``d_gravity_dq``
-- and binds the kernels here to them with :func:`compose`: the scaled
mass matrix and bias, the link acceleration of (1) and its partials, the
dynamics (39) and (46), the Jacobians (40), exact and (47), and the slow
manifold (11).  These are the interpreted twins of the C that each model's
generated C file composes from the same pieces (:mod:`fjctl.ccore.models`),
statement for statement, so that the two agree to round-off.

All kernels share the trailing arguments ``(p, k, j, scale)``: the arm's
parameter vector ``p``, the diagonals ``k`` of ``K`` and ``j`` of ``J``,
and ``scale = [s_M, s_C, s_G]``, factors on ``M``, ``C``, ``G`` (1 for the
nominal robot; the paper's 20 % model uncertainty uses 1.2).  They work
element by element, in the order of the C statements, and factor the
small matrices they build themselves in place (a hand-written elimination
with partial pivoting, as the C does).
"""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace
from typing import Any

import numpy as np

__all__ = ["COMPOSED", "KERNEL_NAMES", "OPTIONAL_PIECES", "PIECES", "compose", "inverse_owned",
           "lu_factor", "lu_factor_in_place", "lu_solve_columns_in_place", "lu_solve_vector",
           "matvec", "solve", "solve_owned"]

#: The pieces a generated module derives, the arguments of :func:`compose`.
PIECES: tuple[str, ...] = ("mass_matrix", "coriolis_matrix", "gravity", "d_mass_a_dq",
                           "d_coriolis_dq", "d_coriolis_ddq", "d_gravity_dq")
#: Pieces a generated module may have beyond :data:`PIECES`: ``C(q, dq) dq``
#: itself, which a Newton-Euler arm computes in two passes where its matrix
#: takes ``n`` (the bias uses it instead of the matrix).
OPTIONAL_PIECES: tuple[str, ...] = ("coriolis_vector",)

#: The kernels :func:`compose` returns.
COMPOSED: tuple[str, ...] = (
    "scaled_mass_matrix", "bias", "link_acceleration", "link_acceleration_partials",
    "dynamics_conventional", "dynamics_new", "jacobian_conventional", "jacobian_new_exact",
    "jacobian_new_paper", "slow_manifold",
)


def lu_factor(A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """LU factorisation with partial pivoting, the elimination the C runs.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Not modified.

    Returns
    -------
    lu : ndarray, shape (n, n)
        The unit-lower and upper factors in one array.
    piv : ndarray of int, shape (n,)
        Row permutation: row ``r`` of ``lu`` is row ``piv[r]`` of ``A``.
    """
    a = A.copy()
    return a, lu_factor_in_place(a)


def lu_solve_vector(lu: np.ndarray, piv: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``x`` with ``A x = b``, ``A`` factored by :func:`lu_factor`.

    Parameters
    ----------
    lu, piv : ndarray
        The factors and the permutation of :func:`lu_factor`.
    b : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
    """
    n = lu.shape[0]
    x = np.empty(n)
    for r in range(n):
        acc = b[piv[r]]
        for c in range(r):
            acc -= lu[r, c] * x[c]
        x[r] = acc
    for r in range(n - 1, -1, -1):
        acc = x[r]
        for c in range(r + 1, n):
            acc -= lu[r, c] * x[c]
        x[r] = acc / lu[r, r]
    return x


def lu_factor_in_place(a: np.ndarray) -> np.ndarray:
    """:func:`lu_factor` overwriting ``a`` with its factors.

    For the composition kernels, which factor the matrices they have just
    built (as their C twins do).

    Parameters
    ----------
    a : ndarray, shape (n, n)
        Overwritten with the factors.

    Returns
    -------
    ndarray of int, shape (n,)
        The row permutation.
    """
    n = a.shape[0]
    piv = np.arange(n)
    for c in range(n):
        best = c
        for r in range(c + 1, n):
            if abs(a[r, c]) > abs(a[best, c]):
                best = r
        if best != c:
            for cc in range(n):
                tmp = a[c, cc]
                a[c, cc] = a[best, cc]
                a[best, cc] = tmp
            tmp_i = piv[c]
            piv[c] = piv[best]
            piv[best] = tmp_i
        for r in range(c + 1, n):
            a[r, c] = a[r, c] / a[c, c]
            for cc in range(c + 1, n):
                a[r, cc] -= a[r, c] * a[c, cc]
    return piv


def solve(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``x`` with ``A x = b``.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Not modified.
    b : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
    """
    lu, piv = lu_factor(A)
    return lu_solve_vector(lu, piv, b)


def solve_owned(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """:func:`solve` for an ``A`` the caller no longer needs.

    Parameters
    ----------
    A : ndarray, shape (n, n)
        Overwritten with its factors.
    b : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
    """
    return lu_solve_vector(A, lu_factor_in_place(A), b)


def lu_solve_columns_in_place(lu: np.ndarray, piv: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Overwrite ``B`` with ``X``, ``A X = B``, ``A`` factored by :func:`lu_factor_in_place`.

    Parameters
    ----------
    lu, piv : ndarray
        The factors and the permutation.
    B : ndarray, shape (n, m)
        Overwritten, column by column.

    Returns
    -------
    ndarray, shape (n, m)
        ``B`` itself.
    """
    n = lu.shape[0]
    x = np.empty(n)
    for c in range(B.shape[1]):
        for r in range(n):
            acc = B[piv[r], c]
            for s in range(r):
                acc -= lu[r, s] * x[s]
            x[r] = acc
        for r in range(n - 1, -1, -1):
            acc = x[r]
            for s in range(r + 1, n):
                acc -= lu[r, s] * x[s]
            x[r] = acc / lu[r, r]
        for r in range(n):
            B[r, c] = x[r]
    return B


def inverse_owned(A: np.ndarray) -> np.ndarray:
    """``A^-1``, overwriting ``A`` with its LU factors.

    Parameters
    ----------
    A : ndarray, shape (n, n)

    Returns
    -------
    ndarray, shape (n, n)
    """
    return lu_solve_columns_in_place(A, lu_factor_in_place(A), np.eye(A.shape[0]))


def matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``A @ x`` summed column by column in a fixed order, as the C sums it.

    BLAS may reorder the sums, and round differently, from one build to the
    next.

    Parameters
    ----------
    A : ndarray, shape (n, m)
    x : ndarray, shape (m,)

    Returns
    -------
    ndarray, shape (n,)
    """
    n, m = A.shape
    out = np.zeros(n)
    for r in range(n):
        acc = 0.0
        for c in range(m):
            acc += A[r, c] * x[c]
        out[r] = acc
    return out


def compose(
    mass_matrix: Callable[..., Any],
    coriolis_matrix: Callable[..., Any],
    gravity: Callable[..., Any],
    d_mass_a_dq: Callable[..., Any],
    d_coriolis_dq: Callable[..., Any],
    d_coriolis_ddq: Callable[..., Any],
    d_gravity_dq: Callable[..., Any],
    coriolis_vector: Callable[..., Any] | None = None,
) -> SimpleNamespace:
    """The composition kernels of one arm, bound to its generated pieces.

    Parameters
    ----------
    mass_matrix, coriolis_matrix, gravity : callable
        ``M(q, p)``, ``C(q, dq, p)``, ``G(q, p)`` of (1).
    d_mass_a_dq, d_coriolis_dq, d_coriolis_ddq, d_gravity_dq : callable
        Their partial derivatives (``d(M a)/dq`` at a given ``a``, ...).
    coriolis_vector : callable, optional
        ``C(q, dq) dq`` directly (:data:`OPTIONAL_PIECES`); the bias then
        uses it instead of ``coriolis_matrix``.

    Returns
    -------
    types.SimpleNamespace
        One attribute per name of :data:`COMPOSED`.
    """

    def scaled_mass_matrix(q, p, scale):
        """M(q), scaled by s_M."""
        M = mass_matrix(q, p)
        n = M.shape[0]
        for r in range(n):
            for c in range(n):
                M[r, c] *= scale[0]
        return M


    def bias(q, dq, p, scale):
        """C(q, dq) dq + G(q), scaled by s_C and s_G."""
        out = gravity(q, p)
        n = out.shape[0]
        if coriolis_vector is not None:
            cdq = coriolis_vector(q, dq, p)
            for r in range(n):
                out[r] = scale[1] * cdq[r] + scale[2] * out[r]
            return out
        C = coriolis_matrix(q, dq, p)
        for r in range(n):
            acc = 0.0
            for c in range(n):
                acc += C[r, c] * dq[c]
            out[r] = scale[1] * acc + scale[2] * out[r]
        return out


    def link_acceleration(q, dq, Z, p, scale):
        """ddq = -M^{-1} (C dq + G + Z), from (1)."""
        rhs = bias(q, dq, p, scale)
        for i in range(rhs.shape[0]):
            rhs[i] = -(rhs[i] + Z[i])
        return solve_owned(scaled_mass_matrix(q, p, scale), rhs)


    def link_acceleration_partials(q, dq, ddq, p, scale):
        """d ddq/dq and d ddq/d dq at fixed Z, by implicit differentiation of (1):
        M ddq + C dq + G + Z = 0  =>  d ddq = -M^{-1} d(M a + C dq + G)|_{a = ddq}."""
        Mq = scaled_mass_matrix(q, p, scale)
        n = Mq.shape[0]
        tau_q = d_mass_a_dq(q, ddq, p)
        dC = d_coriolis_dq(q, dq, p)
        dG = d_gravity_dq(q, p)
        tau_dq = d_coriolis_ddq(q, dq, p)
        for r in range(n):
            for c in range(n):
                tau_q[r, c] = -(scale[0] * tau_q[r, c] + scale[1] * dC[r, c] + scale[2] * dG[r, c])
                tau_dq[r, c] = -scale[1] * tau_dq[r, c]
        # one factorisation for both right-hand sides; Mq itself is returned
        lu = Mq.copy()
        piv = lu_factor_in_place(lu)
        lu_solve_columns_in_place(lu, piv, tau_q)
        lu_solve_columns_in_place(lu, piv, tau_dq)
        return tau_q, tau_dq, Mq


    def dynamics_conventional(x, u, p, k, j, scale):
        """f(x) of (39), x = [q, dq, theta, dtheta]."""
        n = k.shape[0]
        q, dq = x[:n], x[n : 2 * n]
        Z = np.empty(n)
        for i in range(n):
            Z[i] = k[i] * (q[i] - x[2 * n + i])
        ddq = link_acceleration(q, dq, Z, p, scale)
        out = np.empty(4 * n)
        for i in range(n):
            out[i] = dq[i]
            out[n + i] = ddq[i]
            out[2 * n + i] = x[3 * n + i]
            out[3 * n + i] = (u[i] + Z[i]) / j[i]
        return out


    def dynamics_new(x, u, p, k, j, scale):
        """f(x) of (46), x = [Z, dZ, theta, dtheta], q = theta + Z/K."""
        n = k.shape[0]
        Z = x[:n]
        q, dq = np.empty(n), np.empty(n)
        for i in range(n):
            q[i] = x[2 * n + i] + Z[i] / k[i]
            dq[i] = x[3 * n + i] + x[n + i] / k[i]
        ddq = link_acceleration(q, dq, Z, p, scale)
        out = np.empty(4 * n)
        for i in range(n):
            ddtheta = (u[i] + Z[i]) / j[i]
            out[i] = x[n + i]
            # (46): ddZ = -K[(M^-1 + J^-1) Z + M^-1 (C dq + G) + J^-1 u] = K (ddq - ddtheta)
            out[n + i] = k[i] * (ddq[i] - ddtheta)
            out[2 * n + i] = x[3 * n + i]
            out[3 * n + i] = ddtheta
        return out


    def jacobian_conventional(x, u, p, k, j, scale):
        """Exact F of (40): the derivative of (39)."""
        n = k.shape[0]
        q, dq = x[:n], x[n : 2 * n]
        Z = np.empty(n)
        for i in range(n):
            Z[i] = k[i] * (q[i] - x[2 * n + i])
        ddq = link_acceleration(q, dq, Z, p, scale)
        a_q, a_dq, Mq = link_acceleration_partials(q, dq, ddq, p, scale)
        Minv_K = inverse_owned(Mq)  # M^-1, then M^-1 K column by column
        for r in range(n):
            for c in range(n):
                Minv_K[r, c] *= k[c]
        F = np.zeros((4 * n, 4 * n))
        for i in range(n):
            F[i, n + i] = 1.0
            F[2 * n + i, 3 * n + i] = 1.0
            F[3 * n + i, i] = k[i] / j[i]  # F4 = J^-1 K
            F[3 * n + i, 2 * n + i] = -k[i] / j[i]  # F5 = -J^-1 K
        for r in range(n):
            for c in range(n):
                F[n + r, c] = a_q[r, c] - Minv_K[r, c]  # F1
                F[n + r, n + c] = a_dq[r, c]  # F2
                F[n + r, 2 * n + c] = Minv_K[r, c]  # F3 (printed in (40) with the opposite sign)
        return F


    def jacobian_new_exact(x, u, p, k, j, scale):
        """Exact df/dx of (46): M, C, G depend on q = theta + Z/K, dq = dtheta + dZ/K."""
        n = k.shape[0]
        Z = x[:n]
        q, dq = np.empty(n), np.empty(n)
        for i in range(n):
            q[i] = x[2 * n + i] + Z[i] / k[i]
            dq[i] = x[3 * n + i] + x[n + i] / k[i]
        ddq = link_acceleration(q, dq, Z, p, scale)
        a_q, a_dq, Mq = link_acceleration_partials(q, dq, ddq, p, scale)
        Minv = inverse_owned(Mq)
        F = np.zeros((4 * n, 4 * n))
        for i in range(n):
            F[i, n + i] = 1.0
            F[2 * n + i, 3 * n + i] = 1.0
            F[3 * n + i, i] = 1.0 / j[i]
        for r in range(n):
            for c in range(n):
                # ddZ = K (ddq(q, dq, Z) - J^-1 (u + Z)); chain rule through q and dq
                F[n + r, c] = k[r] * (a_q[r, c] / k[c] - Minv[r, c])
                F[n + r, n + c] = k[r] * a_dq[r, c] / k[c]
                F[n + r, 2 * n + c] = k[r] * a_q[r, c]
                F[n + r, 3 * n + c] = k[r] * a_dq[r, c]
            F[n + r, r] -= k[r] / j[r]
        return F


    def jacobian_new_paper(x, u, p, k, j, scale):
        """The new-state Jacobian (47) as printed: M^-1, C, G held constant."""
        n = k.shape[0]
        q = np.empty(n)
        for i in range(n):
            q[i] = x[2 * n + i] + x[i] / k[i]
        Minv = inverse_owned(scaled_mass_matrix(q, p, scale))
        F = np.zeros((4 * n, 4 * n))
        for i in range(n):
            F[i, n + i] = 1.0
            F[2 * n + i, 3 * n + i] = 1.0
            F[3 * n + i, i] = 1.0 / j[i]
        for r in range(n):
            for c in range(n):
                F[n + r, c] = -k[r] * Minv[r, c]
            F[n + r, r] -= k[r] / j[r]
        return F


    def slow_manifold(q, dq, u_s, p, j, scale):
        """h_s of (11), using (M^-1 + J^-1)^-1 = J (M + J)^-1 M:
        h_s = -J (M + J)^-1 [C dq + G + M J^-1 u_s]."""
        MJ = scaled_mass_matrix(q, p, scale)
        rhs = bias(q, dq, p, scale)
        n = rhs.shape[0]
        for r in range(n):
            acc = 0.0
            for c in range(n):
                acc += MJ[r, c] * (u_s[c] / j[c])
            rhs[r] += acc
        for r in range(n):
            MJ[r, r] += j[r]
        h = solve_owned(MJ, rhs)
        for r in range(n):
            h[r] = -j[r] * h[r]
        return h

    return SimpleNamespace(**{name: value for name, value in locals().items()
                              if name in COMPOSED})


#: Every kernel a generated module exports: its pieces, the linear algebra and
#: the composition.
KERNEL_NAMES: tuple[str, ...] = (
    "mass_matrix", "coriolis_matrix", "gravity", "d_mass_a_dq", "d_coriolis_dq",
    "d_coriolis_ddq", "d_gravity_dq", "lu_factor", "lu_factor_in_place", "lu_solve_vector",
    "lu_solve_columns_in_place",
    "solve", "solve_owned", "inverse_owned", "matvec",
    "scaled_mass_matrix", "bias",
    "link_acceleration", "link_acceleration_partials", "dynamics_conventional",
    "dynamics_new", "jacobian_conventional", "jacobian_new_exact", "jacobian_new_paper",
    "slow_manifold",
)
