"""The tracking loop of the scenario and its initial state.

:func:`full_state_loop` is :func:`fjctl.closedloop.closed_loop` with the
scenario's blocks (a nominal robot in the controller and estimator, the
true one in the plant); :func:`loop_x0` starts it with the sliding-mode
controller's derivative filter on the slow manifold.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import control as ct
import numpy as np

from ..closedloop import closed_loop, closed_loop_x0
from ..reference import Trajectory
from ..robot import FlexibleJointRobot
from ..smc import initial_state

__all__ = ["controller_inputs_t0", "full_state_loop", "loop_x0"]


def controller_inputs_t0(
    trajectory: Trajectory, q: Any, dq: Any, theta: Any, dtheta: Any
) -> dict[str, np.ndarray]:
    """The controller's inputs at ``t = 0`` (for :func:`fjctl.smc.initial_state`).

    Parameters
    ----------
    trajectory : Trajectory
        Desired trajectory (gives ``qd, dqd, ddqd`` at 0).
    q, dq, theta, dtheta : array_like, shape (n,)
        What the controller is fed at 0 (plant state or initial estimate).

    Returns
    -------
    dict
        ``{"qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta"}`` arrays.
    """
    qd, dqd, ddqd = trajectory.evaluate(0.0)
    vals = {"q": q, "dq": dq, "theta": theta, "dtheta": dtheta}
    out = {"qd": qd, "dqd": dqd, "ddqd": ddqd}
    out.update({k: np.asarray(v, dtype=float).reshape(-1) for k, v in vals.items()})
    return out


def loop_x0(
    loop: ct.InterconnectedSystem,
    controller: ct.InputOutputSystem,
    trajectory: Trajectory,
    feedback0: Mapping[str, Any],
    **overrides: Any,
) -> np.ndarray:
    """Initial state of a loop, the SMC's derivative filter started at ``h_s(0)``.

    Parameters
    ----------
    loop : control.InterconnectedSystem
        The diagram.
    controller : control.InputOutputSystem
        Its controller block.  For fjctl sliding-mode controllers in the
        ``"filtered"`` mode the filter state is set by
        :func:`fjctl.smc.initial_state` (no start-up kick); other
        controllers keep their natural initial state (SMC+DO's momentum
        integral ``sigma(0) = (M + J) dq(0) = 0`` for a start at rest).
    trajectory : Trajectory
        Desired trajectory.
    feedback0 : mapping
        ``q, dq, theta, dtheta`` the controller sees at 0.
    **overrides : array_like
        Further ``block_name=x0`` overrides (plant, estimators).

    Returns
    -------
    ndarray
    """
    block_info = getattr(getattr(controller, "block", None), "info", {})
    inputs = controller_inputs_t0(trajectory, **feedback0)
    if block_info.get("controller") in ("smc", "slow_smc", "fast_smc"):
        overrides[controller.name] = initial_state(controller, inputs)
    elif callable(block_info.get("initializer")):
        # labels "qd[0]", "qd[1]", ...: base name and index
        vector = np.array([inputs[lab.split("[", 1)[0]][int(lab.split("[", 1)[1][:-1])]
                           for lab in controller.input_labels])
        overrides[controller.name] = block_info["initializer"](vector)
    return closed_loop_x0(loop, **overrides)


def full_state_loop(
    robot: FlexibleJointRobot,
    controller: ct.InputOutputSystem,
    plant_robot: FlexibleJointRobot,
    trajectory: Trajectory,
    *,
    disturbance: ct.InputOutputSystem | None = None,
    estimator: ct.InputOutputSystem | None = None,
    noise: ct.InputOutputSystem | None = None,
    dt: float = 0.0,
    check_period: bool = True,
) -> ct.InterconnectedSystem:
    """:func:`fjctl.closedloop.closed_loop` with the Section 7 blocks.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot.
    controller : control.InputOutputSystem
        Controller block.
    plant_robot : FlexibleJointRobot
        The true robot.
    trajectory : Trajectory
        Desired trajectory.
    disturbance, estimator, noise : control.InputOutputSystem, optional
        As in :func:`fjctl.closedloop.closed_loop`.
    dt : float
        0 (continuous) or the sampling period ``Ts``: ``closed_loop(...,
        dt=Ts)`` then builds the ZOH-sampled plant with the disturbance
        inside it and the sampled reference.
    check_period : bool
        Whether :func:`~fjctl.closedloop.closed_loop` checks the sampling
        period (it linearises the loop).

    Returns
    -------
    control.InterconnectedSystem
    """
    if dt:
        return closed_loop(robot, controller, plant=plant_robot, reference=trajectory,
                           disturbance=disturbance, estimator=estimator, noise=noise, dt=dt,
                           check_period=check_period)
    return closed_loop(
        robot,
        controller,
        plant=plant_robot,
        reference=trajectory,
        disturbance=disturbance,
        estimator=estimator,
        noise=noise,
    )
