"""Numeric kernels of the flexible-joint model, composed from generated pieces.

:func:`make_kernels` turns a generated module (see
:mod:`fjctl.symbolic.codegen`) into plain functions of numpy arrays for the
dynamics (39), (46), the Jacobians (40), (47) and the exact new-state
Jacobian, and the slow manifold (11).  They use only numpy operations that
:func:`numba.njit` compiles, so the same source serves the interpreted
:class:`~fjctl.robot.FlexibleJointRobot` methods and the compiled, fused
closed loop.

All kernels share the trailing arguments ``(p, k, j, scale)``: the arm's
parameter vector ``p``, the diagonals ``k`` of ``K`` and ``j`` of ``J``, and
``scale = [s_M, s_C, s_G]``, factors applied to ``M``, ``C`` and ``G`` (1 for
the nominal robot; the paper's 20 % model uncertainty uses 1.2).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any, NamedTuple

import numpy as np

__all__ = ["Kernels", "make_kernels"]


class Kernels(NamedTuple):
    """The kernel functions of one arm model (plain or numba-compiled)."""

    mass_matrix: Any
    bias: Any
    link_acceleration: Any
    dynamics_conventional: Any
    dynamics_new: Any
    jacobian_conventional: Any
    jacobian_new_exact: Any
    jacobian_new_paper: Any
    slow_manifold: Any


def make_kernels(gen: ModuleType, jit: bool = False) -> Kernels:
    """Compose the kernels of a generated arm module.

    Parameters
    ----------
    gen : module
        A module produced by :func:`fjctl.symbolic.codegen.generate_module_source`.
    jit : bool
        Compile every kernel with :func:`numba.njit`.

    Returns
    -------
    Kernels
    """
    if jit:
        import numba

        def wrap(f: Any) -> Any:
            return numba.njit(cache=False, fastmath=False)(f)
    else:

        def wrap(f: Any) -> Any:
            return f

    g_mass = wrap(gen.mass_matrix)
    g_coriolis = wrap(gen.coriolis_matrix)
    g_gravity = wrap(gen.gravity)
    g_dma = wrap(gen.d_mass_a_dq)
    g_dcq = wrap(gen.d_coriolis_dq)
    g_dcdq = wrap(gen.d_coriolis_ddq)
    g_dg = wrap(gen.d_gravity_dq)

    def mass_matrix(q, p, scale):
        return scale[0] * g_mass(q, p)

    mass_matrix = wrap(mass_matrix)

    def bias(q, dq, p, scale):
        """C(q, dq) dq + G(q), scaled."""
        return scale[1] * (g_coriolis(q, dq, p) @ dq) + scale[2] * g_gravity(q, p)

    bias = wrap(bias)

    def link_acceleration(q, dq, Z, p, scale):
        """ddq = -M^{-1} (C dq + G + Z), from (1)."""
        return np.linalg.solve(mass_matrix(q, p, scale), -(bias(q, dq, p, scale) + Z))

    link_acceleration = wrap(link_acceleration)

    def link_acceleration_partials(q, dq, ddq, p, scale):
        """d ddq/dq and d ddq/d dq at fixed Z, by implicit differentiation of (1)."""
        Mq = mass_matrix(q, p, scale)
        tau_q = scale[0] * g_dma(q, ddq, p) + scale[1] * g_dcq(q, dq, p) + scale[2] * g_dg(q, p)
        tau_dq = scale[1] * g_dcdq(q, dq, p)
        return -np.linalg.solve(Mq, tau_q), -np.linalg.solve(Mq, tau_dq), Mq

    link_acceleration_partials = wrap(link_acceleration_partials)

    def dynamics_conventional(x, u, p, k, j, scale):
        """f(x) of (39), x = [q, dq, theta, dtheta]."""
        n = k.shape[0]
        q, dq, th, dth = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
        Z = k * (q - th)
        out = np.empty(4 * n)
        out[:n] = dq
        out[n : 2 * n] = link_acceleration(q, dq, Z, p, scale)
        out[2 * n : 3 * n] = dth
        out[3 * n :] = (u + Z) / j
        return out

    dynamics_conventional = wrap(dynamics_conventional)

    def dynamics_new(x, u, p, k, j, scale):
        """f(x) of (46), x = [Z, dZ, theta, dtheta], q = theta + Z/K."""
        n = k.shape[0]
        Z, dZ, th, dth = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
        q = th + Z / k
        dq = dth + dZ / k
        ddtheta = (u + Z) / j
        out = np.empty(4 * n)
        out[:n] = dZ
        # (46): ddZ = -K[(M^-1 + J^-1) Z + M^-1 (C dq + G) + J^-1 u] = K (ddq - ddtheta)
        out[n : 2 * n] = k * (link_acceleration(q, dq, Z, p, scale) - ddtheta)
        out[2 * n : 3 * n] = dth
        out[3 * n :] = ddtheta
        return out

    dynamics_new = wrap(dynamics_new)

    def jacobian_conventional(x, u, p, k, j, scale):
        """Exact F of (40)."""
        n = k.shape[0]
        q, dq, th = x[:n], x[n : 2 * n], x[2 * n : 3 * n]
        Z = k * (q - th)
        ddq = link_acceleration(q, dq, Z, p, scale)
        dq_q, dq_dq, Mq = link_acceleration_partials(q, dq, ddq, p, scale)
        Minv_K = np.linalg.solve(Mq, np.diag(k))
        F = np.zeros((4 * n, 4 * n))
        for i in range(n):
            F[i, n + i] = 1.0
            F[2 * n + i, 3 * n + i] = 1.0
            F[3 * n + i, i] = k[i] / j[i]  # F4 = J^-1 K
            F[3 * n + i, 2 * n + i] = -k[i] / j[i]  # F5 = -J^-1 K
        F[n : 2 * n, :n] = dq_q - Minv_K  # F1
        F[n : 2 * n, n : 2 * n] = dq_dq  # F2
        F[n : 2 * n, 2 * n : 3 * n] = Minv_K  # F3 (printed with the opposite sign)
        return F

    jacobian_conventional = wrap(jacobian_conventional)

    def jacobian_new_exact(x, u, p, k, j, scale):
        """Exact d f/d x of (46): M, C, G depend on q = theta + Z/K."""
        n = k.shape[0]
        Z, dZ, th, dth = x[:n], x[n : 2 * n], x[2 * n : 3 * n], x[3 * n :]
        q = th + Z / k
        dq = dth + dZ / k
        ddq = link_acceleration(q, dq, Z, p, scale)
        a_q, a_dq, Mq = link_acceleration_partials(q, dq, ddq, p, scale)
        Minv = np.linalg.inv(Mq)
        F = np.zeros((4 * n, 4 * n))
        for i in range(n):
            F[i, n + i] = 1.0
            F[2 * n + i, 3 * n + i] = 1.0
            F[3 * n + i, i] = 1.0 / j[i]
        for r in range(n):
            for c in range(n):
                # ddZ = K (ddq(q, dq, Z) - J^-1 (u + Z)), chain rule through q and dq
                F[n + r, c] = k[r] * (a_q[r, c] / k[c] - Minv[r, c])
                F[n + r, n + c] = k[r] * a_dq[r, c] / k[c]
                F[n + r, 2 * n + c] = k[r] * a_q[r, c]
                F[n + r, 3 * n + c] = k[r] * a_dq[r, c]
            F[n + r, r] -= k[r] / j[r]
        return F

    jacobian_new_exact = wrap(jacobian_new_exact)

    def jacobian_new_paper(x, u, p, k, j, scale):
        """The new-state Jacobian (47) as printed (M^-1, C, G held constant)."""
        n = k.shape[0]
        Z, th = x[:n], x[2 * n : 3 * n]
        q = th + Z / k
        Minv = np.linalg.inv(mass_matrix(q, p, scale))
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

    jacobian_new_paper = wrap(jacobian_new_paper)

    def slow_manifold(q, dq, u_s, p, j, scale):
        """h_s of (11), via (M^-1 + J^-1)^-1 = J (M + J)^-1 M."""
        Mq = mass_matrix(q, p, scale)
        MJ = Mq + np.diag(j)
        rhs = bias(q, dq, p, scale) + Mq @ (u_s / j)
        return -j * np.linalg.solve(MJ, rhs)

    slow_manifold = wrap(slow_manifold)

    return Kernels(
        mass_matrix=mass_matrix,
        bias=bias,
        link_acceleration=link_acceleration,
        dynamics_conventional=dynamics_conventional,
        dynamics_new=dynamics_new,
        jacobian_conventional=jacobian_conventional,
        jacobian_new_exact=jacobian_new_exact,
        jacobian_new_paper=jacobian_new_paper,
        slow_manifold=slow_manifold,
    )
