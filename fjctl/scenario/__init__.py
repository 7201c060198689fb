"""One scenario description, any robot.

:class:`TrackingScenario` describes a tracking run of Section 7 (robot,
trajectory, disturbance, controller, estimator, reading, plant errors) and
builds and simulates its closed loop; :class:`RobotSpec` names the robot
(a built-in model, a user's factory or a URDF arm).  ``fjctl reproduce``
(:func:`fjctl.experiments.runs.section7_scenario`), the chattering map and
the studies (:mod:`fjctl.studies`) build every tracking run from them; the
map and the studies simulate them with :meth:`TrackingScenario.simulate`
and judge a stopped run with :func:`run_status`.
"""

from .controllers import ControllerSpec
from .loops import controller_inputs_t0, full_state_loop, loop_x0
from .robots import PAPER_ARM, RobotSpec, robot_by_name
from .tracking import (
    CONTROLLERS,
    DIVERGED_REASONS,
    GAIN_CHOICES,
    TrackingScenario,
    run_status,
    scenario_disturbance,
    scenario_gains,
)

__all__ = [
    "CONTROLLERS",
    "DIVERGED_REASONS",
    "GAIN_CHOICES",
    "PAPER_ARM",
    "ControllerSpec",
    "RobotSpec",
    "TrackingScenario",
    "controller_inputs_t0",
    "full_state_loop",
    "loop_x0",
    "robot_by_name",
    "run_status",
    "scenario_disturbance",
    "scenario_gains",
]
