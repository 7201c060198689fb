"""The continuous plant's declaration and kernels, shared by the continuous and sampled plants.

Both the continuous block (:func:`fjctl.plant.plant`) and the sampled one
(:func:`fjctl.digital.plant.sampled_plant`) are built on these; the public
names are those of :mod:`fjctl.plant`.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validate import as_int
from .contract import MODEL, MODEL_POSITIONS, Contract, States

__all__ = ["MIN_SPEED_BOUND", "PLANT_CONTRACT", "plant_kernels", "plant_state_labels"]

# Positions of the robot model in theta.
_P, _K, _J, _SCALE = MODEL_POSITIONS

#: The plant's parameters (the true robot) and its conventional state (38).
PLANT_CONTRACT = Contract("plant", MODEL, [
    States("q", "link positions (rad)"),
    States("dq", "link velocities (rad/s)"),
    States("theta", "motor positions (rad)"),
    States("dtheta", "motor velocities (rad/s)"),
])

#: Smallest default divergence bound on the plant's speeds (rad/s): about
#: 950 revolutions per minute of a link, beyond any manipulator's motion.
MIN_SPEED_BOUND = 100.0


def plant_state_labels(n: int) -> list[str]:
    """``q[i], dq[i], theta[i], dtheta[i]``: the conventional state (38).

    Parameters
    ----------
    n : int
        Number of links.

    Returns
    -------
    list of str
        ``4 n`` labels.
    """
    n = as_int(n, "n", minimum=1)
    return PLANT_CONTRACT.state_labels({"n": n})


def plant_kernels(rk: Any) -> tuple[Any, Any]:
    """``(update, output)`` kernels of the plant (1)-(3) on the robot kernels ``rk``.

    Parameters
    ----------
    rk : module-like
        ``robot.kernels()``: the arm's generated functions.

    Returns
    -------
    update, output : callable
        ``update(t, x, u, theta) -> dx/dt`` (``u = [torque, d_link,
        d_motor]``, ``theta`` the :data:`PLANT_CONTRACT` parameters) and
        ``output(t, x, u, theta) -> x``; plain Python.
    """
    link_acceleration = rk.link_acceleration

    def update(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        n = k.shape[0]
        # x = [q, dq, theta, dtheta], u = [torque, d_link, d_motor]; element
        # loops, in the order of the C plant's statements.
        q, dq = x[:n], x[n : 2 * n]
        Z, load = np.empty(n), np.empty(n)
        for i in range(n):
            Z[i] = k[i] * (q[i] - x[2 * n + i])
            # (1) with an external link torque: M ddq + C dq + G + Z = d_link
            load[i] = Z[i] - u[n + i]
        ddq = link_acceleration(q, dq, load, p, scale)
        out = np.empty(4 * n)
        for i in range(n):
            out[i] = dq[i]
            out[n + i] = ddq[i]
            out[2 * n + i] = x[3 * n + i]
            # (2) with a motor-side disturbance: J ddtheta - Z = u + d_motor
            out[3 * n + i] = (u[i] + u[2 * n + i] + Z[i]) / j[i]
        return out

    def output(t, x, u, theta):
        return x.copy()

    return update, output
