"""The filter model the continuous and the discrete EKFs share.

The states (38) and (45), the Jacobian forms, the measurement model, the
covariances ``Q``, ``R``, ``P(0)`` (from physics, :func:`covariances`, or
the paper's preset), their triangle storage and the setup of a filter.
:mod:`fjctl.ekf` (the continuous filter (42)-(44)) and
:mod:`fjctl.digital.ekf` (the discrete one) both build on it; the public
names are :mod:`fjctl.ekf`'s.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np

from ._validate import (
    as_float,
    as_float_array,
    as_int,
    as_period,
)
from .blocks import indexed
from .contract import (
    MODEL,
    Contract,
    Param,
    States,
    spd_problem,
)
from .robot import FlexibleJointRobot
from .sensors import (
    augmented_model,
    check_disturbance,
    check_sensors,
    measurement_labels,
    measurement_size,
)

__all__ = [
    "CORIOLIS_ERROR",
    "COVARIANCE_PRESETS",
    "DISTURBANCE_RATE_DENSITY",
    "EKF_CONTRACT",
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
    "TORQUE_SENSOR_NOISE_AMPLITUDE",
    "TORQUE_SENSOR_STD",
    "TYPICAL_SAMPLES",
    "TYPICAL_WINDOW",
    "FilterSetup",
    "JacobianForm",
    "State",
    "check_options",
    "check_robot",
    "check_preset",
    "covariance_matrix",
    "covariance_states",
    "covariances",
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

State = Literal["conventional", "new"]
JacobianForm = Literal["exact", "paper"]

_STATES = ("conventional", "new")
_JACOBIANS = ("exact", "paper")

#: Parameters (the nominal robot, ``Q`` and ``R`` of (43)-(44)) and states of
#: the filter; ``m = 4n`` estimated states, ``ny = 2n`` measurements (41).
EKF_CONTRACT = Contract("ekf", MODEL + (
    Param("Q", "process-noise covariance Q of (43)", shape=("m", "m"), check="spd"),
    Param("R", "measurement-noise covariance R of (44)", shape=("ny", "ny"), check="spd"),
), [
    States("xhat", "state estimate, (38) or (45)", shape=("m",)),
    States("P", "error covariance P of (43), upper triangle", shape=("m", "m"), upper=True),
])


def filter_model(rk: Any, state: str, jacobian: str, disturbance: bool) -> tuple[Any, Any]:
    """``(dynamics, jacobian)`` of a filter's model: (39)/(46) and (40)/exact/(47), or augmented.

    Parameters
    ----------
    rk : module
        Robot kernels.
    state, jacobian : str
        As in :func:`ekf`.
    disturbance : bool
        The model augmented with the disturbance state
        (:func:`fjctl.sensors.augmented_model`).

    Returns
    -------
    dynamics, jacobian : callable
        ``f(x, u, p, k, j, scale)`` and ``F(x, u, p, k, j, scale)``.
    """
    if disturbance:
        return augmented_model(rk, state, jacobian)
    if state == "conventional":
        return rk.dynamics_conventional, rk.jacobian_conventional
    return rk.dynamics_new, (rk.jacobian_new_exact if jacobian == "exact"
                             else rk.jacobian_new_paper)


def estimate_outputs(xh: np.ndarray, k: np.ndarray, new: bool, disturbance: bool) -> np.ndarray:
    """A filter's outputs from its estimate ``xh``: (38), or (45) and ``q, dq`` by (3); ``d``.

    Parameters
    ----------
    xh : ndarray, shape (4n,) or (5n,)
        The estimate (with the disturbance states last).
    k : ndarray, shape (n,)
        The filter's stiffness.
    new : bool
        Whether ``xh`` is in the new state (45).
    disturbance : bool
        Whether ``xh`` ends with the disturbance states.

    Returns
    -------
    ndarray
        ``[q, dq, theta, dtheta, (d)]`` or ``[Z, dZ, theta, dtheta, q, dq, (d)]``.
    """
    n = k.shape[0]
    parts = [xh[: 4 * n]]
    if new:
        # (3): q = theta + Z/K, dq = dtheta + dZ/K
        parts += [xh[2 * n : 3 * n] + xh[:n] / k, xh[3 * n : 4 * n] + xh[n : 2 * n] / k]
    if disturbance:
        parts.append(xh[4 * n : 5 * n])
    return np.concatenate(parts)


# -- validation ----------------------------------------------------------------------


def _state_scale(robot: FlexibleJointRobot, state: str, disturbance: bool = False) -> np.ndarray:
    """Typical magnitude of each state, for the solver's absolute tolerance.

    ``Z = K (q - theta)`` and ``dZ`` are ``K`` times an angle, a disturbance
    state is a torque of the size :data:`LINK_TORQUE_NOISE`, and ``P[i,j]``
    carries the product of the scales of states ``i`` and ``j``.
    """
    n = robot.n
    ones = np.ones(n)
    per_state = np.concatenate(
        [robot.K, robot.K, ones, ones] if state == "new" else [ones, ones, ones, ones]
    )
    if disturbance:
        per_state = np.concatenate([per_state, np.full(n, LINK_TORQUE_NOISE)])
    return np.concatenate([per_state, covariance_states(np.outer(per_state, per_state))])


def _covariance(value: Any, m: int, name: str) -> np.ndarray:
    """``value`` as an SPD ``(m, m)`` matrix: None -> I, scalar -> s I, vector -> diag."""
    if value is None:
        return np.eye(m)
    arr = as_float_array(value, name, finite=False)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(m)
    elif arr.ndim == 1 and arr.shape == (m,):
        arr = np.diag(arr)
    if arr.shape != (m, m):
        raise ValueError(
            f"{name} must be a scalar, a vector of length {m} or an ({m}, {m}) matrix, "
            f"got shape {np.shape(value)}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    problem = spd_problem(arr)
    if problem is not None:
        raise ValueError(f"{name} must be {problem}, got {arr}")
    # Exactly symmetric from here on (the tolerance above allows round-off).
    return 0.5 * (arr + arr.T)


def check_robot(robot: Any) -> None:
    """Refuse anything but a :class:`~fjctl.robot.FlexibleJointRobot` (TypeError)."""
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")


def check_options(state: str, jacobian: str) -> None:
    """Raise ValueError unless ``state`` and ``jacobian`` name an EKF of this module.

    Parameters
    ----------
    state : {"conventional", "new"}
        The state choice, (38) or (45).
    jacobian : {"exact", "paper"}
        The Jacobian: exact, or (47) as printed (new state only).
    """
    if not isinstance(state, str) or state not in _STATES:
        raise ValueError(f"state must be 'conventional' or 'new', got {state!r}")
    if not isinstance(jacobian, str) or jacobian not in _JACOBIANS:
        raise ValueError(f"jacobian must be 'exact' or 'paper', got {jacobian!r}")


@dataclasses.dataclass(frozen=True)
class FilterSetup:
    """The checked arguments every EKF factory (continuous or discrete) starts from.

    Attributes
    ----------
    n, m : int
        Joints and estimated states (``m = 4 n``, ``5 n`` with the
        disturbance state).
    ny : int
        Measurements (``2 n`` for the motor encoders, else ``3 n``).
    sensors : str
        The measurement model (:data:`fjctl.sensors.SENSORS`).
    disturbance : bool
        Whether the state is augmented with the disturbance torques.
    jacobian : {"exact", "paper"}
        The Jacobian form compiled (the conventional state has one).
    Q, R, P0 : ndarray
        Exactly symmetric positive definite covariances.
    xhat0 : ndarray, shape (m,)
        Initial estimate.
    state_scale : ndarray
        Typical magnitude of every block state (estimate, then the upper
        triangle of ``P``), for the solver's absolute tolerance.
    """

    n: int
    m: int
    ny: int
    sensors: str
    disturbance: bool
    jacobian: str
    Q: np.ndarray
    R: np.ndarray
    P0: np.ndarray
    xhat0: np.ndarray
    state_scale: np.ndarray


def filter_setup(
    robot: Any, state: Any, jacobian: Any, Q: Any, R: Any, P0: Any, xhat0: Any,
    covariances: Any = "physical", ts: float | None = None, sensors: Any = "motor",
    disturbance: Any = False,
) -> FilterSetup:
    """Check the arguments of an EKF factory, continuous or discrete (:func:`ekf`).

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot.
    state, jacobian : str
        As in :func:`ekf`.
    Q, R, P0 : float, array_like or None
        Covariances: a scalar for ``s I``, a vector for a diagonal, or a
        matrix; None for the entry of the preset ``covariances``.
    xhat0 : array_like or None
        Initial estimate (zeros when None).
    covariances : {"physical", "paper"}
        The preset the None entries come from (:data:`COVARIANCE_PRESETS`):
        :func:`covariances` with its defaults (per sample for ``ts``), or
        ``I`` as printed in Section 7.2.
    ts : float, optional
        The discrete filter's period (None: the continuous filter).
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (:mod:`fjctl.sensors`).
    disturbance : bool
        Augment the state with the disturbance torques.

    Returns
    -------
    FilterSetup

    Raises
    ------
    TypeError
        For a robot that is not a :class:`FlexibleJointRobot`.
    ValueError
        For an unknown state, Jacobian, preset, ``sensors`` or
        ``disturbance``, a covariance that is not SPD or of the wrong
        shape, or a bad ``xhat0`` (each named).
    """
    check_robot(robot)
    check_options(state, jacobian)
    preset = check_preset(covariances)
    sensors = check_sensors(sensors)
    disturbance = check_disturbance(disturbance)
    n = robot.n
    m = 5 * n if disturbance else 4 * n
    ny = measurement_size(n, sensors)
    xh0 = np.zeros(m) if xhat0 is None else as_float_array(xhat0, "xhat0", finite=False)
    if xh0.shape != (m,) or not np.all(np.isfinite(xh0)):
        raise ValueError(f"xhat0 must be finite with shape ({m},), got shape {xh0.shape}")
    given = {"Q": Q, "R": R, "P0": P0}
    if any(v is None for v in given.values()):
        defaults = preset_covariances(robot, state, preset, ts=ts, sensors=sensors,
                                      disturbance=disturbance)
        given = {k: defaults[k] if v is None else v for k, v in given.items()}
    return FilterSetup(
        n=n, m=m, ny=ny, sensors=sensors, disturbance=disturbance,
        # Same kernel either way for the conventional state: share compiled code.
        jacobian="exact" if state == "conventional" else jacobian,
        Q=_covariance(given["Q"], m, "Q"), R=_covariance(given["R"], ny, "R"),
        P0=_covariance(given["P0"], m, "P0"),
        xhat0=xh0, state_scale=_state_scale(robot, state, disturbance),
    )


def check_preset(covariances: Any) -> str:
    """``covariances`` if it names a preset of :data:`COVARIANCE_PRESETS`, else ValueError.

    Parameters
    ----------
    covariances : {"physical", "paper"}
        The preset.

    Returns
    -------
    str
    """
    if not isinstance(covariances, str) or covariances not in COVARIANCE_PRESETS:
        raise ValueError(f"covariances must be one of {list(COVARIANCE_PRESETS)}, "
                         f"got {covariances!r}")
    return covariances


def preset_covariances(
    robot: FlexibleJointRobot, state: State = "new", preset: str = "physical", *,
    ts: float | None = None, sensors: str = "motor", disturbance: bool = False,
) -> dict[str, np.ndarray]:
    """``Q``, ``R`` and ``P0`` of a preset (:data:`COVARIANCE_PRESETS`) for a filter.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The filter's nominal robot.
    state : {"new", "conventional"}
        The filter's coordinates.
    preset : {"physical", "paper"}
        ``"physical"``: :func:`covariances` with its defaults; ``"paper"``:
        ``Q = R = P0 = I`` (Section 7.2 as printed; per sample for a
        discrete filter).
    ts : float, optional
        The discrete filter's period; None for the continuous filter.
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (the size of ``R``).
    disturbance : bool
        With the disturbance state (the size of ``Q`` and ``P0``).

    Returns
    -------
    dict
        ``{"Q": (m, m), "R": (ny, ny), "P0": (m, m)}``, ``m = 4n`` (``5n``
        with the disturbance state), ``ny = 2n`` (``3n`` with an extra
        sensor).

    Raises
    ------
    ValueError
        For an unknown preset, state or ``sensors``.
    """
    check_robot(robot)
    check_options(state, "exact")
    ny = measurement_size(robot.n, sensors)
    m = (5 if check_disturbance(disturbance) else 4) * robot.n
    if check_preset(preset) == "paper":
        return {"Q": np.eye(m), "R": np.eye(ny), "P0": np.eye(m)}
    return covariances(robot, state, ts=ts, sensors=sensors, disturbance=disturbance)


# -- public API ----------------------------------------------------------------------


@functools.cache
def _upper_triangle(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the upper triangle of an ``m x m`` matrix, row by row.

    Cached: ``np.triu_indices`` costs as much as the conversion it serves,
    and the interpreted EKF converts twice per evaluation.
    """
    rows, cols = np.triu_indices(m)
    rows.setflags(write=False)
    cols.setflags(write=False)
    return rows, cols


def covariance_states(P: Any) -> np.ndarray:
    """The EKF states of a symmetric covariance: its upper triangle, row by row.

    Parameters
    ----------
    P : array_like, shape (..., m, m)
        Covariance matrices (only the upper triangles are read).

    Returns
    -------
    ndarray, shape (..., m (m + 1) / 2)
        ``P[..., i, j]`` for ``i <= j``, in the order of the states
        ``P[i,j]`` of :func:`ekf`.
    """
    arr = as_float_array(P, "P", finite=False)
    if arr.ndim < 2 or arr.shape[-1] != arr.shape[-2]:
        raise ValueError(f"P must have shape (..., m, m), got shape {arr.shape}")
    rows, cols = _upper_triangle(arr.shape[-1])
    return arr[..., rows, cols]


def covariance_matrix(states: Any, m: int) -> np.ndarray:
    """The symmetric covariance ``P`` from its EKF states (:func:`covariance_states`).

    Parameters
    ----------
    states : array_like, shape (..., m (m + 1) / 2)
        Upper triangle of ``P`` row by row, e.g. ``resp.states[k:k + s].T``
        for the ``P[i,j]`` states of an EKF in a simulation.
    m : int
        Size of the state estimate (``4n``).

    Returns
    -------
    ndarray, shape (..., m, m)
    """
    arr = as_float_array(states, "states", finite=False)
    m = as_int(m, "m", minimum=1)
    size = m * (m + 1) // 2
    if arr.ndim < 1 or arr.shape[-1] != size:
        raise ValueError(
            f"states must have {size} entries along the last axis for m = {m}, "
            f"got shape {arr.shape}"
        )
    rows, cols = _upper_triangle(m)
    P = np.empty(arr.shape[:-1] + (m, m))
    P[..., rows, cols] = arr
    P[..., cols, rows] = arr
    return P


def ekf_signal_labels(n: int, state: State = "new", sensors: str = "motor",
                      disturbance: bool = False) -> dict[str, list[str]]:
    """Signal names of an EKF block for an ``n``-link robot.

    Parameters
    ----------
    n : int
        Number of links.
    state : {"conventional", "new"}
        State choice (38) or (45).
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (:mod:`fjctl.sensors`).
    disturbance : bool
        With the disturbance state.

    Returns
    -------
    dict
        ``"inputs"``: ``theta_m[i], dtheta_m[i]``, then ``tau_J_m[i]``
        (``"motor+torque"``) or ``q_m[i]`` (``"motor+link"``), then
        ``u[i]``; ``"states"``: ``xhat[i]`` (``m = 4n``, ``5n`` with the
        disturbance state) then ``P[i,j]`` for ``i <= j`` (the upper
        triangle row by row, ``m (m + 1) / 2``); ``"outputs"``: ``q_hat[i],
        dq_hat[i], theta_hat[i], dtheta_hat[i]`` (conventional) or
        ``Z_hat[i], dZ_hat[i], theta_hat[i], dtheta_hat[i], q_hat[i],
        dq_hat[i]`` (new), then ``d_hat[i]`` with the disturbance state.
    """
    check_options(state, "exact")
    n = as_int(n, "n", minimum=1)
    disturbance = check_disturbance(disturbance)
    m = 5 * n if disturbance else 4 * n
    states = EKF_CONTRACT.state_labels({"m": m})
    inputs = measurement_labels(n, sensors)[0] + indexed("u", n)
    motors = indexed("theta_hat", n) + indexed("dtheta_hat", n)
    links = indexed("q_hat", n) + indexed("dq_hat", n)
    if state == "conventional":
        outputs = links + motors
    else:
        outputs = indexed("Z_hat", n) + indexed("dZ_hat", n) + motors + links
    if disturbance:
        outputs += indexed("d_hat", n)
    return {"inputs": inputs, "states": states, "outputs": outputs}


def physical_covariances(
    robot: FlexibleJointRobot,
    state: State = "new",
    *,
    link_acceleration_var: float = 1.0,
    motor_acceleration_var: float = 100.0,
    position_var: float = 1.0e-6,
    encoder_position_var: float = 1.0e-6,
    encoder_velocity_var: float = 1.0e-4,
) -> dict[str, np.ndarray]:
    """Noise covariances with physical units, the same filter in either state.

    The paper's ``Q = R = P0 = I`` (Section 7.2) mean different things in
    the two state vectors (angles in (38), newton-metres in (45)) and tell
    the filter that the motor encoders have 1 rad of noise.  These
    covariances model process noise as acceleration noise on links and
    motors (plus a small position term), measurement noise as encoder
    noise, and are defined in the conventional coordinates (38); for the new
    state (45) they are carried through the linear map ``T`` of (3)
    (``Q_new = T Q T^T``, ``P0_new = T P0 T^T``), so the exact EKFs in the
    two coordinates are the same filter.

    Parameters
    ----------
    robot : FlexibleJointRobot
    state : {"conventional", "new"}
    link_acceleration_var, motor_acceleration_var : float
        Variances of the process noise on ``ddq`` and ``ddtheta`` ((rad/s^2)^2).
    position_var : float
        Variance of the process noise on ``q`` and ``theta`` (rad^2).
    encoder_position_var, encoder_velocity_var : float
        Measurement-noise variances of ``theta`` (rad^2) and ``dtheta``
        ((rad/s)^2).  Uniform noise of amplitude 0.001 rad has variance
        3.3e-7 rad^2.

    Returns
    -------
    dict
        ``{"Q": (4n, 4n), "R": (2n, 2n), "P0": (4n, 4n)}``, for :func:`ekf`.

    Notes
    -----
    A diagonal ``Q`` in (38): it has no correlation between link and motor
    accelerations.  :func:`covariances`, the filters' default, derives a
    correlated one from stated parameter errors.  This function's
    ``motor_acceleration_var = 100`` is too small for errors of ``K`` and
    ``J``: as ``Q Ts`` in the sampled SMC+RBF+EKF loop at 0.1 ms, six of
    the eight single and corner cases of +-30 % on ``K`` and ``J`` diverge
    within 0.5 s (with ``1e4`` none does).
    """
    check_robot(robot)
    check_options(state, "exact")
    n = robot.n
    pos = as_float(position_var, "position_var", positive=True)
    link = as_float(link_acceleration_var, "link_acceleration_var", positive=True)
    motor = as_float(motor_acceleration_var, "motor_acceleration_var", positive=True)
    enc_p = as_float(encoder_position_var, "encoder_position_var", positive=True)
    enc_v = as_float(encoder_velocity_var, "encoder_velocity_var", positive=True)
    Q = np.diag(np.repeat([pos, link, pos, motor], n))
    R = np.diag(np.repeat([enc_p, enc_v], n))
    P0 = np.eye(4 * n)
    if state == "new":
        K, I_n, O_n = np.diag(robot.K), np.eye(n), np.zeros((n, n))
        T = np.block(
            [[K, O_n, -K, O_n], [O_n, K, O_n, -K], [O_n, O_n, I_n, O_n], [O_n, O_n, O_n, I_n]]
        )
        Q, P0 = T @ Q @ T.T, T @ P0 @ T.T
    return {"Q": Q, "R": R, "P0": P0}


# -- covariances from the physics ------------------------------------------------------
#
# Every default number of :func:`covariances` is one of these constants; each
# comment says where the number comes from.

#: Relative error of the link inertia ``M``: the 20 % model uncertainty of
#: the paper's Section 7 (``Delta M = 0.2 M``).
LINK_INERTIA_ERROR = 0.2
#: Relative error of the Coriolis and centrifugal torques ``C dq`` (and, in
#: :data:`GRAVITY_ERROR`, of the gravity torques ``G``): the same 20 % of
#: Section 7 (``Delta C = 0.2 C``, ``Delta G = 0.2 G``).  A link's mass
#: error changes ``M``, ``C`` and ``G`` together.  Along trajectory (74) the
#: paper's arm has gravity and Coriolis torques small against its inertial
#: ones (:func:`typical_magnitudes`), so these terms matter on arms that
#: hold their links against gravity, as the Panda does.
CORIOLIS_ERROR = 0.2
#: Relative error of the gravity torques ``G``: the 20 % of Section 7
#: (``Delta G = 0.2 G``), as :data:`CORIOLIS_ERROR`.
GRAVITY_ERROR = 0.2
#: Relative error of the motor inertia ``J``: the +-30 % over which the
#: robustness study draws the plant's ``J`` (``fjctl/studies/specs/robustness.toml``).
MOTOR_INERTIA_ERROR = 0.3
#: Relative error of the joint stiffness ``K``: the +-30 % over which that
#: study draws the plant's ``K``.
STIFFNESS_ERROR = 0.3
#: Standard deviation (N m) of the unmodelled torque on each motor (actuator
#: torque error): the motor-side disturbance ``d2 = 5`` N m of Section 7,
#: a torque the filter's model does not have.
MOTOR_TORQUE_NOISE = 5.0
#: Standard deviation (N m) of the unmodelled torque on each link: the
#: link-side disturbance ``d1 = 15`` N m of Section 7.
LINK_TORQUE_NOISE = 15.0
#: Correlation time (s) of the unmodelled torques: the Section 7 disturbances
#: are steps held for 1 s (window 5.5-6.5 s), not noise that follows the motion.
TORQUE_CORRELATION_TIME = 1.0
#: Amplitude (rad) of the uniform noise on the measured motor positions in
#: Section 7.2; its standard deviation is ``amplitude / sqrt(3)`` (the
#: quantisation error of an encoder of resolution ``2 amplitude``).
SENSOR_NOISE_AMPLITUDE = 1.0e-3
#: Time (s) between independent readings of the sensor: the 1 kHz of the
#: noise of the continuous Section 7 runs (:func:`fjctl.signals.measurement_noise`).
#: A continuous-time filter's ``R`` is a density, the variance of one reading
#: times this period; an encoder's velocity is differenced over it.
SENSOR_PERIOD = 1.0e-3
#: Standard deviation (rad/s) of the measured motor velocities: a velocity
#: differenced from two readings of the Section 7.2 sensor one
#: :data:`SENSOR_PERIOD` apart, ``sqrt(2) (amplitude / sqrt(3)) / period``
#: (0.82 rad/s).  Section 7 adds no noise to the velocities; an encoder
#: measures positions only.
SENSOR_VELOCITY_STD = float(np.sqrt(2.0 / 3.0) * SENSOR_NOISE_AMPLITUDE / SENSOR_PERIOD)
#: Floor of the process noise on every state of (38) (rad^2/s on positions,
#: (rad/s)^2/s on velocities): the model's errors enter the accelerations
#: only, which leaves the position rows of ``Q`` empty; ``1e-6`` rad^2/s
#: (a drift of 1 mrad in 1 s, the size of the Section 7 sensor noise) makes
#: ``Q`` positive definite and is negligible against every physical term.
STATE_NOISE_FLOOR = 1.0e-6
#: Amplitude (N m) of the uniform noise of a joint-torque sensor (the
#: ``"motor+torque"`` measurement model of :mod:`fjctl.sensors`), its
#: standard deviation ``amplitude / sqrt(3)`` (0.058 N m).  A stated
#: assumption, not a data sheet's number: 0.05 % of the 214 N m peak spring
#: torque of joint 1 along trajectory (74) (:func:`typical_magnitudes`), the
#: size of the reading of a strain-gauge joint-torque sensor whose full scale
#: is that peak, and a tenth of the 1 N m the Section 7.2 encoder's 1 mrad
#: amounts to through ``K = 1e4`` N m/rad.
TORQUE_SENSOR_NOISE_AMPLITUDE = 0.1
#: Standard deviation (N m) of one joint-torque reading:
#: ``TORQUE_SENSOR_NOISE_AMPLITUDE / sqrt(3)``, the default ``torque_sensor``
#: of :func:`covariances`.
TORQUE_SENSOR_STD = float(TORQUE_SENSOR_NOISE_AMPLITUDE / np.sqrt(3.0))
#: Density ((N m)^2/s) of the random walk of the disturbance state
#: (:mod:`fjctl.sensors`), ``dd/dt = w``: ``LINK_TORQUE_NOISE^2 /
#: TORQUE_CORRELATION_TIME`` (225), a walk whose standard deviation grows by
#: the size of the Section 7 link disturbance (15 N m) in its correlation
#: time (1 s).  The default ``disturbance_rate`` of :func:`covariances`.
DISTURBANCE_RATE_DENSITY = LINK_TORQUE_NOISE ** 2 / TORQUE_CORRELATION_TIME
#: Window (s) over which :func:`typical_magnitudes` scans the trajectory:
#: two and a half periods of trajectory (74) (period 0.4 s).
TYPICAL_WINDOW = 1.0
#: Samples of that window (2.5 ms apart: 160 per period of (74), so the
#: finite differences of the spring torque are accurate to about 1e-4).
TYPICAL_SAMPLES = 401

#: The covariance presets of :func:`ekf` and :func:`fjctl.digital.ekf.discrete_ekf`:
#: ``"physical"`` (:func:`covariances` with its defaults; the default) and
#: ``"paper"`` (``Q = R = P0 = I`` as printed in Section 7.2, per sample for
#: the discrete filter; what the reproduction uses).
COVARIANCE_PRESETS = ("physical", "paper")

#: The name of the paper's preset, ``covariances=PAPER_COVARIANCES``.
PAPER_COVARIANCES = "paper"


def _default_trajectory(n: int) -> Any:
    """Trajectory (74) for two joints, else its amplitude and frequency on every joint."""
    from .reference import paper_trajectory_74, sinusoid

    if n == 2:
        return paper_trajectory_74()
    return sinusoid(np.full(n, 1.0 / (5.0 * np.pi)), omega=5.0 * np.pi)


def typical_magnitudes(robot: FlexibleJointRobot, trajectory: Any = None) -> dict[str, Any]:
    """Peak magnitudes of the motion along a trajectory, per joint, for :func:`covariances`.

    The arm is taken on the rigid slow manifold of the trajectory: the
    links follow ``q_d``, the spring torque is the link-side inverse
    dynamics ``tau_s = K (theta - q) = M(q_d) ddq_d + C(q_d, dq_d) dq_d +
    G(q_d)`` and the motors follow ``theta = q_d + K^{-1} tau_s``, so
    ``ddtheta = ddq_d + K^{-1} d^2 tau_s / dt^2``.  Each magnitude is the
    peak over ``[0, TYPICAL_WINDOW]`` (:data:`TYPICAL_SAMPLES` samples; the
    time derivatives of ``tau_s`` by second-order finite differences).

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot (its ``M``, ``C``, ``G``, ``K``).
    trajectory : fjctl.reference.Trajectory, optional
        The motion; default trajectory (74) for a two-link arm, and for
        ``n`` links a sinusoid of (74)'s amplitude ``1 / (5 pi)`` rad and
        frequency ``5 pi`` rad/s on every joint.

    Returns
    -------
    dict
        Arrays of shape ``(n,)``: ``"position"`` (rad), ``"velocity"``
        (rad/s), ``"link_acceleration"`` and ``"motor_acceleration"``
        (rad/s^2), ``"spring_torque"`` (N m), ``"spring_torque_rate"``
        (N m/s), ``"gravity_torque"`` and ``"coriolis_torque"`` (N m: ``G(q_d)``
        and ``C(q_d, dq_d) dq_d``), ``"correlation_time"`` (s: peak ``|tau_s|`` over peak
        ``|dtau_s/dt|``, the time in which the spring torque changes by its
        own size, ``1 / omega`` for a sinusoid, at most the window), and
        ``"configuration"``, the mean ``q_d`` over the window (where
        :func:`covariances` evaluates ``M``).

    Raises
    ------
    TypeError
        For a robot that is not a :class:`FlexibleJointRobot` or a
        trajectory that is not a :class:`fjctl.reference.Trajectory`.
    ValueError
        For a trajectory with another number of joints than the robot.

    Examples
    --------
    >>> import fjctl
    >>> from fjctl.ekf import typical_magnitudes
    >>> mag = typical_magnitudes(fjctl.models.paper_two_link())
    >>> [round(float(v)) for v in mag["spring_torque"]]
    [214, 52]
    """
    from .reference import Trajectory

    check_robot(robot)
    n = robot.n
    traj = _default_trajectory(n) if trajectory is None else trajectory
    if not isinstance(traj, Trajectory):
        raise TypeError(f"trajectory must be a fjctl.reference.Trajectory, "
                        f"got {type(traj).__name__}")
    if traj.n != n:
        raise ValueError(f"trajectory must have {n} joints for the {n}-link robot, "
                         f"got {traj.n}")
    t = np.linspace(0.0, TYPICAL_WINDOW, TYPICAL_SAMPLES)
    qd, dqd, ddqd = traj.evaluate_many(t)
    tau = np.empty_like(qd)
    gravity = np.empty_like(qd)
    coriolis = np.empty_like(qd)
    for k in range(t.size):
        q, dq = qd[:, k], dqd[:, k]
        gravity[:, k] = robot.G(q)
        coriolis[:, k] = robot.C(q, dq) @ dq
        tau[:, k] = robot.M(q) @ ddqd[:, k] + coriolis[:, k] + gravity[:, k]
    h = t[1] - t[0]
    dtau = np.gradient(tau, h, axis=1, edge_order=2)
    ddtau = np.gradient(dtau, h, axis=1, edge_order=2)
    ddtheta = ddqd + ddtau / robot.K[:, None]

    def peak(a: np.ndarray) -> np.ndarray:
        return np.max(np.abs(a), axis=1)

    tau_peak, rate_peak = peak(tau), peak(dtau)
    # the time over which the spring torque changes by its own size (1 / omega
    # for a sinusoid), at most the window
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(rate_peak > 0.0, tau_peak / rate_peak, TYPICAL_WINDOW)
    return {
        "position": peak(qd), "velocity": peak(dqd), "link_acceleration": peak(ddqd),
        "motor_acceleration": peak(ddtheta), "spring_torque": tau_peak,
        "spring_torque_rate": rate_peak, "gravity_torque": peak(gravity),
        "coriolis_torque": peak(coriolis),
        "correlation_time": np.minimum(np.nan_to_num(ratio, nan=TYPICAL_WINDOW), TYPICAL_WINDOW),
        "configuration": np.mean(qd, axis=1),
    }


def _error_pair(value: Any, name: str, keys: tuple[str, str],
                defaults: tuple[float, float]) -> tuple[float, float]:
    """A non-negative float for both ``keys``, or a mapping with some of them."""
    if isinstance(value, Mapping):
        unknown = sorted(set(value) - set(keys), key=str)
        if unknown:
            raise ValueError(f"{name} must have keys among {list(keys)}, got {unknown}")
        return tuple(  # type: ignore[return-value]
            as_float(value.get(k, d), f"{name}[{k!r}]", nonnegative=True)
            for k, d in zip(keys, defaults, strict=True)
        )
    v = as_float(value, name, nonnegative=True)
    return v, v


_SENSOR_KEYS = ("position_std", "resolution", "velocity_std", "period")


def _sensor_variances(sensor: Any) -> tuple[float, float, float]:
    """``(position variance, velocity variance, period)`` of one reading of ``sensor``."""
    if sensor is None:
        sensor = {"position_std": SENSOR_NOISE_AMPLITUDE / np.sqrt(3.0),
                  "velocity_std": SENSOR_VELOCITY_STD}
    elif not isinstance(sensor, Mapping):
        if isinstance(sensor, (str, bytes, bool, np.bool_)) \
                or not isinstance(sensor, (int, float, np.number)):
            raise TypeError(f"sensor must be None, an encoder resolution (rad) or a mapping "
                            f"with keys among {list(_SENSOR_KEYS)}, got "
                            f"{type(sensor).__name__} {sensor!r}")
        sensor = {"resolution": sensor}
    unknown = sorted(set(sensor) - set(_SENSOR_KEYS), key=str)
    if unknown:
        raise ValueError(f"sensor must have keys among {list(_SENSOR_KEYS)}, got {unknown}")
    if ("position_std" in sensor) == ("resolution" in sensor):
        raise ValueError("sensor must give exactly one of 'position_std' (rad) and "
                         f"'resolution' (rad), got keys {sorted(sensor, key=str)}")
    period = (as_period(sensor["period"], "sensor['period']") if "period" in sensor
              else SENSOR_PERIOD)
    if "resolution" in sensor:
        step = as_float(sensor["resolution"], "sensor['resolution']", positive=True)
        position_var = step * step / 12.0
    else:
        position_var = as_float(sensor["position_std"], "sensor['position_std']",
                                positive=True) ** 2
    if "velocity_std" in sensor:
        velocity_var = as_float(sensor["velocity_std"], "sensor['velocity_std']",
                                positive=True) ** 2
    else:
        # differenced from two readings one period apart
        velocity_var = 2.0 * position_var / (period * period)
    return position_var, velocity_var, period


def new_state_map(robot: FlexibleJointRobot) -> np.ndarray:
    """The matrix ``T`` of (3) that maps the conventional state (38) to the new one (45).

    ``[Z, dZ, theta, dtheta] = T [q, dq, theta, dtheta]`` with ``Z = K (q -
    theta)``; a covariance maps as ``T P T^T``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        Gives ``K``.

    Returns
    -------
    ndarray, shape (4n, 4n)
    """
    check_robot(robot)
    n = robot.n
    K, I_n, O_n = np.diag(robot.K), np.eye(n), np.zeros((n, n))
    return np.block(
        [[K, O_n, -K, O_n], [O_n, K, O_n, -K], [O_n, O_n, I_n, O_n], [O_n, O_n, O_n, I_n]]
    )


def _van_loan(A: np.ndarray, Qc: np.ndarray, ts: float) -> np.ndarray:
    """``int_0^ts expm(A s) Qc expm(A s)^T ds`` by Van Loan's block exponential (1978)."""
    from scipy.linalg import expm

    m = A.shape[0]
    block = np.zeros((2 * m, 2 * m))
    block[:m, :m] = -A
    block[:m, m:] = Qc
    block[m:, m:] = A.T
    E = expm(block * ts)
    Qd = E[m:, m:].T @ E[:m, m:]
    return 0.5 * (Qd + Qd.T)


def covariances(
    robot: FlexibleJointRobot,
    state: State = "new",
    *,
    ts: float | None = None,
    inertia_error: Any = None,
    stiffness_error: float = STIFFNESS_ERROR,
    coriolis_error: float = CORIOLIS_ERROR,
    gravity_error: float = GRAVITY_ERROR,
    torque_noise: Any = None,
    sensor: Any = None,
    trajectory: Any = None,
    correlation_time: Any = None,
    floor: float = STATE_NOISE_FLOOR,
    sensors: str = "motor",
    torque_sensor: float = TORQUE_SENSOR_STD,
    disturbance: bool = False,
    disturbance_rate: float = DISTURBANCE_RATE_DENSITY,
) -> dict[str, np.ndarray]:
    r"""``Q``, ``R`` and ``P0`` of an EKF from a stated model uncertainty and sensor.

    The default covariances of :func:`ekf` and
    :func:`fjctl.digital.ekf.discrete_ekf` (``covariances="physical"``).
    The process noise is what the filter's nominal model gets wrong: a set
    of independent error sources with standard deviations ``s_k`` and a
    matrix ``G`` whose column ``k`` maps source ``k`` to the derivative of
    the conventional state (38), so that ``Q = G Sigma G^T + floor I``
    (correlated by construction):

    * a relative error ``e_K`` of the stiffness of joint ``i`` makes the
      spring torque ``K (theta - q)`` wrong by ``e_K |tau_s,i|``; that
      torque drives the links through ``M^{-1}`` and the motor through
      ``-J_i^{-1}``: column ``[0; M^{-1} e_i; 0; -e_i / J_i]``, the negative
      correlation of link and motor accelerations (and of the spring-force
      rate ``ddZ = K (ddq - ddtheta)`` with ``ddtheta``) that a diagonal
      ``Q`` lacks;
    * relative errors ``e_M`` of the link inertia and ``e_J`` of the motor
      inertia scale the accelerations themselves: ``e_M |ddq_i|`` on the
      link and ``e_J |ddtheta_i|`` on the motor acceleration;
    * relative errors ``e_C`` of ``C dq`` and ``e_G`` of ``G`` make the
      link torques wrong by ``e_C |(C dq)_i|`` and ``e_G |G_i|``, through
      ``M^{-1}``;
    * unmodelled torques (``torque_noise``: the actuator's torque error on
      each motor, an external torque on each link) act through ``1 / J_i``
      and ``M^{-1}``.

    The magnitudes ``|tau_s|``, ``|ddq|``, ``|ddtheta|`` are the peaks
    along ``trajectory`` (:func:`typical_magnitudes`); ``M`` is taken at
    its mean configuration.  The errors are not white: they follow the
    motion.  Each is taken as a first-order Gauss-Markov process with the
    correlation time ``tau_c`` of the motion (peak ``|tau_s|`` over peak
    ``|dtau_s/dt|``, ``1 / omega = 0.064`` s for (74)), whose white-noise
    equivalent, the density the filter takes, is ``2 s_k^2 tau_c``:
    ``Sigma = diag(2 s_k^2 tau_c)``.

    ``R`` is the variance of one reading of ``sensor`` (times its period
    for the continuous filter, whose ``R`` is a density).  ``P0`` is the
    uncertainty of a start within the trajectory's range: per joint a
    common error of link and motor positions (peak ``|q_d|``) and
    velocities (peak ``|dq_d|``), an error of the spring deflection
    ``theta - q`` (peak ``|tau_s| / K``) and of its rate (peak
    ``|dtau_s/dt| / K``), plus one reading's variance on every position
    and velocity.  For ``state="new"`` ``Q`` and ``P0`` are carried through
    the map ``T`` of (3) (:func:`new_state_map`): ``Q_new = T Q_conv T^T``
    exactly, so the exact EKFs in the two coordinates are the same filter
    (``R`` is in the motor coordinates of both).

    Parameters
    ----------
    robot : FlexibleJointRobot
        The filter's nominal robot.
    state : {"new", "conventional"}
        The filter's coordinates, (45) or (38).
    ts : float, optional
        None (default): the continuous-time filter (43)-(44), ``Q`` and
        ``R`` densities.  A sampling period ``Ts > 0`` (s): the per-sample
        covariances of the discrete filter, ``Q_d = int_0^Ts Phi(s) Q
        Phi(s)^T ds`` (Van Loan's block exponential; ``Phi`` the transition
        matrix of the nominal model linearised at rest at the trajectory's
        mean configuration) and ``R_d`` the variance of one reading.
    inertia_error : float or mapping, optional
        Relative errors (non-negative) of the link inertia ``M`` and of the
        motor inertia ``J``: one float for both, or a mapping with keys
        ``"link"`` and/or ``"motor"`` (a missing key keeps its default).
        Default ``{"link": LINK_INERTIA_ERROR, "motor":
        MOTOR_INERTIA_ERROR}`` (0.2, 0.3).
    stiffness_error : float
        Relative error of the joint stiffness ``K``, non-negative; default
        :data:`STIFFNESS_ERROR` (0.3).
    coriolis_error, gravity_error : float
        Relative errors of ``C dq`` and ``G``, non-negative; default
        :data:`CORIOLIS_ERROR` and :data:`GRAVITY_ERROR` (0.2).
    torque_noise : float or mapping, optional
        Standard deviations (N m, non-negative) of the unmodelled torques on
        each motor and on each link: one float for both, or a mapping with
        keys ``"motor"`` and/or ``"link"``.  Default ``{"motor":
        MOTOR_TORQUE_NOISE, "link": LINK_TORQUE_NOISE}`` (5, 15 N m).
    sensor : float or mapping, optional
        The motor measurements ``[theta, dtheta]`` (41), alike on every
        joint.  A float is an encoder resolution ``q`` (rad): position
        variance ``q^2 / 12`` (the quantisation error) and a velocity
        differenced from two readings one period apart, variance ``2 (q^2
        / 12) / period^2``.  A mapping has exactly one of
        ``"position_std"`` (rad) and ``"resolution"`` (rad), and optionally
        ``"velocity_std"`` (rad/s; default: differenced as above) and
        ``"period"`` (s, the time between independent readings; default
        :data:`SENSOR_PERIOD`, 1 ms).  Default: the Section 7.2 sensor,
        ``{"position_std": SENSOR_NOISE_AMPLITUDE / sqrt(3),
        "velocity_std": SENSOR_VELOCITY_STD}`` (uniform noise of amplitude
        1 mrad, its velocity differenced over 1 ms: 0.82 rad/s).
    trajectory : fjctl.reference.Trajectory, optional
        The motion the magnitudes come from (:func:`typical_magnitudes`);
        default trajectory (74).
    correlation_time : float, optional
        ``tau_c`` (s), positive, in place of the trajectory's.
    floor : float
        Density added on every state of (38) (:data:`STATE_NOISE_FLOOR`),
        non-negative.  With ``floor = 0`` ``Q`` has empty position rows,
        and the filters refuse it as not positive definite.
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (:mod:`fjctl.sensors`).  ``"motor+link"``:
        the link encoders are taken as the motor encoders (``sensor``'s
        position variance); ``"motor+torque"``: ``R`` gets the variance
        ``torque_sensor^2`` of the joint-torque readings.
    torque_sensor : float
        Standard deviation (N m, positive) of one joint-torque reading;
        default :data:`TORQUE_SENSOR_STD` (uniform noise of amplitude
        :data:`TORQUE_SENSOR_NOISE_AMPLITUDE`, 0.1 N m).
    disturbance : bool
        With the disturbance state (:mod:`fjctl.sensors`): ``Q`` and ``P0``
        get ``n`` more rows, the random walk's density
        ``disturbance_rate`` and the prior variance
        ``LINK_TORQUE_NOISE^2``; the unmodelled link torque, now a state,
        leaves ``Q``'s sources.
    disturbance_rate : float
        Density ``q_d`` ((N m)^2/s, positive) of the random walk ``dd/dt =
        w``; default :data:`DISTURBANCE_RATE_DENSITY` (225).  Per sample
        (``ts``) it enters the Van Loan integral with the rest.

    Returns
    -------
    dict
        ``{"Q": (m, m), "R": (ny, ny), "P0": (m, m)}`` with ``m = 4n``
        (``5n`` with the disturbance state) and ``ny = 2n`` (``3n`` with an
        extra sensor), exactly symmetric, in the coordinates of ``state``:
        for ``ekf(robot, state, **cov)``, with ``dt=ts`` when ``ts`` is
        given.

    Raises
    ------
    TypeError
        For a robot that is not a :class:`FlexibleJointRobot`, or an
        argument of the wrong kind (each named).
    ValueError
        For an unknown ``state``, a ``ts`` or ``correlation_time`` that is
        not positive and finite, a negative error, noise or floor, an
        unknown key of a mapping, or a ``sensor`` without exactly one
        position entry (each named).

    Notes
    -----
    The discrete ``Q_d`` is the integral rather than ``Q Ts``: both agree to
    first order in ``Ts``, but the acceleration errors reach the positions
    within a period, and only the integral has the position variances
    (``Ts^3 / 3`` times an acceleration density) and position-velocity
    covariances (``Ts^2 / 2``) that follow, and the mixing of link and
    motor by the spring over the period (``sqrt(K / J) Ts = 0.03`` at
    0.1 ms, 0.3 at 1 ms).

    Examples
    --------
    >>> import numpy as np, fjctl
    >>> from fjctl.ekf import covariances
    >>> robot = fjctl.models.paper_two_link()
    >>> cov = covariances(robot, "conventional")
    >>> cov["Q"].shape, cov["R"].shape, cov["P0"].shape
    ((8, 8), (4, 4), (8, 8))
    >>> bool(cov["Q"][2, 6] < 0)  # link and motor accelerations anti-correlated
    True
    >>> per_sample = covariances(robot, "new", ts=1e-4)
    >>> est = fjctl.ekf(robot, "new", dt=1e-4, **per_sample)
    """
    check_robot(robot)
    check_options(state, "exact")
    period = None if ts is None else as_period(ts, "ts")
    if inertia_error is None:
        inertia_error = {"link": LINK_INERTIA_ERROR, "motor": MOTOR_INERTIA_ERROR}
    e_link, e_motor = _error_pair(inertia_error, "inertia_error", ("link", "motor"),
                                  (LINK_INERTIA_ERROR, MOTOR_INERTIA_ERROR))
    e_K = as_float(stiffness_error, "stiffness_error", nonnegative=True)
    e_C = as_float(coriolis_error, "coriolis_error", nonnegative=True)
    e_G = as_float(gravity_error, "gravity_error", nonnegative=True)
    if torque_noise is None:
        torque_noise = {"motor": MOTOR_TORQUE_NOISE, "link": LINK_TORQUE_NOISE}
    s_motor, s_link = _error_pair(torque_noise, "torque_noise", ("motor", "link"),
                                  (MOTOR_TORQUE_NOISE, LINK_TORQUE_NOISE))
    floor_v = as_float(floor, "floor", nonnegative=True)
    sensors = check_sensors(sensors)
    disturbance = check_disturbance(disturbance)
    torque_var = as_float(torque_sensor, "torque_sensor", positive=True) ** 2
    walk = as_float(disturbance_rate, "disturbance_rate", positive=True)
    position_var, velocity_var, sensor_period = _sensor_variances(sensor)
    mag = typical_magnitudes(robot, trajectory)
    n = robot.n
    if correlation_time is None:
        correlation_time = {}
    elif not isinstance(correlation_time, Mapping):
        correlation_time = {"model": correlation_time, "torque": correlation_time}
    unknown = sorted(set(correlation_time) - {"model", "torque"}, key=str)
    if unknown:
        raise ValueError(f"correlation_time must have keys among ['model', 'torque'], "
                         f"got {unknown}")
    tau_model = (mag["correlation_time"] if "model" not in correlation_time else np.full(
        n, as_float(correlation_time["model"], "correlation_time['model']", positive=True)))
    tau_torque = as_float(correlation_time.get("torque", TORQUE_CORRELATION_TIME),
                          "correlation_time['torque']", positive=True)

    m = 4 * n
    q_mid = mag["configuration"]
    Minv = np.linalg.inv(robot.M(q_mid))
    Jinv = 1.0 / robot.J
    # G: one column per independent source (and its joint), into dx/dt of (38).
    columns: list[np.ndarray] = []
    densities: list[float] = []

    def source(i: int, link: np.ndarray | None, motor: float, std: float, tau: float) -> None:
        g = np.zeros(m)
        if link is not None:
            g[n : 2 * n] = link
        g[3 * n + i] = motor
        columns.append(g)
        # a Gauss-Markov source of correlation time tau: density 2 s^2 tau
        densities.append(2.0 * std * std * tau)

    for i in range(n):
        # stiffness: the spring torque of joint i wrong by e_K |tau_s,i|,
        # on the link through M^-1 and, with the opposite sign, on the motor
        source(i, Minv[:, i], -Jinv[i], e_K * mag["spring_torque"][i], tau_model[i])
        # link inertia: the link acceleration wrong by e_M |ddq_i|
        source(i, np.eye(n)[i], 0.0, e_link * mag["link_acceleration"][i], tau_model[i])
        # C dq and G: the link torques wrong by e_C |(C dq)_i| and e_G |G_i|;
        # they follow the motion as the spring torque does
        source(i, Minv[:, i], 0.0, e_C * mag["coriolis_torque"][i], tau_model[i])
        source(i, Minv[:, i], 0.0, e_G * mag["gravity_torque"][i], tau_model[i])
        # motor inertia: the motor acceleration wrong by e_J |ddtheta_i|
        source(i, None, 1.0, e_motor * mag["motor_acceleration"][i], tau_model[i])
        # actuator torque error on motor i, through 1 / J_i
        source(i, None, Jinv[i], s_motor, tau_torque)
        # unmodelled torque on link i, through M^-1 (a state of its own with
        # the disturbance state)
        if not disturbance:
            source(i, Minv[:, i], 0.0, s_link, tau_torque)
    G = np.column_stack(columns)
    Q = G @ np.diag(densities) @ G.T + floor_v * np.eye(m)

    # P0: common position and velocity errors of link and motor, errors of
    # the spring deflection theta - q and of its rate, and (no state known
    # better than one reading) the reading's variances on every state.
    I_n, O_n = np.eye(n), np.zeros((n, n))
    G0 = np.block([[I_n, O_n, O_n, O_n], [O_n, I_n, O_n, O_n],
                   [I_n, O_n, I_n, O_n], [O_n, I_n, O_n, I_n]])
    s0 = np.concatenate([mag["position"], mag["velocity"],
                         mag["spring_torque"] / robot.K, mag["spring_torque_rate"] / robot.K])
    P0 = G0 @ np.diag(np.square(s0)) @ G0.T + np.diag(
        np.repeat([position_var, velocity_var, position_var, velocity_var], n))

    readings = [position_var, velocity_var]
    if sensors == "motor+torque":
        readings.append(torque_var)
    elif sensors == "motor+link":
        readings.append(position_var)  # a link encoder like the motor's
    R = np.diag(np.repeat(readings, n))
    if disturbance:
        # the random walk dd/dt = w of density q_d, and d(0) of the size of
        # the Section 7 link disturbance
        Q = np.block([[Q, np.zeros((m, n))], [np.zeros((n, m)), walk * np.eye(n)]])
        P0 = np.block([[P0, np.zeros((m, n))],
                       [np.zeros((n, m)), LINK_TORQUE_NOISE ** 2 * np.eye(n)]])
    if period is None:
        R = R * sensor_period  # a density: the variance of one reading times its period
    else:
        g_mid = robot.G(q_mid)
        x_rest = np.concatenate([q_mid, np.zeros(n), q_mid + g_mid / robot.K, np.zeros(n)])
        A = robot.jacobian(x_rest, g_mid, "conventional")
        if disturbance:
            # d drives the links through M^-1 (the column of d in (1))
            A = np.block([[A, np.zeros((m, n))], [np.zeros((n, m + n))]])
            A[n : 2 * n, m:] = Minv
        Q = _van_loan(A, 0.5 * (Q + Q.T), period)
    if state == "new":
        T = new_state_map(robot)
        if disturbance:
            T = np.block([[T, np.zeros((m, n))], [np.zeros((n, m)), np.eye(n)]])
        Q, P0 = T @ Q @ T.T, T @ P0 @ T.T
    return {"Q": 0.5 * (Q + Q.T), "R": R, "P0": 0.5 * (P0 + P0.T)}


def initial_estimate(
    robot: FlexibleJointRobot, state: State, q: Any, dq: Any, theta: Any, dtheta: Any
) -> np.ndarray:
    """An initial estimate ``xhat(0)`` in the coordinates of ``state``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The filter's (nominal) robot; its ``K`` maps (38) to (45).
    state : {"conventional", "new"}
        Target coordinates.
    q, dq, theta, dtheta : array_like, shape (n,)
        Link and motor positions and velocities.

    Returns
    -------
    ndarray, shape (4n,)
        ``[q, dq, theta, dtheta]`` (38), or ``[Z, dZ, theta, dtheta]`` (45)
        with ``Z = K (q - theta)`` and ``dZ = K (dq - dtheta)`` by (3).
    """
    check_robot(robot)
    check_options(state, "exact")
    n = robot.n
    parts = []
    for name, v in (("q", q), ("dq", dq), ("theta", theta), ("dtheta", dtheta)):
        arr = as_float_array(v, name, finite=False)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite with shape ({n},), got shape {arr.shape}")
        parts.append(arr)
    x = np.concatenate(parts)
    return x if state == "conventional" else robot.conventional_to_new(x)
