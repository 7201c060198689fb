"""fjctl: flexible-joint robot control for python-control.

Symbolic Spong models and their singular-perturbation decomposition, sliding-mode
controllers with RBF compensation, extended Kalman filters, and a reproduction of
Cheng, Liu and Lu, "Chattering-Suppressed Sliding Mode Control for Flexible-Joint
Robot Manipulators" (Actuators, 2022).
"""

from . import models
from .robot import FlexibleJointRobot

__version__ = "0.1.0"

__all__ = ["FlexibleJointRobot", "__version__", "models"]
