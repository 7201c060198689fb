r"""Continuous-time extended Kalman filters (42)-(44) as python-control blocks.

Two state choices estimate the links of a flexible-joint robot from motor
measurements ``y = h(x) = [theta, dtheta]`` (41):

* ``state="conventional"``: ``x = [q, dq, theta, dtheta]`` (38) with the
  dynamics (39) and the Jacobian (40) (Section 5.1);
* ``state="new"``: ``x = [Z, dZ, theta, dtheta]`` (45), ``Z = K (q - theta)``,
  with the dynamics (46) and either the exact Jacobian of (46) or (47) as
  printed, which holds ``M^{-1}``, ``C`` and ``G`` constant although they
  depend on ``q = theta + Z/K`` (Section 5.2).

Both filters integrate

.. math::

    \dot{\hat x} = f(\hat x, u) + L\,(y - H \hat x), \qquad
    \dot P = F P + P F^T + Q - L H P, \qquad L = P H^T R^{-1},

(42)-(44), with ``F = df/dx`` at ``xhat`` and ``H = [0 0 I 0; 0 0 0 I]``
(41) (the same matrix for both states: the motors are measured directly).
The covariance is part of the block state, so the filter is an ordinary
continuous-time :class:`control.NonlinearIOSystem` that can be wired to a
plant and a controller with :func:`control.interconnect`.  ``P`` is
symmetric, and so is its rate (43): the states are its upper triangle,
``P[i,j]`` for ``i <= j`` row by row (``m (m + 1) / 2`` of them for
``m = 4n``, 36 instead of 64 for two links), which
:func:`covariance_states` and :func:`covariance_matrix` convert.  Storing
the lower triangle too would only duplicate states: it made the stiff
solver's Jacobian twice as wide in that block, with identical column pairs.

The filter uses the *nominal* robot it is built from (its ``M``, ``C``,
``G``, ``K``, ``J``); the plant it observes may be perturbed.

The covariances ``Q``, ``R``, ``P(0)`` default to :func:`covariances`: a
correlated process noise derived from a stated uncertainty of ``M``, ``J``
and ``K`` and unmodelled torques, and the Section 7.2 sensor (every number a
named constant of this module).  The paper's ``Q = R = P(0) = I`` is the
preset ``covariances="paper"`` (:data:`PAPER_COVARIANCES`), which the
reproduction uses.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._ekf_model import (
    CORIOLIS_ERROR,
    COVARIANCE_PRESETS,
    DISTURBANCE_RATE_DENSITY,
    EKF_CONTRACT,
    GRAVITY_ERROR,
    LINK_INERTIA_ERROR,
    LINK_TORQUE_NOISE,
    MOTOR_INERTIA_ERROR,
    MOTOR_TORQUE_NOISE,
    PAPER_COVARIANCES,
    SENSOR_NOISE_AMPLITUDE,
    SENSOR_PERIOD,
    SENSOR_VELOCITY_STD,
    STATE_NOISE_FLOOR,
    STIFFNESS_ERROR,
    TORQUE_CORRELATION_TIME,
    TORQUE_SENSOR_NOISE_AMPLITUDE,
    TORQUE_SENSOR_STD,
    TYPICAL_SAMPLES,
    TYPICAL_WINDOW,
    FilterSetup,
    JacobianForm,
    State,
    check_options,
    check_preset,
    check_robot,
    covariance_matrix,
    covariance_states,
    covariances,
    ekf_signal_labels,
    estimate_outputs,
    filter_model,
    filter_setup,
    initial_estimate,
    new_state_map,
    physical_covariances,
    preset_covariances,
    typical_magnitudes,
)
from ._validate import (
    as_name,
    as_timebase,
)
from .blocks import KernelBlock, KernelSystem, interpreted_pair
from .contract import (
    MODEL_POSITIONS,
    block_factory,
    model_dims,
    model_values,
)
from .robot import FlexibleJointRobot
from .sensors import (
    check_disturbance,
    check_sensors,
    measurement_matrix,
)

__all__ = [
    "COVARIANCE_PRESETS",
    "EKF_CONTRACT",
    "CORIOLIS_ERROR",
    "GRAVITY_ERROR",
    "LINK_INERTIA_ERROR",
    "LINK_TORQUE_NOISE",
    "MOTOR_INERTIA_ERROR",
    "MOTOR_TORQUE_NOISE",
    "PAPER_COVARIANCES",
    "SENSOR_NOISE_AMPLITUDE",
    "SENSOR_PERIOD",
    "SENSOR_VELOCITY_STD",
    "STATE_NOISE_FLOOR",
    "STIFFNESS_ERROR",
    "TORQUE_CORRELATION_TIME",
    "DISTURBANCE_RATE_DENSITY",
    "TORQUE_SENSOR_NOISE_AMPLITUDE",
    "TORQUE_SENSOR_STD",
    "TYPICAL_SAMPLES",
    "TYPICAL_WINDOW",
    "FilterSetup",
    "check_options",
    "check_preset",
    "covariance_matrix",
    "covariance_states",
    "covariances",
    "ekf",
    "ekf_kernels",
    "ekf_signal_labels",
    "estimate_outputs",
    "filter_model",
    "filter_setup",
    "initial_estimate",
    "new_state_map",
    "physical_covariances",
    "preset_covariances",
    "typical_magnitudes",
]

# Positions of the robot model in theta.
_P, _K, _J, _SCALE = MODEL_POSITIONS

# -- kernels -------------------------------------------------------------------------
def ekf_kernels(rk: Any, state: str, jacobian: str, sensors: str = "motor",
                disturbance: bool = False) -> tuple[Any, Any]:
    """``(update, output)`` kernels of the EKF (42)-(44) on the robot kernels ``rk``.

    Parameters
    ----------
    rk : module
        Robot kernels (:meth:`fjctl.robot.FlexibleJointRobot.kernels`).
    state : {"conventional", "new"}
        State coordinates, (38) or (45).
    jacobian : {"exact", "paper"}
        ``F`` of (43): exact, or (47) as printed (new state only).
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (:mod:`fjctl.sensors`).
    disturbance : bool
        Augment the state with the ``n`` link-side disturbance torques.

    Returns
    -------
    update, output : callable
        ``f(t, x, u, theta)`` with ``theta`` packed by :data:`EKF_CONTRACT`
        (``p, K, J, scale, Q, R``).

    Notes
    -----
    ``state`` and ``jacobian`` choose, once, which dynamics and Jacobian
    kernels the closures call, so the kernels have no run-time branch on
    them.  The C of the same update (:mod:`fjctl.ccore.emitters`) is its
    twin.

    Raises
    ------
    ValueError
        For an unknown ``state``, ``jacobian`` or ``sensors``.
    """
    check_options(state, jacobian)
    if check_sensors(sensors) != "motor" or check_disturbance(disturbance):
        return _general_kernels(rk, state, jacobian, sensors, disturbance)
    if state == "conventional":
        dynamics = rk.dynamics_conventional
        jac = rk.jacobian_conventional  # (40) printed == exact; see robot.jacobian
    else:
        dynamics = rk.dynamics_new
        jac = rk.jacobian_new_exact if jacobian == "exact" else rk.jacobian_new_paper

    i_q, i_r = EKF_CONTRACT.index("Q"), EKF_CONTRACT.index("R")

    def update(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        Qm, Rm = theta[i_q], theta[i_r]
        n = k.shape[0]
        m = 4 * n
        xh = x[:m]
        Ps = covariance_matrix(x[m:], m)
        tau = u[2 * n : 3 * n]
        f = dynamics(xh, tau, p, k, j, scale)
        F = jac(xh, tau, p, k, j, scale)
        # (44) with L^T = R^-1 H P (R, P symmetric); H P is a row block of P.
        Lt = np.linalg.solve(Rm, Ps[2 * n :, :])
        dx = f + Lt.T @ (u[: 2 * n] - xh[2 * n :])
        FP = F @ Ps
        dP = FP + FP.T + Qm - Lt.T @ Ps[2 * n :, :]
        return np.concatenate((dx, covariance_states(0.5 * (dP + dP.T))))

    if state == "conventional":

        def output(t, x, u, theta):
            n = theta[_K].shape[0]
            return x[: 4 * n].copy()

    else:

        def output(t, x, u, theta):
            k = theta[_K]
            n = k.shape[0]
            # (3): q = theta + Z/K, and its derivative dq = dtheta + dZ/K
            q = x[2 * n : 3 * n] + x[:n] / k
            dq = x[3 * n : 4 * n] + x[n : 2 * n] / k
            return np.concatenate((x[: 4 * n], q, dq))

    return update, output


def _general_kernels(rk: Any, state: str, jacobian: str, sensors: str,
                     disturbance: bool) -> tuple[Any, Any]:
    """The continuous EKF (42)-(44) with any measurement model and the disturbance state.

    The formulas of :func:`ekf_kernels` with an explicit ``H``
    (:func:`fjctl.sensors.measurement_matrix`, built from the filter's
    ``K`` at every call, so an overridden ``K`` moves it too): ``L^T =
    R^{-1} H P``, ``dxhat = f + L (y - H xhat)``, ``dP = F P + P F^T + Q - L
    H P``.  ``u = [y (ny), torque (n)]``.
    """
    dynamics, jac = filter_model(rk, state, jacobian, disturbance)
    i_q, i_r = EKF_CONTRACT.index("Q"), EKF_CONTRACT.index("R")
    new = state == "new"

    def update(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        Qm, Rm = theta[i_q], theta[i_r]
        n = k.shape[0]
        m = Qm.shape[0]
        ny = Rm.shape[0]
        xh = x[:m]
        Ps = covariance_matrix(x[m:], m)
        tau = u[ny : ny + n]
        H = measurement_matrix(k, sensors, state, disturbance)
        f = dynamics(xh, tau, p, k, j, scale)
        F = jac(xh, tau, p, k, j, scale)
        HP = H @ Ps
        Lt = np.linalg.solve(Rm, HP)
        dx = f + Lt.T @ (u[:ny] - H @ xh)
        FP = F @ Ps
        dP = FP + FP.T + Qm - Lt.T @ HP
        return np.concatenate((dx, covariance_states(0.5 * (dP + dP.T))))

    def output(t, x, u, theta):
        k = theta[_K]
        n = k.shape[0]
        m = theta[i_q].shape[0]
        return estimate_outputs(x[:m], k, new, m > 4 * n)

    return update, output


@block_factory
def ekf(
    robot: FlexibleJointRobot,
    state: State = "new",
    jacobian: JacobianForm = "exact",
    *,
    Q: Any = None,
    R: Any = None,
    P0: Any = None,
    xhat0: Any = None,
    covariances: str = "physical",
    sensors: str = "motor",
    disturbance: bool = False,
    name: str = "ekf",
    dt: float = 0.0,
) -> KernelSystem:
    r"""The continuous-time EKF (42)-(44) of a flexible-joint robot, or its sampled form.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot the filter believes in (``M``, ``C``, ``G``, ``K``,
        ``J``); the observed plant may differ.
    state : {"new", "conventional"}
        ``"conventional"``: ``x = [q, dq, theta, dtheta]`` (38), dynamics
        (39), Jacobian (40).  ``"new"``: ``x = [Z, dZ, theta, dtheta]`` (45),
        dynamics (46).
    jacobian : {"exact", "paper"}
        The ``F`` of (43).  For ``state="new"``, ``"exact"`` is the full
        derivative of (46) and ``"paper"`` is (47) as printed (``M^{-1}``,
        ``C``, ``G`` held constant).  For ``state="conventional"`` both give
        the exact derivative of (39): (40) *is* that derivative once its
        notational slips are read correctly (see
        :meth:`fjctl.robot.FlexibleJointRobot.jacobian`).
    Q : float, array_like of shape (4n,) or (4n, 4n), optional
        Process-noise covariance, symmetric positive definite (a scalar or a
        vector means a multiple of ``I`` or a diagonal).  Default: that of
        the preset ``covariances``.  Note that the same ``Q`` means
        different things in the two coordinates: in (45) the first blocks
        are torques (N m), in (38) angles (rad).
    R : float, array_like of shape (2n,) or (2n, 2n), optional
        Measurement-noise covariance of ``[theta, dtheta]``, SPD; default
        that of the preset.
    P0 : float, array_like of shape (4n,) or (4n, 4n), optional
        Initial covariance ``P(0)``, SPD; default that of the preset.
    xhat0 : array_like, shape (4n,), optional
        Initial estimate in the coordinates of ``state`` (see
        :func:`initial_estimate`); default zeros.
    covariances : {"physical", "paper"}
        Where the ``Q``, ``R``, ``P0`` not given come from.
        ``"physical"`` (default): :func:`covariances` with its defaults,
        derived from a stated model uncertainty (20 % on ``M``, 30 % on
        ``J`` and ``K``), unmodelled torques and the Section 7.2 sensor,
        densities for this filter and per sample with ``dt > 0``.
        ``"paper"`` (:data:`PAPER_COVARIANCES`): ``Q = R = P0 = I`` as
        printed in Section 7.2 (per sample with ``dt > 0``), what the
        reproduction uses.
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (:mod:`fjctl.sensors`): the motor encoders
        ``y = [theta, dtheta]`` of (41) (default), with joint-torque
        sensors ``tau_J = K (theta - q)`` as well, or with link encoders
        ``q``.  Its ``H`` is exact (:func:`fjctl.sensors.measurement_matrix`).
    disturbance : bool
        Augment the estimate with ``n`` link-side disturbance torques, a
        random walk (:mod:`fjctl.sensors`; its density is
        ``disturbance_rate`` of :func:`covariances`).  Default False.
    name : str
        System name (prefix of parameter keys).
    dt : float
        Timebase: ``0`` (default) for this continuous filter; a sampling
        period ``Ts > 0`` (s) for the discrete filter of
        :func:`fjctl.digital.ekf.discrete_ekf` (update with the sample,
        predict over one period), with the same signals, whose ``Q`` and
        ``R`` are covariances *per sample* (``Q Ts`` and ``R / Ts`` match
        this filter's ``Q`` and ``R``).

    Returns
    -------
    KernelSystem
        With ``dt > 0`` see :func:`fjctl.digital.ekf.discrete_ekf`.
        Inputs ``theta_m[i], dtheta_m[i]`` (the measurement ``y`` of (42),
        possibly noisy; then ``tau_J_m[i]`` or ``q_m[i]`` for the other
        measurement models) and ``u[i]`` (the applied motor torque
        ``u = u_s + u_f`` of (8)).  With ``disturbance=True`` the estimate
        has ``5n`` states and the outputs end with ``d_hat[i]``.  States ``xhat[i]`` (``4n``) then
        ``P[i,j]`` for ``i <= j`` (the upper triangle of the symmetric ``P``
        row by row; :func:`covariance_matrix` rebuilds ``P``).  Outputs ``q_hat[i], dq_hat[i],
        theta_hat[i], dtheta_hat[i]`` (conventional) or ``Z_hat[i],
        dZ_hat[i], theta_hat[i], dtheta_hat[i], q_hat[i], dq_hat[i]`` (new,
        ``q_hat = theta_hat + Z_hat/K`` by (3)); outputs depend on the state
        only.  Parameters ``<name>.p``, ``<name>.K``, ``<name>.J``,
        ``<name>.scale`` (the nominal robot), ``<name>.Q`` and ``<name>.R``
        (validated SPD when overridden).  ``sys.x0`` is
        ``[xhat0, covariance_states(P0)]``.

    Raises
    ------
    ValueError
        For an unknown ``state``, ``jacobian``, ``covariances`` or
        ``sensors``, a ``disturbance`` that is not a bool, a ``Q``,
        ``R`` or ``P0`` that is not SPD of the right shape, an ``xhat0`` of
        wrong shape, or a ``dt`` that is negative or not finite.

    Notes
    -----
    Only the upper triangle of ``P`` is a state, so the integrated ``P`` is
    symmetric by construction; ``dP/dt`` is symmetrised, ``(A + A^T)/2``,
    as it is formed.

    One evaluation of the filter (what the paper's Table 1 times) is one
    call of the update kernel, ``sys.block.update(t, x, u, theta)`` with
    ``theta = sys.block.pack(sys.params)``, ``x = sys.x0`` and ``u`` of
    length ``3n`` (timed in C, as Table 1 is, by
    :meth:`fjctl.ccore.diagram.CDiagram.evaluation_time`).

    Examples
    --------
    >>> import numpy as np, fjctl
    >>> from fjctl.ekf import ekf
    >>> robot = fjctl.models.paper_two_link()
    >>> est = ekf(robot, "new", "paper")
    >>> est.ninputs, est.nstates, est.noutputs
    (6, 44, 12)
    >>> theta = est.block.pack(est.params)
    >>> est.block.update(0.0, est.x0, np.zeros(6), theta).shape
    (44,)
    """
    check_robot(robot)
    if as_timebase(dt, "dt"):
        from .digital.ekf import discrete_ekf

        return discrete_ekf(robot, state, jacobian, dt=dt, Q=Q, R=R, P0=P0, xhat0=xhat0,
                            covariances=covariances, sensors=sensors,
                            disturbance=disturbance, name=name)
    setup = filter_setup(robot, state, jacobian, Q, R, P0, xhat0, covariances,
                         sensors=sensors, disturbance=disturbance)
    as_name(name, "name")
    n, m, jac_form = setup.n, setup.m, setup.jacobian
    Qm, Rm, P0m, xh0 = setup.Q, setup.R, setup.P0, setup.xhat0
    general = setup.sensors != "motor" or setup.disturbance
    key: tuple[Any, ...] = ("ekf", robot.module.__name__, state, jac_form)
    if general:
        key += (setup.sensors, setup.disturbance)

    update, output = interpreted_pair(key, lambda: ekf_kernels(
        robot.kernels(), state, jac_form, setup.sensors, setup.disturbance))

    labels = ekf_signal_labels(n, state, setup.sensors, setup.disturbance)
    dims = {**model_dims(robot), "m": m, "ny": setup.ny}
    block = KernelBlock(
        name=name,
        states=labels["states"],
        inputs=labels["inputs"],
        outputs=labels["outputs"],
        update=update,
        output=output,
        params=EKF_CONTRACT.values(dims, **model_values(robot), Q=Qm, R=Rm),
        feedthrough=False,
        kernel_key=key,
        x0=np.concatenate([xh0, covariance_states(P0m)]),
        state_scale=setup.state_scale,
        validators=EKF_CONTRACT.validators(name),
        info={"robot": robot, "state": state, "jacobian": jacobian, "contract": EKF_CONTRACT,
              "sensors": setup.sensors, "disturbance": setup.disturbance},
    )
    return KernelSystem(block)

