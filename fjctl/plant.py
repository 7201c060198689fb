"""The flexible-joint plant (1)-(3) as a python-control block.

The plant is always the full model, never the reduced one.  Disturbance
torques enter on the link side (an external torque on the links, added to
the right-hand side of (1)) and on the motor side (added to ``u`` in (2)):

``M(q) ddq + C(q, dq) dq + G(q) + Z = d_link``,
``J ddtheta - Z = u + d_motor``, ``Z = K (q - theta)``.

In the paper's Section 7 the slow-subsystem disturbance ``d1`` (15 N m)
is applied on the link side and the fast-subsystem disturbance ``d2``
(5 N m) on the motor side (see :func:`fjctl.signals.disturbance_pulse`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._plant_model import MIN_SPEED_BOUND, PLANT_CONTRACT, plant_kernels, plant_state_labels
from ._validate import as_float_array, as_name, as_timebase
from .blocks import KernelBlock, KernelSystem, indexed, interpreted_pair
from .contract import (
    block_factory,
    model_dims,
    model_values,
)
from .robot import FlexibleJointRobot

__all__ = ["MIN_SPEED_BOUND", "PLANT_CONTRACT", "plant", "plant_kernels", "plant_state_labels"]

@block_factory
def plant(
    robot: FlexibleJointRobot,
    *,
    name: str = "plant",
    x0: Any = None,
    dt: Any = 0,
    **sampled: Any,
) -> KernelSystem:
    """The flexible-joint robot (1)-(3) as a :class:`control.NonlinearIOSystem`.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The true robot; pass ``robot.perturbed(1.2, 1.2, 1.2)`` for the
        paper's 20 % model uncertainty while controllers use the nominal one.
    name : str
        System name (prefix of parameter keys).
    x0 : array_like, shape (4n,), optional
        Natural initial state ``[q, dq, theta, dtheta]`` (available as
        ``sys.x0``); zeros by default.
    dt : float
        Timebase: ``0`` (default) for the continuous plant; a sampling
        period ``Ts > 0`` (s) for the plant sampled with a zero-order hold,
        a discrete-time system whose update integrates (1)-(3) over one
        period with the inputs held (:func:`fjctl.digital.plant.sampled_plant`).
    **sampled
        Options of the sampled plant only (``tolerance``, ``rtol``,
        ``atol``, ``disturbance``, ``intersample``, ``max_steps``; see
        :func:`fjctl.digital.plant.sampled_plant`).

    Returns
    -------
    KernelSystem
        States and outputs ``q[i], dq[i], theta[i], dtheta[i]``; inputs
        ``u[i]`` (motor torque), ``d_link[i]`` and ``d_motor[i]``
        (disturbance torques, N m).  Parameters ``<name>.p``, ``<name>.K``,
        ``<name>.J``, ``<name>.scale`` (arm parameters, stiffness, motor
        inertia, factors on ``M, C, G``).
        ``sys.block.state_bound`` holds the divergence bounds of
        :func:`fjctl.closedloop.simulate`: ``2 pi`` for ``q`` and ``theta``,
        ``2 pi sqrt(K/J)``, and at least :data:`MIN_SPEED_BOUND`, for ``dq``
        and ``dtheta``.
    """
    if as_timebase(dt, "dt"):
        from .digital.plant import sampled_plant

        return sampled_plant(robot, dt, name=name, x0=x0, **sampled)
    if sampled:
        raise ValueError(f"{', '.join(sorted(sampled))}: options of the sampled plant, "
                         f"which needs dt > 0 (got dt={dt!r})")
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    as_name(name, "name")
    n = robot.n
    labels = plant_state_labels(n)
    key = ("plant", robot.module.__name__)
    update, output = interpreted_pair(key, lambda: plant_kernels(robot.kernels()))
    x_init = np.zeros(4 * n) if x0 is None else as_float_array(x0, "x0", finite=False)
    if x_init.shape != (4 * n,) or not np.all(np.isfinite(x_init)):
        raise ValueError(f"x0 must be finite with shape ({4 * n},), got {x_init.shape}")
    # Divergence bounds (simulate stops beyond them): one revolution for the
    # link and motor angles (the arms are 2 pi-periodic, so a tracking loop
    # never needs more, and a joint past a full turn has lost its
    # reference), and for the speeds that revolution at the motor's elastic
    # frequency sqrt(K/J) (160 times the fastest motion of the paper's loop),
    # but never below MIN_SPEED_BOUND: a soft joint's low frequency says
    # nothing about how fast its arm may legitimately move.
    turn = 2.0 * np.pi
    speed = np.maximum(turn * np.sqrt(robot.K / robot.J), MIN_SPEED_BOUND)
    bound = np.concatenate([np.full(n, turn), speed, np.full(n, turn), speed])
    block = KernelBlock(
        name=name,
        states=labels,
        inputs=indexed("u", n) + indexed("d_link", n) + indexed("d_motor", n),
        outputs=labels,
        update=update,
        output=output,
        params=PLANT_CONTRACT.values(model_dims(robot), **model_values(robot)),
        feedthrough=False,
        kernel_key=key,
        x0=x_init,
        state_bound=bound,
        validators=PLANT_CONTRACT.validators(name),
        info={"robot": robot, "contract": PLANT_CONTRACT},
    )
    return KernelSystem(block)
