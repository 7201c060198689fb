r"""The tracking scenario of Section 7, for any robot: one description, one builder.

A :class:`TrackingScenario` says everything one tracking run simulates:
the robot (:class:`~fjctl.scenario.robots.RobotSpec`), the trajectory, the
disturbance, the controller and its gains, the estimator and its sensors,
the reading (continuous, or sampled at ``Ts``) and the errors of the true
plant.  :meth:`TrackingScenario.build` makes the closed loop and its initial
state; :mod:`fjctl.studies` builds every run of a study from one, on any
robot.

On the paper's arm with the defaults it is the loop of Sections 7.1-7.3:
trajectory (74), ``d1 = 15`` N m on the link side and ``d2 = 5`` N m on
the motor side, the gains of Section 7, the arm at rest at the origin.
On another robot the choices the paper cannot make are these:

* **Trajectory:** (74)'s form on every joint,
  ``q_d,i = offset_i + a sin(5 pi t + pi / (6 + i))`` with ``a = 1 /
  (5 pi)`` (the phases pi/6, pi/7 of (74) continued), around a
  configuration ``offset`` (default zero; give a pose inside the arm's
  joint limits, e.g. the Panda's).
* **Start:** at rest at ``q = theta = offset`` (springs unloaded), as the
  paper's arm starts at ``q = theta = 0``; the EKF's estimate starts there.
* **Disturbance:** the pulse that accelerates the arm as much as the
  paper's accelerates its own: on every joint ``d1 = 15 N m *
  sigma_paper / sigma`` with ``sigma`` the bound of ``sigma_max(M^-1)``
  over the workspace (:func:`fjctl.gains.inverse_mass_bound`), and ``d2 =
  5 N m * J_i / 0.1 kg m^2`` on motor ``i``.  On the paper's arm this is
  15 and 5 N m; ``disturbance_link`` / ``disturbance_motor`` set it.
* **Gains:** ``gains="auto"`` takes the paper's gains on its arm and
  :func:`fjctl.gain_design.design_gains` at ``Ts`` (margin
  ``gain_margin``) on any other robot.  The design is cached on disk (it
  linearises the sampled loop some fifty times).
* **The EKF's covariances:** ``ekf_covariances="paper"`` is the paper's
  ``Q = R = P0 = I``: per sample in the sampled reading, as printed in
  (43)-(44) in the continuous one; ``"per_sample"`` reads them per sample
  of ``ekf_sample_time`` in a continuous run (``Q = I / Ts``, ``R = I
  Ts``; in a sampled run it is ``"paper"``).  ``"physical"`` is
  :func:`fjctl.ekf.covariances` with the unmodelled torques this scenario
  applies (its pulse) and the motion it asks for (its trajectory)
  (:meth:`TrackingScenario.filter_covariances`); on the paper's arm these
  are the defaults.
* **SMC+DO's observer:** a momentum observer of the rigid model must stay
  well below the arm's elastic modes.  The paper arm keeps its 50 rad/s (a
  sixth of its ``sqrt(K / J) = 316`` rad/s); any other arm gets a tenth of
  its slowest ``sqrt(K_i / J_i)``.  On the Panda with ``K = 5000``, ``J =
  0.5`` (100 rad/s) the loop diverged within 16 ms at 50 rad/s and at
  0.47 s at 15.8 rad/s (the paper's ratio), and tracks at 15 and 10 rad/s.

The plant is the nominal robot with its joint stiffness and motor inertia
times ``scale_K`` and ``scale_J``, its ``M``, ``C`` and ``G`` times
``scale_M``, ``scale_C``, ``scale_G``, and (on the paper's arm only) a
``payload`` at the tip of the last link
(:func:`fjctl.models.paper_two_link_payload`).
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import warnings
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from ..sensors import SENSORS
from .robots import RobotSpec

__all__ = [
    "CONTROLLERS",
    "DIVERGED_REASONS",
    "EKF_COVARIANCES",
    "GAIN_CHOICES",
    "PAPER_DISTURBANCE",
    "PAPER_OBSERVER_GAIN",
    "TRAJECTORY_AMPLITUDE",
    "TRAJECTORY_OMEGA",
    "TrackingScenario",
    "run_status",
    "scenario_disturbance",
    "scenario_gains",
]

#: Controllers of the scenario.
CONTROLLERS = ("smc", "smc_rbf", "smc_rbf_ekf", "smc_do", "spc_ffc")
#: Where the gains come from (see the module notes).
GAIN_CHOICES = ("auto", "paper", "designed")
#: The covariances of the SMC+RBF+EKF filter: the paper's ``Q = R = P0 = I``
#: (per sample when sampled, as printed when continuous), the same read per
#: sample of ``ekf_sample_time`` by a continuous filter, or
#: :func:`fjctl.ekf.covariances` from the stated model errors.
EKF_COVARIANCES = ("paper", "per_sample", "physical")
#: Amplitude (rad) of trajectory (74).
TRAJECTORY_AMPLITUDE = 1.0 / (5.0 * math.pi)
#: Angular frequency (rad/s) of trajectory (74).
TRAJECTORY_OMEGA = 5.0 * math.pi
#: The paper's disturbance (N m): link side, motor side; and the motor
#: inertia (kg m^2) of its arm, the reference of the motor-side scaling.
PAPER_DISTURBANCE = (15.0, 5.0)
_PAPER_J = 0.1
#: SMC+DO's observer bandwidth on the paper's arm (rad/s),
#: :func:`fjctl.baselines.smc_do_controller`'s default.
PAPER_OBSERVER_GAIN = 50.0



def _vector(value: Any, n: int, what: str, positive: bool = False) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or (positive and np.any(arr <= 0)):
        kind = "positive finite" if positive else "finite"
        raise ValueError(f"{what} must be one {kind} number or {n} of them (one per joint), "
                         f"got {value!r}")
    return arr


def _hashable(value: Any) -> Any:
    return tuple(float(v) for v in value) if isinstance(value, (list, tuple, np.ndarray)) \
        else value


@dataclass(frozen=True)
class TrackingScenario:
    """One tracking run: robot, trajectory, disturbance, controller, estimator, reading.

    Parameters
    ----------
    robot : RobotSpec
        The robot (default the paper's arm).
    controller : str
        One of :data:`CONTROLLERS`: SMC (22)+(27), SMC+RBF (36)+(37),
        SMC+RBF fed by the new-state EKF (45)-(47), SMC+DO, SPC+FFC.
    Ts : float
        Sampling period (s) of every block; 0 is the continuous loop.
    horizon : float
        Simulated time (s): the length of the measurement-noise record.
    gains : {"auto", "paper", "designed"}
        The SMC gains (see the module notes).
    gain_margin : float
        Margin of :func:`fjctl.gain_design.design_gains`.
    eps_s : float
        Switching gain of the slow law (Section 7.1: 10).
    sat_width : float
        Width of ``sat`` of a sampled SMC-type controller (factor ``1 /
        sat_width``; 1 is the paper's ``atan``).
    amplitude, omega : float
        Of the trajectory (rad, rad/s); default that of (74).
    offset : float or sequence of float
        The configuration the trajectory moves about (rad), and the start.
    disturbance_link, disturbance_motor : float, sequence of float or None
        The pulse's torques (N m) before ``disturbance_scale``; None: scaled
        to the arm (module notes).
    disturbance_scale : float
        Factor on both; 0 leaves the pulse out of the loop.
    t_on, disturbance_duration : float
        The pulse acts during ``[t_on, t_on + disturbance_duration)`` (s).
    scale_M, scale_C, scale_G, scale_K, scale_J : float
        Errors of the true plant (factors on the nominal robot's).
    payload : float
        Mass (kg) at the tip of the paper arm's last link; 0 on any other.
    noise_amplitude : float
        Uniform noise (rad) on the EKF's measured motor positions (7.2: 1e-3).
    noise_seed : int
        Seed of that noise.
    ekf_covariances : {"paper", "per_sample", "physical"}
        The SMC+RBF+EKF filter's covariances (module notes): the paper's
        ``Q = R = P0 = I``, those per sample of ``ekf_sample_time`` in a
        continuous run, or :func:`fjctl.ekf.covariances` from the stated
        model errors.
    ekf_sample_time : float
        The sample time (s) of ``"per_sample"`` in a continuous run
        (Section 7.2's 1 kHz).
    ekf_sensors : {"motor", "motor+torque", "motor+link"}
        The filter's measurement model (:data:`fjctl.sensors.SENSORS`).
    ekf_link_torque : float or None
        Standard deviation (N m) of the unmodelled link-side torque the
        ``"physical"`` filter expects, on every link; None: the pulse's
        link torque (the paper's 15 N m on its arm).  A study whose plants
        carry a payload the filter does not know states its torques here.
    ekf_stiffness : float
        The filter's joint stiffness, times the nominal robot's (the
        controller keeps the nominal one).  With joint-torque sensors a
        filter whose springs are softer than the plant's destabilises the
        loop; 1.3 puts it at the stiff end of a +-30 % band (see "Sensors
        and the disturbance state" in the docs).
    feedback_noise : bool
        A full-state controller sees the measured states with the noise
        (positions ``noise_amplitude``, velocities ``velocity_noise``), as
        in the chattering map; without it only the EKF's measurements
        are noisy.
    velocity_noise : float
        Uniform noise (rad/s) on the fed-back velocities with
        ``feedback_noise``.

    Raises
    ------
    ValueError
        For an unknown controller or choice, a negative ``Ts``, a
        non-positive scale or period, a payload on another arm than the
        paper's, or a reversed disturbance window.
    """

    robot: RobotSpec = field(default_factory=RobotSpec)
    controller: str = "smc_rbf"
    Ts: float = 1.0e-4
    horizon: float = 10.0
    gains: str = "auto"
    gain_margin: float = 0.2
    eps_s: float = 10.0
    sat_width: float = 1.0
    amplitude: float = TRAJECTORY_AMPLITUDE
    omega: float = TRAJECTORY_OMEGA
    offset: float | tuple[float, ...] = 0.0
    disturbance_link: float | tuple[float, ...] | None = None
    disturbance_motor: float | tuple[float, ...] | None = None
    disturbance_scale: float = 1.0
    t_on: float = 5.5
    disturbance_duration: float = 1.0
    scale_M: float = 1.0
    scale_C: float = 1.0
    scale_G: float = 1.0
    scale_K: float = 1.0
    scale_J: float = 1.0
    payload: float = 0.0
    noise_amplitude: float = 1.0e-3
    noise_seed: int = 0
    ekf_covariances: str = "paper"
    ekf_sample_time: float = 1.0e-3
    ekf_sensors: str = "motor"
    ekf_link_torque: float | None = None
    ekf_stiffness: float = 1.0
    feedback_noise: bool = False
    velocity_noise: float = 0.0

    def __post_init__(self) -> None:
        from .._validate import as_timebase, as_window

        if not isinstance(self.robot, RobotSpec):
            raise TypeError(f"robot must be a RobotSpec, got {type(self.robot).__name__}")
        for name, choices in (("controller", CONTROLLERS), ("gains", GAIN_CHOICES),
                              ("ekf_covariances", EKF_COVARIANCES),
                              ("ekf_sensors", SENSORS)):
            if getattr(self, name) not in choices:
                raise ValueError(f"{name} must be one of {', '.join(map(repr, choices))}, "
                                 f"got {getattr(self, name)!r}")
        as_timebase(self.Ts, "Ts")
        for name in ("horizon", "gain_margin", "eps_s", "sat_width", "amplitude", "omega",
                     "scale_M", "scale_C", "scale_G", "scale_K", "scale_J",
                     "ekf_sample_time", "ekf_stiffness"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value <= 0:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        for name in ("payload", "noise_amplitude", "disturbance_scale", "velocity_noise"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0:
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        as_window(self.t_on, self.t_on + self.disturbance_duration,
                  what="disturbance window [t_on, t_on + disturbance_duration)")
        if self.ekf_link_torque is not None and (
                isinstance(self.ekf_link_torque, bool)
                or not isinstance(self.ekf_link_torque, (int, float))
                or not math.isfinite(self.ekf_link_torque) or self.ekf_link_torque < 0):
            raise ValueError(f"ekf_link_torque must be None or a finite number >= 0 (N m), "
                             f"got {self.ekf_link_torque!r}")
        if not isinstance(self.feedback_noise, bool):
            raise TypeError(f"feedback_noise must be True or False, got {self.feedback_noise!r}")
        if self.feedback_noise and self.controller == "smc_rbf_ekf":
            raise ValueError("feedback_noise is for the full-state controllers; the EKF's "
                             "measurements are noisy in any case")
        if self.payload and not self.robot.is_paper_arm:
            raise ValueError(f"payload is defined for the paper's two-link arm only "
                             f"(its tip mass); got {self.payload} kg on {self.robot.label!r}")
        for name in ("offset", "disturbance_link", "disturbance_motor"):
            object.__setattr__(self, name, _hashable(getattr(self, name)))

    @property
    def t_off(self) -> float:
        """End of the disturbance pulse (s)."""
        return self.t_on + self.disturbance_duration

    def replace(self, **changes: Any) -> TrackingScenario:
        """A copy with some fields changed."""
        import dataclasses

        return dataclasses.replace(self, **changes)

    def record(self) -> dict[str, Any]:
        """JSON description."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "robot"}
        out = {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
        out["robot"] = self.robot.record()
        return out

    # -- what the run is made of ---------------------------------------------------

    def nominal_robot(self) -> Any:
        """The robot of the controller and the estimator."""
        return self.robot.build()

    def plant_robot(self) -> Any:
        """The true robot: the nominal one with the scenario's errors."""
        robot = self.nominal_robot()
        if self.payload:  # the paper's arm only (checked on construction)
            from ..models import paper_two_link_payload

            robot = paper_two_link_payload(self.payload, K=robot.K * self.scale_K,
                                           J=robot.J * self.scale_J)
        elif self.scale_K != 1.0 or self.scale_J != 1.0:
            robot = robot.with_joints(K=robot.K * self.scale_K, J=robot.J * self.scale_J)
        return robot.perturbed(self.scale_M, self.scale_C, self.scale_G)

    def trajectory(self) -> Any:
        """The desired trajectory (74), on every joint, about ``offset``."""
        from ..reference import sinusoid

        n = self.nominal_robot().n
        phase = np.pi / (6.0 + np.arange(n))
        return sinusoid(np.full(n, self.amplitude), omega=self.omega, phase=phase,
                        offset=self.start())

    def start(self) -> np.ndarray:
        """``q(0) = theta(0)``: the offset, one value per joint."""
        n = self.nominal_robot().n
        return _vector(self.offset, n, "offset")

    def disturbance_torques(self) -> tuple[np.ndarray, np.ndarray]:
        """Link- and motor-side torques (N m) of the pulse, ``disturbance_scale`` included."""
        link, motor = scenario_disturbance(self.robot)
        n = link.shape[0]
        if self.disturbance_link is not None:
            link = _vector(self.disturbance_link, n, "disturbance_link")
        if self.disturbance_motor is not None:
            motor = _vector(self.disturbance_motor, n, "disturbance_motor")
        return link * self.disturbance_scale, motor * self.disturbance_scale

    def observer_gain(self) -> float:
        """SMC+DO's observer bandwidth (rad/s): the paper arm's 50, else sqrt(K/J) / 10."""
        if self.robot.is_paper_arm:
            return PAPER_OBSERVER_GAIN
        arm = self.nominal_robot()
        return float(np.min(np.sqrt(np.asarray(arm.K) / np.asarray(arm.J)))) / 10.0

    def filter_covariances(self) -> dict[str, np.ndarray]:
        """``Q``, ``R``, ``P0`` of the ``"physical"`` filter on this arm.

        :func:`fjctl.ekf.covariances` of the filter's robot with the
        unmodelled torques this scenario applies (its disturbance pulse
        before ``disturbance_scale``, the largest over the joints; on the
        links ``ekf_link_torque`` where given) and the motion it asks for
        (its trajectory), where the defaults are the paper arm's (15 and
        5 N m, (74) about zero).  On the Panda the defaults read 15 N m on
        the wrist's 0.01 kg m^2 as a link-acceleration noise of some 10^3
        rad/s^2, and the filter's link-velocity estimate was off by 70
        rad/s within 0.3 s; with these it tracks.
        """
        from ..ekf import covariances

        link, motor = self.disturbance_torques_nominal()
        noise = {"link": float(np.max(link)) if self.ekf_link_torque is None
                 else float(self.ekf_link_torque), "motor": float(np.max(motor))}
        cov = covariances(self.filter_robot(), "new", ts=self.Ts or None, torque_noise=noise,
                          trajectory=self.trajectory(), sensors=self.ekf_sensors)
        return {"Q": cov["Q"], "R": cov["R"], "P0": cov["P0"]}

    def filter_robot(self) -> Any:
        """The EKF's robot: the nominal one, its stiffness times ``ekf_stiffness``."""
        robot = self.nominal_robot()
        if self.ekf_stiffness == 1.0:
            return robot
        return robot.with_joints(K=np.asarray(robot.K) * self.ekf_stiffness)

    def disturbance_torques_nominal(self) -> tuple[np.ndarray, np.ndarray]:
        """The pulse's torques (N m) before ``disturbance_scale``."""
        return self.replace(disturbance_scale=1.0).disturbance_torques()

    def simulate(self, *, rate: float | None = None, solver: Any = None,
                 fused: bool | None = None, quiet: bool = True) -> tuple[Any, Any, dict[str, Any]]:
        """Build the run and simulate it over ``horizon``: the runner of studies and the map.

        Parameters
        ----------
        rate : float, optional
            Output rate (Hz) of a continuous run; a sampled run records
            every sample.
        solver : fjctl.closedloop.SolverSettings, optional
            Of a continuous run (:func:`fjctl.simulate`'s default otherwise).
        fused : bool, optional
            As :func:`fjctl.simulate`'s (None: in C where it can).
        quiet : bool
            Leave the warnings a result would repeat once per run (runtime
            warnings of a diverging run, the EKF consistency warning) to the
            response's record (``resp.consistency``) and the exception.

        Returns
        -------
        resp : control.TimeResponseData
        loop : control.InterconnectedSystem
        info : dict
            As :meth:`build`'s.

        Raises
        ------
        fjctl.SimulationError
            For a run that diverged or ran out of its budgets
            (:func:`run_status` says which).
        """
        from ..closedloop import simulate
        from ..consistency import InconsistencyWarning

        loop, x0, info = self.build()
        with warnings.catch_warnings():
            if quiet:
                warnings.simplefilter("ignore", RuntimeWarning)
                warnings.simplefilter("ignore", InconsistencyWarning)
            resp = simulate(loop, self.horizon, x0, rate=None if self.Ts else rate,
                            solver=None if self.Ts else solver, fused=fused)
        return resp, loop, info

    def _noise(self, n: int, **readings: Any) -> Any:
        """The measurement noise: one draw per sample, or 1 kHz interpolated if continuous."""
        from ..signals import measurement_noise

        if self.Ts:
            # one period more than the run: its last sample has its own draw
            return measurement_noise(n, self.noise_amplitude, duration=self.horizon + self.Ts,
                                     rate=1.0 / self.Ts, seed=self.noise_seed, dt=self.Ts,
                                     **readings)
        return measurement_noise(n, self.noise_amplitude, duration=self.horizon,
                                 seed=self.noise_seed, **readings)

    def controller_gains(self) -> Any:
        """The SMC gains (:func:`scenario_gains`), with ``eps_s``."""
        return scenario_gains(self.robot, self.gains, self.Ts, self.gain_margin)

    # -- the loop ------------------------------------------------------------------

    def build(self) -> tuple[Any, np.ndarray, dict[str, Any]]:
        """The closed loop of the run and its initial state.

        Returns
        -------
        loop : control.InterconnectedSystem
        x0 : ndarray
            The arm at rest at ``q = theta = offset``; the SMC's derivative
            filter at ``h_s(0)``; RBF weights and observer at zero; the EKF
            at the start with its ``P0``.
        info : dict
            ``Ts``, ``t_on``, ``t_off``, the plant robot (``"plant"``), the
            nominal one (``"robot"``) and the SMC gains (``"gains"``).
        """
        from ..digital.stability import SamplingPeriodWarning
        from ..ekf import PAPER_COVARIANCES, TORQUE_SENSOR_NOISE_AMPLITUDE, ekf, initial_estimate
        from ..sensors import measurement_size
        from ..signals import disturbance_pulse
        from .controllers import ControllerSpec
        from .loops import full_state_loop, loop_x0

        robot = self.nominal_robot()
        n, Ts = robot.n, self.Ts
        gains = self.controller_gains()
        kind = "smc" if self.controller.startswith("smc_rbf") else self.controller
        spec = ControllerSpec(kind, rbf=self.controller.startswith("smc_rbf"), eps_s=self.eps_s,
                              gains=gains, observer_gain=self.observer_gain())
        block = (spec.build(robot, dt=Ts, saturation_factor=1.0 / self.sat_width) if Ts
                 else spec.build(robot))
        link, motor = self.disturbance_torques()
        disturbance = disturbance_pulse(n, link=link, motor=motor, t_on=self.t_on,
                                        t_off=self.t_off, dt=Ts) \
            if self.disturbance_scale else None
        start = self.start()
        at_rest = {"q": start, "dq": np.zeros(n), "theta": start, "dtheta": np.zeros(n)}
        estimator = noise = None
        if self.controller == "smc_rbf_ekf":
            sensors = self.ekf_sensors
            readings: dict[str, Any] = {
                "link_amplitude": self.noise_amplitude if "link" in sensors else None,
                "torque_amplitude": TORQUE_SENSOR_NOISE_AMPLITUDE if "torque" in sensors
                else None,
            }
            options: dict[str, Any] = {}
            if self.ekf_covariances == "physical":
                # the paper's arm with the defaults is fjctl.ekf's own default
                if not self.robot.is_paper_arm or self.ekf_link_torque is not None:
                    options = self.filter_covariances()
            elif Ts or self.ekf_covariances == "paper":
                # I per sample of the discrete filter, or (43)-(44) as printed
                options = {"covariances": PAPER_COVARIANCES}
            else:  # "per_sample" of a continuous filter: I per sample of ekf_sample_time
                m, ny = 4 * n, measurement_size(n, sensors)
                options = {"covariances": PAPER_COVARIANCES,
                           "Q": np.eye(m) / self.ekf_sample_time,
                           "R": np.eye(ny) * self.ekf_sample_time}
            model = self.filter_robot()
            if np.any(start):
                options["xhat0"] = initial_estimate(model, "new", **at_rest)
            estimator = ekf(model, "new", "paper", dt=Ts, sensors=sensors, name="ekf",
                            **options)
            noise = self._noise(n, **readings)
        elif self.feedback_noise:
            noise = self._noise(n, velocity_amplitude=self.velocity_noise)
        plant = self.plant_robot()
        trajectory = self.trajectory()
        with warnings.catch_warnings():
            # a period beyond the stable one is a result of a study, not a mistake:
            # not checked (the check linearises the loop), nor warned about
            warnings.simplefilter("ignore", SamplingPeriodWarning)
            loop = full_state_loop(robot, block, plant, trajectory, disturbance=disturbance,
                                   estimator=estimator, noise=noise, dt=Ts, check_period=False)
        overrides: dict[str, Any] = {}
        if np.any(start):
            overrides["plant"] = np.concatenate([start, np.zeros(n), start, np.zeros(n)])
        x0 = loop_x0(loop, block, trajectory, at_rest, **overrides)
        return loop, x0, {"Ts": Ts, "t_on": self.t_on, "t_off": self.t_off, "plant": plant,
                          "robot": robot, "gains": gains}


#: ``SimulationError.reason`` values of a run that diverged (a state beyond its
#: bound, or not finite); any other stop (a budget, a solver that gave up) or
#: exception is a failure.
DIVERGED_REASONS: tuple[str, ...] = ("bound", "non-finite")


def run_status(exc: BaseException) -> str:
    """The outcome of a run stopped by ``exc``: ``"diverged"`` or ``"failed"``.

    Parameters
    ----------
    exc : BaseException
        What building or simulating the run raised.

    Returns
    -------
    str
        ``"diverged"`` for a :class:`fjctl.SimulationError` whose ``reason``
        is in :data:`DIVERGED_REASONS`, ``"failed"`` otherwise.
    """
    from ..closedloop import SimulationError

    if isinstance(exc, SimulationError) and exc.reason in DIVERGED_REASONS:
        return "diverged"
    return "failed"


def scenario_gains(robot: RobotSpec, choice: str = "auto", Ts: float = 0.0,
                   margin: float = 0.2) -> Any:
    """The SMC gains of a scenario: the paper's, or designed for the robot at ``Ts``.

    Parameters
    ----------
    robot : RobotSpec
    choice : {"auto", "paper", "designed"}
        ``"auto"``: the paper's on its arm, designed on any other.
    Ts : float
        The sampling period the design is for (s).
    margin : float
        Margin of :func:`fjctl.gain_design.design_gains`.

    Returns
    -------
    PaperGains

    Raises
    ------
    ValueError
        For designed gains in a continuous run (``Ts = 0``: the design
        keeps the sampled loop's stability limit above ``Ts``), or as
        :func:`~fjctl.gain_design.design_gains`.
    """
    from ..gains import PAPER_GAINS

    if choice not in GAIN_CHOICES:
        raise ValueError(f"gains must be one of {', '.join(map(repr, GAIN_CHOICES))}, "
                         f"got {choice!r}")
    if choice == "paper" or (choice == "auto" and robot.is_paper_arm):
        return PAPER_GAINS
    if not Ts:
        raise ValueError(f"gains: {robot.label!r} needs gains designed for a sampling "
                         "period (Ts > 0), or gains = 'paper'; the paper's gains are for "
                         "its two-link arm")
    return _designed(robot, float(Ts), float(margin))


#: The gains :func:`fjctl.gain_design.design_gains` changes from the paper's.
_DESIGNED = ("B_f", "B_s", "K_d", "gamma_s")
#: The modules whose code decides the design (their text is in its cache key).
_DESIGN_CODE = ("gain_design.py", "gains.py", "smc.py", "laws.py", "rbf.py", "plant.py",
                "digital/stability.py", "digital/controllers.py", "arm_kernels.py")


def _design_key(arm: Any, Ts: float, margin: float) -> str:
    from .._cache import digest

    root = Path(__file__).resolve().parents[1]
    code = [hashlib.sha256((root / name).read_bytes()).hexdigest() for name in _DESIGN_CODE]
    model = getattr(arm.module, "INPUTS_SHA256", arm.module.__name__)
    numbers = [np.asarray(v, dtype=float).tobytes().hex()
               for v in (arm.K, arm.J, arm.parameters, arm.scale)]
    return digest(["design-v1", model, *numbers, repr(float(Ts)), repr(float(margin)), *code])


@functools.lru_cache(maxsize=32)
def _designed(robot: RobotSpec, Ts: float, margin: float) -> Any:
    """Designed gains, cached on disk: the design linearises the loop some 50 times."""
    from .._cache import cache_dir, write_once
    from ..gain_design import design_gains
    from ..gains import PAPER_GAINS

    arm = robot.build()
    path = cache_dir() / "designs" / f"{_design_key(arm, Ts, margin)[:32]}.json"
    try:
        values = json.loads(path.read_text())
        return PAPER_GAINS.replace(**{k: float(values[k]) for k in _DESIGNED})
    except FileNotFoundError:
        pass  # not designed yet
    except (OSError, ValueError, KeyError, TypeError):
        path.unlink(missing_ok=True)  # a damaged file: design again
    gains = design_gains(arm, Ts, margin=margin).gains
    write_once(path, json.dumps({k: float(np.asarray(getattr(gains, k))) for k in _DESIGNED}))
    return gains


@functools.lru_cache(maxsize=16)
def _inverse_mass_bound(robot: RobotSpec) -> float:
    from ..gains import inverse_mass_bound

    return float(inverse_mass_bound(robot.build()))


def scenario_disturbance(robot: RobotSpec) -> tuple[np.ndarray, np.ndarray]:
    """The disturbance pulse scaled to ``robot`` (see the module notes), N m.

    Parameters
    ----------
    robot : RobotSpec

    Returns
    -------
    link, motor : ndarray, shape (n,)
        ``15 sigma_paper / sigma`` on every joint, and ``5 J_i / 0.1``; the
        paper's 15 and 5 N m on its arm.
    """
    arm = robot.build()
    if robot.is_paper_arm:  # the ratios below are 1 here: the paper's numbers, exactly
        return np.full(arm.n, PAPER_DISTURBANCE[0]), np.full(arm.n, PAPER_DISTURBANCE[1])
    ratio = _inverse_mass_bound(RobotSpec()) / _inverse_mass_bound(robot)
    return (np.full(arm.n, PAPER_DISTURBANCE[0] * ratio),
            PAPER_DISTURBANCE[1] * np.asarray(arm.J, dtype=float) / _PAPER_J)

