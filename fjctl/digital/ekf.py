r"""Discrete-time EKFs of a flexible-joint robot: predict over one period, update with the sample.

A real estimator runs once per sampling period ``Ts`` (the paper times its
EKF "in every sampling period (closed-loop cycle)").  The block made by
``fjctl.ekf(robot, state, jacobian, dt=Ts)`` (:func:`discrete_ekf`) is a
discrete-time :class:`control.NonlinearIOSystem` with ``dt = Ts`` that
implements one cycle of the filter on the model of (39) (conventional
state (38)) or (46) (new state (45)), with the measurement ``y = H x =
[theta, dtheta]`` of (41).

The cycle
---------
The block's states at sample ``k`` are the *prior* estimate and covariance
``x^-_k, P^-_k`` (``P`` as its upper triangle, as in the continuous filter
of :mod:`fjctl.ekf`).  At ``t_k = k Ts``, with the measurement ``y_k`` and
the torque ``u_k``:

1. **update** with the sample (the output, and the first half of the
   state update):

   .. math::

       S_k = H P^-_k H^T + R_d, \qquad L_k = P^-_k H^T S_k^{-1},

       x^+_k = x^-_k + L_k (y_k - H x^-_k),

       P^+_k = (I - L_k H) P^-_k (I - L_k H)^T + L_k R_d L_k^T

   (the Joseph form: a sum of two positive semi-definite terms, so the
   posterior stays symmetric positive definite under round-off and for any
   gain);

2. **predict** to ``t_{k+1}`` with ``u_k`` held over the period:

   .. math::

       x^-_{k+1} = x^+_k + \int_{t_k}^{t_{k+1}} f(x(t), u_k)\, dt, \qquad
       P^-_{k+1} = \Phi_k P^+_k \Phi_k^T + Q_d, \qquad
       \Phi_k = \exp(F_k T_s),

   with ``F_k = df/dx`` at ``(x^+_k, u_k)`` (the Jacobian (40), the exact
   new-state Jacobian, or (47)).

The block's output at sample ``k`` is the posterior ``x^+_k`` (and, for the
new state, ``q`` and ``dq`` by (3)), with the same signal names as the
continuous filter (:func:`fjctl.ekf.ekf_signal_labels`), so the same
wiring works.  It depends on the measurement inputs of the same sample and
not on the torque (``direct_inputs``): the controller computes ``u_k`` from
``x^+_k``, and the filter predicts with it.

Noise covariances per sample
----------------------------
``Q`` and ``R`` of the discrete block are the covariances of the
discrete-time noises, ``Q_d`` of the state increment over one period and
``R_d`` of one sample.  A continuous-time filter with spectral densities
``Q`` and ``R`` (43)-(44) corresponds, to first order in ``Ts``, to

.. math::

    Q_d = Q\, T_s, \qquad R_d = R / T_s

(white process noise of density ``Q`` integrated over a period; a sample
averaging white measurement noise of density ``R`` over a period):
:func:`discrete_covariances` converts.  With these the discrete filter
tends to the continuous one as ``Ts -> 0`` (first order: step 1 is the
continuous innovation term over one period, ``L_k = Ts P H^T R^{-1} +
O(Ts^2)``, applied before the prediction, a Lie splitting).

State prediction
----------------
The model is integrated over the period with ``u_k`` held (a zero-order
hold) by the classical fourth-order Runge-Kutta method with ``substeps``
equal steps (a parameter, default :data:`DEFAULT_SUBSTEPS`): the prediction's
error is then ``O((Ts / substeps)^4)`` per period.  A fixed step keeps one
filter cycle's cost constant, which a real-time estimator needs, and the
steps per period stay in a parameter so that one compiled kernel serves
every ``Ts``.

Covariance prediction
---------------------
``Phi = expm(F Ts)`` (:func:`fjctl.digital.expm.expm`, scaling and
squaring with a Pade approximant) rather than a truncated series ``I + F Ts
+ ...``: the flexible joint makes ``F`` stiff (entries of order ``K/J``,
``10^5`` 1/s for the paper's robot, so ``||F Ts||`` is of order 10 at
``Ts = 0.1`` ms and 100 at 1 ms), where a series of low order is
inaccurate and can even amplify ``P`` along directions in which the
model contracts, whereas ``expm`` is accurate at any norm at a cost of a
few ``4n x 4n`` products.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .._validate import as_float, as_float_array, as_int
from ..blocks import KernelBlock, KernelSystem, compiled_pair
from ..contract import (
    MODEL,
    MODEL_POSITIONS,
    Contract,
    Param,
    States,
    block_factory,
    jitable,
    model_dims,
    model_values,
)
from .expm import expm, expm_numpy

__all__ = [
    "DEFAULT_SUBSTEPS",
    "DISCRETE_EKF_CONTRACT",
    "continuous_covariances",
    "discrete_covariances",
    "discrete_ekf",
    "discrete_ekf_kernels",
]

# Positions of the robot model in theta (ints: compile-time constants in numba).
_P, _K, _J, _SCALE = MODEL_POSITIONS

#: Default number of RK4 steps per period of the state prediction.
DEFAULT_SUBSTEPS = 4

#: Parameters (the nominal robot, ``Q_d``, ``R_d``, the period and the
#: prediction's steps) and states (prior estimate and covariance) of the
#: discrete filter; ``m = 4n``, ``ny = 2n``.
DISCRETE_EKF_CONTRACT = Contract("discrete_ekf", MODEL + (
    Param("Q", "process-noise covariance per sample Q_d (Q Ts for the Q of (43))",
          shape=("m", "m"), check="spd"),
    Param("R", "measurement-noise covariance per sample R_d (R / Ts for the R of (44))",
          shape=("ny", "ny"), check="spd"),
    Param("Ts", "sampling period (s), the block's dt", shape=(1,), check="positive"),
    Param("substeps", "RK4 steps per period of the state prediction",
          shape=(1,), check="positive", default=float(DEFAULT_SUBSTEPS)),
), [
    States("xhat", "prior state estimate x^-_k, (38) or (45)", shape=("m",)),
    States("P", "prior error covariance P^-_k, upper triangle", shape=("m", "m"), upper=True),
])

_IQ = DISCRETE_EKF_CONTRACT.index("Q")
_IR = DISCRETE_EKF_CONTRACT.index("R")
_ITS = DISCRETE_EKF_CONTRACT.index("Ts")
_ISUB = DISCRETE_EKF_CONTRACT.index("substeps")


# -- kernels -------------------------------------------------------------------------


def discrete_ekf_kernels(rk: Any, state: str, jacobian: str, loops: bool = True) -> tuple[Any, Any]:
    """``(update, output)`` kernels of the discrete EKF on the robot kernels ``rk``.

    Parameters
    ----------
    rk : module
        Robot kernels (:meth:`fjctl.robot.FlexibleJointRobot.kernels`), or
        any namespace with ``lu_factor`` and the dynamics and Jacobian
        kernels ``dynamics_conventional``, ``dynamics_new``,
        ``jacobian_conventional``, ``jacobian_new_exact``,
        ``jacobian_new_paper`` of signature ``f(x, u, p, k, j, scale)``.
    state : {"conventional", "new"}
        State coordinates, (38) or (45).
    jacobian : {"exact", "paper"}
        ``F``: exact, or (47) as printed (new state only).
    loops : bool
        Explicit loops (what numba compiles) or numpy array expressions
        (the interpreted block).

    Returns
    -------
    update, output : callable
        ``f(t, x, u, theta)`` with ``theta`` packed by
        :data:`DISCRETE_EKF_CONTRACT`; ``x = [x^-_k, triu(P^-_k)]``, ``u =
        [y_k, u_k]``.  ``update`` returns ``[x^-_{k+1}, triu(P^-_{k+1})]``,
        ``output`` the posterior ``x^+_k`` (with ``q, dq`` for the new
        state).
    """
    from ..ekf import _check_options

    _check_options(state, jacobian)
    if state == "conventional":
        dynamics = rk.dynamics_conventional
        jac = rk.jacobian_conventional
    else:
        dynamics = rk.dynamics_new
        jac = rk.jacobian_new_exact if jacobian == "exact" else rk.jacobian_new_paper
    lu_factor = rk.lu_factor
    new_state = state == "new"

    @jitable
    def gain_transposed(x, Rm, m, ny):
        """``P^-`` from its triangle, and ``L^T = S^{-1} H P^-`` (S, P symmetric)."""
        Ps = np.empty((m, m))
        idx = m
        for r in range(m):
            for c in range(r, m):
                v = x[idx]
                Ps[r, c] = v
                Ps[c, r] = v
                idx += 1
        off = m - ny  # H of (41) measures the last 2n states
        S = np.empty((ny, ny))
        for r in range(ny):
            for c in range(ny):
                S[r, c] = Ps[off + r, off + c] + Rm[r, c]
        lu, piv = lu_factor(S)
        # Forward and back substitution on all m columns of H P at once.
        Lt = np.empty((ny, m))
        for r in range(ny):
            for c in range(m):
                Lt[r, c] = Ps[off + piv[r], c]
            for s in range(r):
                a = lu[r, s]
                for c in range(m):
                    Lt[r, c] -= a * Lt[s, c]
        for r in range(ny - 1, -1, -1):
            for s in range(r + 1, ny):
                a = lu[r, s]
                for c in range(m):
                    Lt[r, c] -= a * Lt[s, c]
            d = lu[r, r]
            for c in range(m):
                Lt[r, c] /= d
        return Ps, Lt

    @jitable
    def posterior_estimate(x, u, Lt, m, ny):
        off = m - ny
        xp = np.empty(m)
        for r in range(m):
            acc = x[r]
            for s in range(ny):
                acc += Lt[s, r] * (u[s] - x[off + s])
            xp[r] = acc
        return xp

    @jitable
    def predict_state(xp, tau, Ts, nsub, p, k, j, scale):
        """RK4 over one period with the torque held (zero-order hold)."""
        m = xp.shape[0]
        h = Ts / nsub
        xs = xp.copy()
        tmp = np.empty(m)
        for _ in range(nsub):
            k1 = dynamics(xs, tau, p, k, j, scale)
            for i in range(m):
                tmp[i] = xs[i] + 0.5 * h * k1[i]
            k2 = dynamics(tmp, tau, p, k, j, scale)
            for i in range(m):
                tmp[i] = xs[i] + 0.5 * h * k2[i]
            k3 = dynamics(tmp, tau, p, k, j, scale)
            for i in range(m):
                tmp[i] = xs[i] + h * k3[i]
            k4 = dynamics(tmp, tau, p, k, j, scale)
            for i in range(m):
                xs[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        return xs

    def update(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        Qm, Rm = theta[_IQ], theta[_IR]
        Ts = theta[_ITS][0]
        nsub = int(theta[_ISUB][0] + 0.5)
        n = k.shape[0]
        m = 4 * n
        ny = 2 * n
        off = m - ny
        Ps, Lt = gain_transposed(x, Rm, m, ny)
        xp = posterior_estimate(x, u, Lt, m, ny)
        # Joseph form, P+ = A P A^T + L R L^T with A = I - L H: H picks the
        # last ny states, so A P = P - L (H P) and (A P) A^T = A P - (A P H^T) L^T,
        # where H P is a row block and A P H^T a column block; no product with
        # H is formed.
        AP = Ps.copy()
        for r in range(m):
            for s in range(ny):
                a = Lt[s, r]
                if a != 0.0:
                    for c in range(m):
                        AP[r, c] -= a * Ps[off + s, c]
        APA = AP.copy()
        for r in range(m):
            for s in range(ny):
                a = AP[r, off + s]
                for c in range(m):
                    APA[r, c] -= a * Lt[s, c]
        # L R (m x ny), then + (L R) L^T
        LR = np.zeros((m, ny))
        for r in range(m):
            for s in range(ny):
                a = Lt[s, r]
                for c in range(ny):
                    LR[r, c] += a * Rm[s, c]
        for r in range(m):
            for s in range(ny):
                a = LR[r, s]
                for c in range(m):
                    APA[r, c] += a * Lt[s, c]
        # Prediction: the state over the period, the covariance through Phi.
        tau = u[ny : ny + n]
        out = np.empty(m + m * (m + 1) // 2)
        xn = predict_state(xp, tau, Ts, nsub, p, k, j, scale)
        for r in range(m):
            out[r] = xn[r]
        F = jac(xp, tau, p, k, j, scale)
        for r in range(m):
            for c in range(m):
                F[r, c] *= Ts
        Phi = expm(F)
        # W = Phi P+, then Phi P+ Phi^T: inner loops along contiguous rows.
        W = np.zeros((m, m))
        for r in range(m):
            for s in range(m):
                a = Phi[r, s]
                if a != 0.0:
                    for c in range(m):
                        W[r, c] += a * APA[s, c]
        idx = m
        for r in range(m):
            for c in range(r, m):
                # (Phi P+ Phi^T)[r, c] and [c, r] averaged: exactly symmetric.
                acc1 = 0.0
                acc2 = 0.0
                for s in range(m):
                    acc1 += W[r, s] * Phi[c, s]
                    acc2 += W[c, s] * Phi[r, s]
                out[idx] = 0.5 * (acc1 + acc2) + 0.5 * (Qm[r, c] + Qm[c, r])
                idx += 1
        return out

    def output(t, x, u, theta):
        k = theta[_K]
        n = k.shape[0]
        m = 4 * n
        ny = 2 * n
        _, Lt = gain_transposed(x, theta[_IR], m, ny)
        xp = posterior_estimate(x, u, Lt, m, ny)
        if not new_state:
            return xp
        out = np.empty(6 * n)
        for i in range(m):
            out[i] = xp[i]
        for i in range(n):
            # (3): q = theta + Z/K, dq = dtheta + dZ/K
            out[m + i] = xp[2 * n + i] + xp[i] / k[i]
            out[m + n + i] = xp[3 * n + i] + xp[n + i] / k[i]
        return out

    def posterior_numpy(x, u, theta):
        n = theta[_K].shape[0]
        m, ny = 4 * n, 2 * n
        Rm = theta[_IR]
        xm = x[:m]
        Pm = _matrix(x[m:], m)
        S = Pm[ny:, ny:] + Rm
        Lt = np.linalg.solve(S, Pm[ny:, :])  # L^T = S^-1 H P (S, P symmetric)
        xp = xm + Lt.T @ (u[:ny] - xm[ny:])
        return Pm, Lt.T, xp

    def update_numpy(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        Qm, Rm = theta[_IQ], theta[_IR]
        Ts = float(theta[_ITS][0])
        nsub = int(theta[_ISUB][0] + 0.5)
        n = k.shape[0]
        m, ny = 4 * n, 2 * n
        Pm, L, xp = posterior_numpy(x, u, theta)
        A = np.eye(m)
        A[:, ny:] -= L  # I - L H
        Pp = A @ Pm @ A.T + L @ Rm @ L.T  # Joseph form
        tau = u[ny : ny + n]
        xn = predict_state(xp, tau, Ts, nsub, p, k, j, scale)
        Phi = expm_numpy(Ts * jac(xp, tau, p, k, j, scale))
        Pn = Phi @ Pp @ Phi.T
        Pn = 0.5 * (Pn + Pn.T) + 0.5 * (Qm + Qm.T)
        rows, cols = np.triu_indices(m)
        return np.concatenate((xn, Pn[rows, cols]))

    def output_numpy(t, x, u, theta):
        k = theta[_K]
        n = k.shape[0]
        _, _, xp = posterior_numpy(x, u, theta)
        if not new_state:
            return xp
        return np.concatenate((xp, xp[2 * n : 3 * n] + xp[:n] / k,
                               xp[3 * n :] + xp[n : 2 * n] / k))

    if loops:
        return update, output
    return update_numpy, output_numpy


def _matrix(states: np.ndarray, m: int) -> np.ndarray:
    rows, cols = np.triu_indices(m)
    P = np.empty((m, m))
    P[rows, cols] = states
    P[cols, rows] = states
    return P
