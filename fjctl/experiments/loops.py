"""Closed loops of Section 7 and their initial states.

Full-state loops and single-estimator loops come from
:func:`fjctl.closedloop.closed_loop`.  Section 7.2 (a) compares two EKFs on
the *same* measurements, which :func:`closed_loop` (one estimator slot) does
not wire; :func:`twin_ekf_loop` builds that diagram with
:func:`control.interconnect` by base signal name (``"plant.u"`` for
``u[0], u[1], ...``), in the same conventions.
"""

from __future__ import annotations

from collections.abc import Sequence

import control as ct

from ..closedloop import checked_connections
from ..closedloop.wiring import check_timebases
from ..plant import plant as make_plant
from ..reference import Trajectory, reference_system
from ..robot import FlexibleJointRobot

# the full-state loop and its initial state live in fjctl.scenario; importable
# from here as before
from ..scenario.loops import controller_inputs_t0 as controller_inputs_t0
from ..scenario.loops import full_state_loop as full_state_loop
from ..scenario.loops import loop_x0 as loop_x0

__all__ = ["twin_ekf_loop"]


def twin_ekf_loop(
    controller: ct.InputOutputSystem,
    plant_robot: FlexibleJointRobot,
    trajectory: Trajectory,
    estimators: Sequence[ct.InputOutputSystem],
    noise: ct.InputOutputSystem,
    *,
    name: str = "twin_ekf",
    dt: float = 0.0,
) -> ct.InterconnectedSystem:
    """Full-state feedback loop with several EKFs observing the same measurements.

    The controller is fed by the plant (Section 7.1's full-state feedback),
    so the estimators do not act on the loop; each sees the same noisy
    motor measurements ``theta + n_theta``, ``dtheta + n_dtheta`` and the
    same applied torque ``u`` (Section 7.2: the two EKFs are compared on
    identical data).

    Parameters
    ----------
    controller : control.InputOutputSystem
        Controller with inputs ``qd, dqd, ddqd, q, dq, theta, dtheta``.
    plant_robot : FlexibleJointRobot
        The true robot (e.g. ``robot.perturbed(1.2, 1.2, 1.2)``).
    trajectory : Trajectory
        Desired link trajectory.
    estimators : sequence of control.InputOutputSystem
        EKF blocks (:func:`fjctl.ekf.ekf`) with distinct names.
    noise : control.InputOutputSystem
        Measurement noise block (:func:`fjctl.signals.measurement_noise`).
    name : str
        Name of the diagram.
    dt : float
        Timebase: 0 (continuous) or the sampling period ``Ts`` of a sampled
        loop, whose reference and plant are then built discrete at ``Ts``
        (the ZOH-sampled plant of :mod:`fjctl.digital`); the given
        controller, estimators and noise must have the same timebase.

    Returns
    -------
    control.InterconnectedSystem
        Outputs: reference, controller and plant signals under their own
        names (``q[0]``, ``u[1]``, ...), estimator signals prefixed with the
        estimator's name (``ekf_new_q_hat[0]``), noise ``n_theta[i]``.
    """
    if dt:
        ref = reference_system(trajectory, dt=dt)
        plant = make_plant(plant_robot, dt=dt)
        check_timebases([controller, *estimators, noise], dt, where=f"twin_ekf_loop {name!r}")
    else:  # the continuous diagram exactly as before
        ref = reference_system(trajectory)
        plant = make_plant(plant_robot)
    rows = [[f"{controller.name}.{base}", f"{ref.name}.{base}"] for base in ("qd", "dqd", "ddqd")]
    rows += [[f"{controller.name}.{base}", f"{plant.name}.{base}"]
             for base in ("q", "dq", "theta", "dtheta")]
    rows.append([f"{plant.name}.u", f"{controller.name}.u"])
    for est in estimators:
        rows += [
            [f"{est.name}.theta_m", f"{plant.name}.theta", f"{noise.name}.n_theta"],
            [f"{est.name}.dtheta_m", f"{plant.name}.dtheta", f"{noise.name}.n_dtheta"],
            [f"{est.name}.u", f"{controller.name}.u"],
        ]
    blocks = [ref, controller, plant, *estimators, noise]
    rows = checked_connections(blocks, rows)
    outlist, labels = [], []
    est_names = {est.name for est in estimators}
    for blk in blocks:
        for lab in blk.output_labels:
            outlist.append(f"{blk.name}.{lab}")
            labels.append(f"{blk.name}_{lab}" if blk.name in est_names else lab)
    return ct.interconnect(
        blocks,
        connections=rows,
        inplist=[],
        outlist=outlist,
        outputs=labels,
        name=name,
        check_unused=False,
    )
