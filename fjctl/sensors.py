r"""Measurement models and the disturbance state of the EKFs, and the joint-torque sensor.

The paper's filters measure the motors only, ``y = [theta, dtheta]`` (41).
From those readings a stiffness error and an extra joint torque cannot be
told apart: under an error of ``K`` the link estimate ``q = theta + Z/K``
keeps a bias the innovations never show.  Arms that are actually built
measure more, and the EKFs of :func:`fjctl.ekf.ekf` and
:func:`fjctl.digital.ekf.discrete_ekf` take the measurement model as an
option, ``sensors`` (:data:`SENSORS`):

``"motor"`` (default)
    ``y = [theta, dtheta]``, ``H`` of (41);
``"motor+torque"``
    ``y = [theta, dtheta, tau_J]`` with a joint-torque sensor (as on the
    Franka Panda and the KUKA iiwa) measuring the torque the spring
    transmits to the link, ``tau_J = K (theta - q) = -Z`` by (3);
``"motor+link"``
    ``y = [theta, dtheta, q]`` with link-side encoders.

Every measurement is linear in the state, so ``H = dh/dx`` is exact and
constant for a given ``K``:

============== ========================================= =========================================
row            conventional state (38)                   new state (45)
============== ========================================= =========================================
``theta``      ``[0, 0, I, 0]``                          ``[0, 0, I, 0]``
``dtheta``     ``[0, 0, 0, I]``                          ``[0, 0, 0, I]``
``tau_J``      ``[-K, 0, K, 0]``                         ``[-I, 0, 0, 0]``
``q``          ``[I, 0, 0, 0]``                          ``[K^{-1}, 0, I, 0]``
============== ========================================= =========================================

(:func:`measurement_matrix`; the SymPy derivation
:meth:`fjctl.symbolic.flexible.FlexibleJointModel.measurement_jacobian`
gives the same matrices, which the tests check).

The disturbance state
---------------------
With ``disturbance=True`` the estimate is augmented with ``n`` states
``d``, a torque on the link side of each joint, entering (1) as the
plant's ``d_link`` does, ``M ddq + C dq + G + Z = d``, and modelled as a
random walk, ``dd/dt = w`` with white ``w`` of density ``q_d``
(:data:`fjctl.ekf.DISTURBANCE_RATE_DENSITY`, the ``disturbance_rate``
argument of :func:`fjctl.ekf.covariances`).  The augmented model is

.. math::

    \ddot q = M^{-1}(q)\,(d - C \dot q - G - Z), \qquad \dot d = 0

in place of the link row of (39), and ``ddZ = K (ddq - ddtheta)`` in
(46); its exact Jacobian adds the column ``dddq/dd = M^{-1}`` (``K M^{-1}``
for ``ddZ`` in (45)) and evaluates the partial derivatives of ``M^{-1}``,
``C`` and ``G`` at the disturbed acceleration (:func:`augmented_model`).
The block's estimate is then ``[x, d]`` (``m = 5n``) and its outputs end
with ``d_hat``; the sliding-mode controller can use it as a feed-forward
(``smc_controller(..., disturbance_feedforward=True)``).

The plant side
--------------
A link encoder reads the plant's ``q``.  The torque a joint-torque sensor
reads depends on the *true* stiffness, which the filter's nominal robot does
not know: :func:`joint_torque_sensor` is that sensor as a block, built from
the plant's robot, and :func:`fjctl.closed_loop` adds it to a loop whose
estimator measures ``tau_J``.  The noise of both readings comes from
:func:`fjctl.signals.measurement_noise` (``link_amplitude``,
``torque_amplitude``), as the motor encoders' does.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validate import as_name, as_timebase
from .blocks import KernelBlock, KernelSystem, indexed
from .contract import Contract, Param, block_factory
from .robot import FlexibleJointRobot

__all__ = [
    "SENSORS",
    "TORQUE_SENSOR_CONTRACT",
    "augmented_model",
    "check_disturbance",
    "check_sensors",
    "joint_torque_sensor",
    "measurement_labels",
    "measurement_matrix",
    "measurement_size",
]

#: The measurement models of the EKFs: motor encoders (41), motor encoders
#: and joint-torque sensors, motor and link encoders.
SENSORS = ("motor", "motor+torque", "motor+link")

#: The extra measurement of each model: its input base name on the EKF and
#: the plant-side signal it reads.
_EXTRA = {"motor+torque": ("tau_J_m", "tau_J"), "motor+link": ("q_m", "q")}


def check_sensors(sensors: Any) -> str:
    """``sensors`` if it names a measurement model of :data:`SENSORS`, else ValueError.

    Parameters
    ----------
    sensors : {"motor", "motor+torque", "motor+link"}

    Returns
    -------
    str

    Raises
    ------
    ValueError
        Naming the parameter and the valid values.
    """
    if not isinstance(sensors, str) or sensors not in SENSORS:
        raise ValueError(f"sensors must be one of {list(SENSORS)}, got {sensors!r}")
    return sensors


def check_disturbance(disturbance: Any) -> bool:
    """``disturbance`` as a bool (the augmented state on or off), else ValueError.

    Parameters
    ----------
    disturbance : bool

    Returns
    -------
    bool

    Raises
    ------
    ValueError
        For anything but True or False, naming the parameter.
    """
    if not isinstance(disturbance, (bool, np.bool_)):
        raise ValueError(f"disturbance must be True or False (the augmented random-walk "
                         f"state of a joint torque), got {disturbance!r}")
    return bool(disturbance)


def measurement_size(n: int, sensors: str) -> int:
    """The number of measurements ``ny``: ``2n`` for ``"motor"``, ``3n`` otherwise.

    Parameters
    ----------
    n : int
        Joints.
    sensors : str
        A model of :data:`SENSORS`.

    Returns
    -------
    int
    """
    return 2 * n if check_sensors(sensors) == "motor" else 3 * n


def measurement_labels(n: int, sensors: str) -> tuple[list[str], str | None]:
    """The measurement inputs of an EKF and the plant signal of the extra one.

    Parameters
    ----------
    n : int
        Joints.
    sensors : str
        A model of :data:`SENSORS`.

    Returns
    -------
    labels : list of str
        ``theta_m[i], dtheta_m[i]``, then ``tau_J_m[i]`` or ``q_m[i]``.
    extra : str or None
        The base name of the plant-side signal of the extra measurement
        (``"tau_J"``, ``"q"``), None for ``"motor"``.
    """
    labels = indexed("theta_m", n) + indexed("dtheta_m", n)
    if check_sensors(sensors) == "motor":
        return labels, None
    base, source = _EXTRA[sensors]
    return labels + indexed(base, n), source


def measurement_matrix(k: Any, sensors: str = "motor", state: str = "new",
                       disturbance: bool = False) -> np.ndarray:
    """``H = dh/dx`` of a measurement model, exact (the measurements are linear in ``x``).

    Parameters
    ----------
    k : array_like, shape (n,)
        Diagonal of the filter's stiffness ``K`` (N m/rad).
    sensors : {"motor", "motor+torque", "motor+link"}
        The measurement model (module notes).
    state : {"new", "conventional"}
        The coordinates, (45) or (38).
    disturbance : bool
        Whether the state ends with the ``n`` disturbance states (zero
        columns: no sensor reads ``d``).

    Returns
    -------
    ndarray, shape (ny, m)
        ``ny = 2n`` or ``3n``, ``m = 4n`` or ``5n``.

    Raises
    ------
    ValueError
        For an unknown ``sensors`` or ``state`` (named).

    Examples
    --------
    >>> from fjctl.sensors import measurement_matrix
    >>> measurement_matrix([1e4], "motor+link", "new").tolist()
    [[0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0], [0.0001, 0.0, 1.0, 0.0]]
    """
    check_sensors(sensors)
    if state not in ("conventional", "new"):
        raise ValueError(f"state must be 'conventional' or 'new', got {state!r}")
    kk = np.asarray(k, dtype=float).reshape(-1)
    n = kk.size
    m = 5 * n if disturbance else 4 * n
    H = np.zeros((measurement_size(n, sensors), m))
    i = np.arange(n)
    H[i, 2 * n + i] = 1.0  # theta (41)
    H[n + i, 3 * n + i] = 1.0  # dtheta (41)
    if sensors == "motor+torque":
        # tau_J = K (theta - q) = -Z (3)
        if state == "conventional":
            H[2 * n + i, i] = -kk
            H[2 * n + i, 2 * n + i] = kk
        else:
            H[2 * n + i, i] = -1.0
    elif sensors == "motor+link":
        # q, or q = theta + Z/K (3)
        if state == "conventional":
            H[2 * n + i, i] = 1.0
        else:
            H[2 * n + i, i] = 1.0 / kk
            H[2 * n + i, 2 * n + i] = 1.0
    return H


def augmented_model(rk: Any, state: str, jacobian: str) -> tuple[Any, Any]:
    """``(dynamics, jacobian)`` of the model augmented with the disturbance state ``d``.

    The state is ``[x, d]`` with ``x`` of (38) or (45) and ``d`` the ``n``
    link-side torques of the random walk (module notes); ``d`` enters (1)
    as ``M ddq + C dq + G + Z = d``.

    Parameters
    ----------
    rk : module
        Robot kernels (:meth:`fjctl.robot.FlexibleJointRobot.kernels`):
        ``link_acceleration``, ``link_acceleration_partials``,
        ``inverse_owned`` and ``scaled_mass_matrix`` are used.
    state : {"conventional", "new"}
        Coordinates of ``x``.
    jacobian : {"exact", "paper"}
        ``"exact"``: the full derivative (``M``, ``C``, ``G`` through ``q``,
        their partials at the disturbed acceleration); ``"paper"`` (new
        state only): (47) as printed, ``M^{-1}``, ``C``, ``G`` held
        constant, with the column ``K M^{-1}`` of ``d``.

    Returns
    -------
    dynamics, jacobian : callable
        ``f(x, u, p, k, j, scale)`` of shape ``(5n,)`` and ``F`` of shape
        ``(5n, 5n)``, the signature of the robot kernels' ``dynamics_*``
        and ``jacobian_*``.
    """
    link_acceleration = rk.link_acceleration
    partials = rk.link_acceleration_partials
    inverse_owned = rk.inverse_owned
    scaled_mass_matrix = rk.scaled_mass_matrix
    new = state == "new"
    paper = new and jacobian == "paper"

    def link_states(x: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, ...]:
        n = k.shape[0]
        if new:
            Z = x[:n]
            q = x[2 * n : 3 * n] + Z / k
            dq = x[3 * n : 4 * n] + x[n : 2 * n] / k
        else:
            q, dq = x[:n], x[n : 2 * n]
            Z = k * (q - x[2 * n : 3 * n])
        return q, dq, Z

    def dynamics(x, u, p, k, j, scale):
        n = k.shape[0]
        q, dq, Z = link_states(x, k)
        d = x[4 * n : 5 * n]
        ddq = link_acceleration(q, dq, Z - d, p, scale)
        ddtheta = (u[:n] + Z) / j
        first = x[n : 2 * n] if new else dq
        second = k * (ddq - ddtheta) if new else ddq
        return np.concatenate((first, second, x[3 * n : 4 * n], ddtheta, np.zeros(n)))

    def jacobian_fn(x, u, p, k, j, scale):
        n = k.shape[0]
        q, dq, Z = link_states(x, k)
        d = x[4 * n : 5 * n]
        F = np.zeros((5 * n, 5 * n))
        i = np.arange(n)
        F[i, n + i] = 1.0
        F[2 * n + i, 3 * n + i] = 1.0
        if paper:
            Minv = inverse_owned(scaled_mass_matrix(q, p, scale))
            F[n : 2 * n, :n] = -k[:, None] * Minv
            F[n + i, i] -= k / j
            F[3 * n + i, i] = 1.0 / j
            F[n : 2 * n, 4 * n :] = k[:, None] * Minv
            return F
        ddq = link_acceleration(q, dq, Z - d, p, scale)
        a_q, a_dq, Mq = partials(q, dq, ddq, p, scale)
        Minv = inverse_owned(Mq)
        if new:
            # ddZ = K (ddq(q, dq, Z - d) - J^-1 (u + Z)), q = theta + Z/K, dq = dtheta + dZ/K
            F[n : 2 * n, :n] = k[:, None] * (a_q / k[None, :] - Minv)
            F[n + i, i] -= k / j
            F[n : 2 * n, n : 2 * n] = k[:, None] * a_dq / k[None, :]
            F[n : 2 * n, 2 * n : 3 * n] = k[:, None] * a_q
            F[n : 2 * n, 3 * n : 4 * n] = k[:, None] * a_dq
            F[n : 2 * n, 4 * n :] = k[:, None] * Minv
            F[3 * n + i, i] = 1.0 / j
        else:
            Minv_K = Minv * k[None, :]
            F[n : 2 * n, :n] = a_q - Minv_K
            F[n : 2 * n, n : 2 * n] = a_dq
            F[n : 2 * n, 2 * n : 3 * n] = Minv_K
            F[n : 2 * n, 4 * n :] = Minv
            F[3 * n + i, i] = k / j
            F[3 * n + i, 2 * n + i] = -k / j
        return F

    return dynamics, jacobian_fn


# -- the joint-torque sensor -----------------------------------------------------------

#: Parameters of :func:`joint_torque_sensor`: the true stiffness it reads through.
TORQUE_SENSOR_CONTRACT = Contract("joint_torque_sensor", [
    Param("stiffness", "true joint stiffness K (N m/rad) the transmitted torque is read through",
          shape=("n",), check="positive"),
])


def _torque_output(t, x, u, theta):
    k = theta[0]
    n = k.shape[0]
    # tau_J = K (theta - q), the torque the spring transmits to the link (3)
    return k * (u[n : 2 * n] - u[:n])


@block_factory
def joint_torque_sensor(robot: FlexibleJointRobot, *, name: str = "torque_sensor",
                        dt: Any = 0) -> KernelSystem:
    """A joint-torque sensor on the plant: ``tau_J = K (theta - q)`` with the true ``K``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The *true* robot (the plant's): its ``K`` is what the sensor reads
        through.
    name : str
        System name (prefix of the parameter key).
    dt : float
        Timebase: ``0`` for a continuous loop, ``Ts`` for a sampled one.

    Returns
    -------
    KernelSystem
        A static block: inputs ``q[i]``, ``theta[i]`` (from the plant),
        outputs ``tau_J[i]`` (N m), parameter ``<name>.stiffness``.

    Raises
    ------
    TypeError
        For a robot that is not a :class:`FlexibleJointRobot`.
    ValueError
        For a bad ``name`` or ``dt`` (named).

    Examples
    --------
    >>> import numpy as np, fjctl
    >>> from fjctl.sensors import joint_torque_sensor
    >>> s = joint_torque_sensor(fjctl.models.paper_two_link())
    >>> s.output(0.0, [], np.array([0.0, 0.0, 1e-3, 0.0])).tolist()
    [10.0, 0.0]
    """
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    as_name(name, "name")
    dt = as_timebase(dt, "dt", unspecified=True)
    n = robot.n
    key = ("joint_torque_sensor",)
    block = KernelBlock(
        name=name,
        states=[],
        inputs=indexed("q", n) + indexed("theta", n),
        outputs=indexed("tau_J", n),
        output=_torque_output,
        params=TORQUE_SENSOR_CONTRACT.values({"n": n}, stiffness=robot.K),
        feedthrough=True,
        kernel_key=key,
        validators=TORQUE_SENSOR_CONTRACT.validators(name),
        info={"robot": robot, "contract": TORQUE_SENSOR_CONTRACT},
    )
    return KernelSystem(block, dt=dt)
