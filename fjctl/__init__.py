"""fjctl: flexible-joint robot control for python-control.

Symbolic Spong models and their singular-perturbation decomposition, sliding-mode
controllers with RBF compensation, extended Kalman filters, and a reproduction of
Cheng, Liu and Lu, "Chattering-Suppressed Sliding Mode Control for Flexible-Joint
Robot Manipulators" (Actuators, 2022).

The most used names are available at the top level: :func:`closed_loop`,
:func:`simulate`, :func:`signal`, :func:`fuse`, :func:`interconnect` (python-control's,
with a check that names blocks of different timebases), and the block factories
:func:`plant`, :func:`smc_controller`, :func:`ekf`; robots come from
:mod:`fjctl.models`.
"""

from . import models
from .closedloop import (
    SimulationError,
    SolverSettings,
    closed_loop,
    closed_loop_x0,
    interconnect,
    signal,
    simulate,
)
from .ekf import ekf
from .export import export_c
from .fused import fuse
from .plant import plant
from .robot import FlexibleJointRobot
from .smc import smc_controller

__version__ = "0.1.0"

__all__ = [
    "FlexibleJointRobot",
    "SimulationError",
    "SolverSettings",
    "__version__",
    "closed_loop",
    "closed_loop_x0",
    "ekf",
    "export_c",
    "fuse",
    "interconnect",
    "models",
    "plant",
    "signal",
    "simulate",
    "smc_controller",
]
