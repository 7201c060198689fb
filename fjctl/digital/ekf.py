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
O(Ts^2)``, applied before the prediction, a Lie splitting).  The default
``Q_d``, ``R_d``, ``P^-_0`` are :func:`fjctl.ekf.covariances` with
``ts=Ts``, whose ``Q_d`` is the exact integral of the physical ``Q`` over a
period (Van Loan) rather than ``Q Ts``; ``covariances="paper"`` gives the
paper's identity per sample.

State prediction
----------------
The model is integrated over the period with ``u_k`` held (a zero-order
hold) by :func:`fjctl.digital.zoh.period_integrator`, the Dormand-Prince
5(4) pair with error control, to the tolerances ``rtol`` and ``atol``
(parameters, defaults :data:`DEFAULT_RTOL`, :data:`DEFAULT_ATOL`; the
error norm is that of SciPy's ``RK45``, so ``atol`` is in the units of the
state: radians, rad/s, and N m for ``Z`` of (45)).  It is the method
that samples the plant (``fjctl.plant(robot, dt=Ts)``), so a filter whose
robot is the plant's predicts the sampled plant to the tolerances.  The
tolerances and the period are parameters, not compile-time
constants: one compiled kernel serves every ``Ts``.  A period the
integrator cannot complete (the estimate blows up) gives a NaN prior,
which stops a discrete simulation with the block named.

With ``substeps = N >= 1`` the prediction is instead ``N`` steps of the
classical fourth-order Runge-Kutta method (error ``O((Ts/N)^4)``, four
model evaluations a step, no error control): a fixed cost per cycle, as a
real-time estimator needs.  The adaptive integration starts every period
afresh with Hairer's initial-step estimate; in the new state (45) the
spring torque ``Z`` and its rate are measured to ``rtol`` relative to
``Z`` itself (not to the link angles, as in (38)), so it takes several
steps where one RK4 step at ``Ts = 0.1`` ms is accurate to about
``(omega Ts)^5 / 120``, ``omega = sqrt(K/J)`` the joint frequency.

Covariance prediction
---------------------
``Phi = expm(F Ts)`` (:func:`fjctl.digital.expm.expm_numpy`, scaling and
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

from .._ekf_model import (
    JacobianForm,
    State,
    check_options,
    ekf_signal_labels,
    estimate_outputs,
    filter_model,
    filter_setup,
)
from .._validate import as_float, as_float_array, as_int, as_name, as_period
from ..blocks import KernelBlock, KernelSystem, interpreted_pair
from ..contract import (
    MODEL,
    MODEL_POSITIONS,
    Contract,
    Param,
    States,
    block_factory,
    model_dims,
    model_values,
)
from ..sensors import check_disturbance, check_sensors, measurement_matrix
from .expm import expm_numpy
from .zoh import period_integrator

__all__ = [
    "DEFAULT_ATOL",
    "DEFAULT_RTOL",
    "DISCRETE_EKF_CONTRACT",
    "continuous_covariances",
    "discrete_covariances",
    "discrete_ekf",
    "discrete_ekf_kernels",
]

# Positions of the robot model in theta.
_P, _K, _J, _SCALE = MODEL_POSITIONS

#: Default tolerances of the state prediction (:mod:`fjctl.digital.zoh`):
#: far below the model mismatch (20 % in Section 7) and the encoder noise
#: the filter copes with, so the prediction's own error never matters.
DEFAULT_RTOL = 1e-8
DEFAULT_ATOL = 1e-10

#: Parameters (the nominal robot, ``Q_d``, ``R_d``, the period and the
#: prediction's steps) and states (prior estimate and covariance) of the
#: discrete filter; ``m = 4n``, ``ny = 2n``.
DISCRETE_EKF_CONTRACT = Contract("discrete_ekf", MODEL + (
    Param("Q", "process-noise covariance per sample Q_d (Q Ts for the Q of (43))",
          shape=("m", "m"), check="spd"),
    Param("R", "measurement-noise covariance per sample R_d (R / Ts for the R of (44))",
          shape=("ny", "ny"), check="spd"),
    Param("Ts", "sampling period (s), the block's dt", shape=(1,), check="positive"),
    Param("rtol", "relative tolerance of the state prediction's integration",
          shape=(1,), check="positive", default=DEFAULT_RTOL),
    Param("atol", "absolute tolerance of the state prediction's integration",
          shape=(1,), check="positive", default=DEFAULT_ATOL),
    Param("substeps", "0: adaptive state prediction; N >= 1: N fixed RK4 steps per period",
          shape=(1,), check="nonnegative", default=0.0),
), [
    States("xhat", "prior state estimate x^-_k, (38) or (45)", shape=("m",)),
    States("P", "prior error covariance P^-_k, upper triangle", shape=("m", "m"), upper=True),
])

_IQ = DISCRETE_EKF_CONTRACT.index("Q")
_IR = DISCRETE_EKF_CONTRACT.index("R")
_ITS = DISCRETE_EKF_CONTRACT.index("Ts")
_IRTOL = DISCRETE_EKF_CONTRACT.index("rtol")
_IATOL = DISCRETE_EKF_CONTRACT.index("atol")
_ISUB = DISCRETE_EKF_CONTRACT.index("substeps")


# -- kernels -------------------------------------------------------------------------


def _predicted_covariance(A: np.ndarray, Pm: np.ndarray, L: np.ndarray, Rm: np.ndarray,
                          Qm: np.ndarray, Phi: np.ndarray) -> np.ndarray:
    """Upper triangle of ``P^-`` of the next sample from the prior ``Pm`` of this one.

    The Joseph-form update ``P^+ = A Pm A^T + L R L^T`` with ``A = I - L H``,
    then ``P^- = Phi P^+ Phi^T + Q`` (``Phi = expm(F Ts)``), symmetrised.
    """
    Pp = A @ Pm @ A.T + L @ Rm @ L.T  # Joseph form
    Pn = Phi @ Pp @ Phi.T
    Pn = 0.5 * (Pn + Pn.T) + 0.5 * (Qm + Qm.T)
    rows, cols = np.triu_indices(Pn.shape[0])
    return Pn[rows, cols]


def discrete_ekf_kernels(rk: Any, state: str, jacobian: str, sensors: str = "motor",
                         disturbance: bool = False) -> tuple[Any, Any]:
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
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (:mod:`fjctl.sensors`).
    disturbance : bool
        Augment the state with the ``n`` link-side disturbance torques.

    Returns
    -------
    update, output : callable
        ``f(t, x, u, theta)`` with ``theta`` packed by
        :data:`DISCRETE_EKF_CONTRACT`; ``x = [x^-_k, triu(P^-_k)]``, ``u =
        [y_k, u_k]``.  ``update`` returns ``[x^-_{k+1}, triu(P^-_{k+1})]``,
        ``output`` the posterior ``x^+_k`` (with ``q, dq`` for the new
        state, then ``d`` with the disturbance state).

    Raises
    ------
    ValueError
        For an unknown option.
    """
    check_options(state, jacobian)
    if check_sensors(sensors) != "motor" or check_disturbance(disturbance):
        return _general_kernels(rk, state, jacobian, sensors, disturbance)
    if state == "conventional":
        dynamics = rk.dynamics_conventional
        jac = rk.jacobian_conventional
    else:
        dynamics = rk.dynamics_new
        jac = rk.jacobian_new_exact if jacobian == "exact" else rk.jacobian_new_paper
    new_state = state == "new"
    def model_rhs(t, x, tau, theta):
        """The filter's model (39) or (46) with the torque ``tau`` (held by the caller)."""
        return dynamics(x, tau, theta[_P], theta[_K], theta[_J], theta[_SCALE])

    # One period of the model with the torque held (Dormand-Prince with
    # error control, tolerances from theta); NaN if the period fails.
    adaptive_step = period_integrator(model_rhs)
    def predict_state(t, xp, tau, theta, Ts, rtol, atol, nsub):
        """The model over one period: adaptive (nsub = 0) or nsub RK4 steps."""
        if nsub == 0:
            return adaptive_step(t, xp, tau, theta, Ts, rtol, atol)
        m = xp.shape[0]
        h = Ts / nsub
        xs = xp.copy()
        tmp = np.empty(m)
        for _ in range(nsub):
            k1 = model_rhs(t, xs, tau, theta)
            for i in range(m):
                tmp[i] = xs[i] + 0.5 * h * k1[i]
            k2 = model_rhs(t, tmp, tau, theta)
            for i in range(m):
                tmp[i] = xs[i] + 0.5 * h * k2[i]
            k3 = model_rhs(t, tmp, tau, theta)
            for i in range(m):
                tmp[i] = xs[i] + h * k3[i]
            k4 = model_rhs(t, tmp, tau, theta)
            for i in range(m):
                xs[i] += h / 6.0 * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
        return xs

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

    def update(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        Qm, Rm = theta[_IQ], theta[_IR]
        Ts = float(theta[_ITS][0])
        n = k.shape[0]
        m, ny = 4 * n, 2 * n
        Pm, L, xp = posterior_numpy(x, u, theta)
        A = np.eye(m)
        A[:, ny:] -= L  # I - L H
        tau = u[ny : ny + n].copy()
        xn = predict_state(t, xp, tau, theta, Ts, float(theta[_IRTOL][0]),
                           float(theta[_IATOL][0]), int(theta[_ISUB][0]))
        Phi = expm_numpy(Ts * jac(xp, tau, p, k, j, scale))
        return np.concatenate((xn, _predicted_covariance(A, Pm, L, Rm, Qm, Phi)))

    def output(t, x, u, theta):
        k = theta[_K]
        n = k.shape[0]
        _, _, xp = posterior_numpy(x, u, theta)
        if not new_state:
            return xp
        return np.concatenate((xp, xp[2 * n : 3 * n] + xp[:n] / k,
                               xp[3 * n :] + xp[n : 2 * n] / k))

    return update, output


def _general_kernels(rk: Any, state: str, jacobian: str, sensors: str,
                     disturbance: bool) -> tuple[Any, Any]:
    """The discrete EKF cycle with any measurement model and the disturbance state.

    The cycle of the module notes with an explicit ``H``
    (:func:`fjctl.sensors.measurement_matrix`, from the filter's ``K`` at
    every call): ``S = H P^- H^T + R_d``, ``L^T = S^{-1} H P^-``, the Joseph
    form with ``A = I - L H``; the model and its Jacobian are
    :func:`fjctl.ekf.filter_model` (augmented with ``d``, ``dd/dt = 0``,
    when ``disturbance``).  ``u = [y_k (ny), u_k (n)]``.
    """
    dynamics, jac = filter_model(rk, state, jacobian, disturbance)
    new = state == "new"

    def model_rhs(t, x, tau, theta):
        return dynamics(x, tau, theta[_P], theta[_K], theta[_J], theta[_SCALE])

    adaptive_step = period_integrator(model_rhs)

    def predict_state(t, xp, tau, theta, Ts, rtol, atol, nsub):
        if nsub == 0:
            return adaptive_step(t, xp, tau, theta, Ts, rtol, atol)
        h = Ts / nsub
        xs = xp.copy()
        for _ in range(nsub):
            k1 = model_rhs(t, xs, tau, theta)
            k2 = model_rhs(t, xs + 0.5 * h * k1, tau, theta)
            k3 = model_rhs(t, xs + 0.5 * h * k2, tau, theta)
            k4 = model_rhs(t, xs + h * k3, tau, theta)
            xs = xs + h / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)
        return xs

    def posterior(x, u, theta):
        k = theta[_K]
        Rm = theta[_IR]
        m, ny = theta[_IQ].shape[0], Rm.shape[0]
        H = measurement_matrix(k, sensors, state, disturbance)
        xm = x[:m]
        Pm = _matrix(x[m:], m)
        HP = H @ Pm
        S = HP @ H.T + Rm
        Lt = np.linalg.solve(S, HP)  # L^T = S^-1 H P (S, P symmetric)
        xp = xm + Lt.T @ (u[:ny] - H @ xm)
        return Pm, H, Lt.T, xp

    def update(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        Qm, Rm = theta[_IQ], theta[_IR]
        Ts = float(theta[_ITS][0])
        n = k.shape[0]
        m, ny = Qm.shape[0], Rm.shape[0]
        Pm, H, L, xp = posterior(x, u, theta)
        A = np.eye(m) - L @ H
        tau = u[ny : ny + n].copy()
        xn = predict_state(t, xp, tau, theta, Ts, float(theta[_IRTOL][0]),
                           float(theta[_IATOL][0]), int(theta[_ISUB][0]))
        Phi = expm_numpy(Ts * jac(xp, tau, p, k, j, scale))
        return np.concatenate((xn, _predicted_covariance(A, Pm, L, Rm, Qm, Phi)))

    def output(t, x, u, theta):
        k = theta[_K]
        _, _, _, xp = posterior(x, u, theta)
        return estimate_outputs(xp, k, new, disturbance)

    return update, output


def _matrix(states: np.ndarray, m: int) -> np.ndarray:
    rows, cols = np.triu_indices(m)
    P = np.empty((m, m))
    P[rows, cols] = states
    P[cols, rows] = states
    return P


# -- noise covariances -----------------------------------------------------------------


def discrete_covariances(Q: Any, R: Any, Ts: Any) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample covariances ``Q_d = Q Ts``, ``R_d = R / Ts`` of continuous ``Q``, ``R``.

    Parameters
    ----------
    Q : array_like
        Process-noise spectral density of the continuous filter (43) (any
        shape the filters accept: scalar, diagonal vector or matrix).
    R : array_like
        Measurement-noise spectral density of (44).
    Ts : float
        Sampling period (s), positive.

    Returns
    -------
    Q_d, R_d : ndarray
        The covariances of the discrete filter (:func:`discrete_ekf`) that
        make it tend to the continuous filter with ``Q``, ``R`` as ``Ts ->
        0`` (see the module notes), in the shapes given.

    Raises
    ------
    ValueError
        For a ``Ts`` that is not positive and finite, or non-finite ``Q``, ``R``.

    Examples
    --------
    >>> from fjctl.digital.ekf import discrete_covariances
    >>> Qd, Rd = discrete_covariances(1.0, 1.0, 1e-3)
    >>> float(Qd), float(Rd)
    (0.001, 1000.0)
    """
    ts = as_period(Ts, "Ts")
    return as_float_array(Q, "Q") * ts, as_float_array(R, "R") / ts


def continuous_covariances(Q_d: Any, R_d: Any, Ts: Any) -> tuple[np.ndarray, np.ndarray]:
    """The inverse of :func:`discrete_covariances`: ``Q = Q_d / Ts``, ``R = R_d Ts``.

    Parameters
    ----------
    Q_d, R_d : array_like
        Per-sample covariances of the discrete filter.
    Ts : float
        Sampling period (s), positive.

    Returns
    -------
    Q, R : ndarray
        Spectral densities of the corresponding continuous filter (43)-(44).
    """
    ts = as_period(Ts, "Ts")
    return as_float_array(Q_d, "Q_d") / ts, as_float_array(R_d, "R_d") * ts


# -- the block -------------------------------------------------------------------------


def _period_check(key: str, dt: float) -> Any:
    def check(arr: np.ndarray) -> None:
        # The block's python-control timebase is dt; a prediction over
        # another period would silently desynchronise the filter.
        if arr.shape != (1,) or float(arr[0]) != dt:
            raise ValueError(f"parameter {key!r} must equal the block's dt = {dt!r} "
                             f"(build the filter with dt=Ts to change the period), got {arr}")
    return check


def _substeps_check(key: str) -> Any:
    def check(arr: np.ndarray) -> None:
        # The kernel truncates to an int: a fraction would silently change.
        if arr.shape != (1,) or not (arr[0] >= 0 and float(arr[0]).is_integer()):
            raise ValueError(f"parameter {key!r} must be a non-negative integer "
                             f"(0: adaptive prediction), got {arr}")
    return check


@block_factory
def discrete_ekf(
    robot: Any,
    state: State = "new",
    jacobian: JacobianForm = "exact",
    *,
    dt: float,
    Q: Any = None,
    R: Any = None,
    P0: Any = None,
    xhat0: Any = None,
    covariances: str = "physical",
    sensors: str = "motor",
    disturbance: bool = False,
    rtol: float = DEFAULT_RTOL,
    atol: float = DEFAULT_ATOL,
    substeps: int = 0,
    name: str = "ekf",
) -> KernelSystem:
    r"""The discrete-time EKF of a flexible-joint robot, one cycle per period ``dt``.

    Usually built as ``fjctl.ekf(robot, state, jacobian, dt=Ts, ...)``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot the filter believes in.
    state : {"new", "conventional"}
        State coordinates, (45) or (38), as in :func:`fjctl.ekf.ekf`.
    jacobian : {"exact", "paper"}
        The ``F`` of the covariance prediction: exact, or (47) as printed
        (new state; the conventional (40) is exact either way).
    dt : float
        Sampling period ``Ts`` (s), positive and finite; the system's
        python-control timebase.
    Q : float, array_like of shape (4n,) or (4n, 4n), optional
        Process-noise covariance *per sample* ``Q_d``, SPD; default that of
        the preset ``covariances``.  ``Q_d = Q Ts`` matches a continuous
        filter's ``Q`` to first order (:func:`discrete_covariances`).
    R : float, array_like of shape (2n,) or (2n, 2n), optional
        Measurement-noise covariance of one sample ``R_d``, SPD; default
        that of the preset.  ``R_d = R / Ts`` matches a continuous filter's
        ``R``.
    P0 : float, array_like of shape (4n,) or (4n, 4n), optional
        Prior covariance ``P^-_0`` at the first sample, SPD; default that
        of the preset.
    xhat0 : array_like, shape (4n,), optional
        Prior estimate ``x^-_0``; default zeros.
    covariances : {"physical", "paper"}
        Where the ``Q``, ``R``, ``P0`` not given come from.  ``"physical"``
        (default): :func:`fjctl.ekf.covariances` with ``ts=dt`` (``Q_d``
        the Van Loan integral of the physical ``Q`` over one period, ``R_d``
        the variance of one reading).  ``"paper"``: ``Q = R = P0 = I`` per
        sample, the paper's Section 7.2 read per sample, as the
        reproduction's sampled reading uses it.
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (:mod:`fjctl.sensors`), as in
        :func:`fjctl.ekf.ekf`; ``R`` is then ``(3n, 3n)`` for an extra
        sensor.
    disturbance : bool
        Augment the estimate with ``n`` link-side disturbance torques (a
        random walk, :mod:`fjctl.sensors`).
    rtol, atol : float
        Tolerances of the state prediction's integration over one period
        (parameters ``<name>.rtol``, ``<name>.atol``), positive.
    substeps : int
        ``0`` (default): the adaptive prediction to ``rtol``, ``atol``;
        ``N >= 1``: ``N`` steps of the classical Runge-Kutta method per
        period instead (parameter ``<name>.substeps``), a fixed cost per
        cycle (see the module notes).
    name : str
        System name (prefix of parameter keys).

    Returns
    -------
    KernelSystem
        A discrete-time system with ``dt = Ts``.  Inputs, states and outputs
        are named as the continuous filter's (:func:`fjctl.ekf.ekf_signal_labels`):
        inputs ``theta_m[i], dtheta_m[i]`` (then ``tau_J_m[i]`` or
        ``q_m[i]``: the sample ``y_k``) and ``u[i]`` (the torque ``u_k``
        held over the next period); states the prior ``xhat[i]`` and the
        upper triangle ``P[i,j]`` of ``P^-_k``; outputs the posterior
        ``x^+_k`` (and ``q_hat``, ``dq_hat`` by (3) for the new state, then
        ``d_hat`` with the disturbance state), which depend on ``y_k`` only
        (``block.direct_inputs``).
        Parameters ``<name>.p, K, J, scale`` (the nominal robot),
        ``<name>.Q``, ``<name>.R`` (per sample), ``<name>.Ts`` (equal to
        ``dt``), ``<name>.rtol``, ``<name>.atol`` and ``<name>.substeps``.

    Raises
    ------
    TypeError
        For a robot that is not a :class:`fjctl.robot.FlexibleJointRobot`.
    ValueError
        For a ``dt`` that is not positive and finite, an unknown ``state``,
        ``jacobian``, ``covariances`` or ``sensors``, a ``disturbance`` that
        is not a bool, a ``Q``, ``R`` or ``P0`` that is not SPD of the
        right shape, an ``xhat0`` of the wrong shape, tolerances that are
        not positive and finite, or a ``substeps`` that is not a
        non-negative integer.

    Notes
    -----
    The cycle, the correspondence to the continuous filter and the two
    discretisations (the model integrated with the torque held for the
    state, ``expm(F Ts)`` for the covariance) are stated in :mod:`fjctl.digital.ekf`.  One
    evaluation of ``block.update`` is one complete filter cycle (update
    with ``y_k``, predict to ``k + 1``): what the paper times per sampling
    period.

    Examples
    --------
    >>> import numpy as np, fjctl
    >>> from fjctl.digital.ekf import discrete_ekf
    >>> robot = fjctl.models.paper_two_link()
    >>> est = discrete_ekf(robot, "new", "paper", dt=1e-3)
    >>> est.dt, est.ninputs, est.nstates, est.noutputs
    (0.001, 6, 44, 12)
    """
    ts = as_period(dt, "dt")
    setup = filter_setup(robot, state, jacobian, Q, R, P0, xhat0, covariances, ts=ts,
                         sensors=sensors, disturbance=disturbance)
    as_name(name, "name")
    rt = as_float(rtol, "rtol", positive=True)
    at = as_float(atol, "atol", positive=True)
    nsub = as_int(substeps, "substeps", minimum=0)
    n, m, jac_form = setup.n, setup.m, setup.jacobian
    Qm, Rm, P0m, xh0 = setup.Q, setup.R, setup.P0, setup.xhat0
    general = setup.sensors != "motor" or setup.disturbance

    key: tuple[Any, ...] = ("discrete_ekf", robot.module.__name__, state, jac_form)
    if general:
        key += (setup.sensors, setup.disturbance)

    update, output = interpreted_pair(key, lambda: discrete_ekf_kernels(
        robot.kernels(), state, jac_form, setup.sensors, setup.disturbance))
    labels = ekf_signal_labels(n, state, setup.sensors, setup.disturbance)
    dims = {**model_dims(robot), "m": m, "ny": setup.ny}
    validators = DISCRETE_EKF_CONTRACT.validators(name)
    validators["Ts"] = _period_check(f"{name}.Ts", ts)
    validators["substeps"] = _substeps_check(f"{name}.substeps")
    rows, cols = np.triu_indices(m)
    block = KernelBlock(
        name=name,
        states=labels["states"],
        inputs=labels["inputs"],
        outputs=labels["outputs"],
        update=update,
        output=output,
        params=DISCRETE_EKF_CONTRACT.values(
            dims, **model_values(robot), Q=Qm, R=Rm, Ts=ts, rtol=rt, atol=at, substeps=float(nsub)),
        feedthrough=True,
        direct_inputs=labels["inputs"][: setup.ny],
        kernel_key=key,
        x0=np.concatenate([xh0, P0m[rows, cols]]),
        state_scale=setup.state_scale,
        validators=validators,
        info={"robot": robot, "state": state, "jacobian": jacobian,
              "contract": DISCRETE_EKF_CONTRACT, "sensors": setup.sensors,
              "disturbance": setup.disturbance},
        dt=ts,
    )
    return KernelSystem(block)
