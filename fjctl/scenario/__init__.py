"""One scenario description, any robot.

:class:`TrackingScenario` describes a tracking run of Section 7 (robot,
trajectory, disturbance, controller, estimator, reading, plant errors) and
builds its closed loop; :class:`RobotSpec` names the robot (a built-in
model, a user's factory or a URDF arm).  The studies
(:mod:`fjctl.studies`) build every run from them.
"""

from .controllers import ControllerSpec
from .loops import controller_inputs_t0, full_state_loop, loop_x0
from .robots import PAPER_ARM, RobotSpec, robot_by_name
from .tracking import (
    CONTROLLERS,
    GAIN_CHOICES,
    TrackingScenario,
    scenario_disturbance,
    scenario_gains,
)

__all__ = [
    "CONTROLLERS",
    "GAIN_CHOICES",
    "PAPER_ARM",
    "ControllerSpec",
    "RobotSpec",
    "TrackingScenario",
    "controller_inputs_t0",
    "full_state_loop",
    "loop_x0",
    "robot_by_name",
    "scenario_disturbance",
    "scenario_gains",
]
