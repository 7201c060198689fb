r"""What one run of a study simulates and measures: the Section 7 tracking scenario.

The named scenario ``"tracking"`` is the closed loop of the paper's
Sections 7.1 and 7.3 (and of 7.2 with the EKF): the nominal two-link arm of
Section 7 in the controller (and the estimator), a plant that differs from
it by the run's parameters, trajectory (74), and a rectangular disturbance
(``d1 = 15`` N m on the link side, ``d2 = 5`` N m on the motor side,
multiplied by ``disturbance_scale``, during ``[t_on, t_on +
disturbance_duration)``).  The plant is
:func:`fjctl.models.paper_two_link_payload` with the run's ``payload`` at
the tip of the last link, joint stiffness ``1e4 scale_K`` and motor inertia
``0.1 scale_J``, and its ``M``, ``C`` and ``G`` multiplied by
``scale_M``, ``scale_C`` and ``scale_G`` (:meth:`FlexibleJointRobot.perturbed`:
the scale applies to the arm with its payload).

With ``Ts > 0`` every block is discrete at ``Ts`` (:func:`fjctl.closed_loop`
with ``dt=Ts``; the disturbance acts inside each period of the sampled
plant); with ``Ts = 0`` the loop is the continuous one.  The controllers:

========================  ====================================================
``"smc"``                 SMC (22) + (27), switching gain ``eps_s``
``"smc_rbf"``             SMC + RBF (36) + (37)
``"smc_rbf_ekf"``         SMC + RBF fed by the new-state EKF (45)-(47), which
                          sees the motor positions with uniform noise of
                          ``noise_amplitude`` (seeded by ``noise_seed``)
``"smc_do"``              SMC + disturbance observer
                          (:func:`fjctl.baselines.smc_do_controller`)
``"spc_ffc"``             SPC + FFC (:func:`fjctl.baselines.spc_ffc_controller`)
========================  ====================================================

The sliding-mode controllers use the filtered ``deta`` of the reproduction;
a sampled one has the saturation factor ``1 / sat_width``.  By default the
sampled EKF has the paper's ``Q = R = P(0) = I`` per sample
(``covariances="paper"``: the scenario is the paper's, whatever the defaults
of :func:`fjctl.ekf.ekf`), the continuous one ``Q = R = P(0) = I`` as
printed in (43)-(44); the settings ``ekf_covariances = "physical"`` (the
defaults of :func:`fjctl.ekf.covariances`) and ``ekf_sensors`` (link
encoders, joint-torque sensors) change the filter.

Metrics (:data:`METRICS`) use the windows of the reproduction's Table 2
(:class:`fjctl.experiments.config.Table2Criteria`, with the run's
disturbance window) and its chattering window ``[chatter_start, t_on]``.

**Outcomes.**  Every run has one status of :data:`STATUSES`:

* ``"ok"``: it finished and kept tracking;
* ``"lost_tracking"``: it finished, but after the settle time its tracking
  error is far beyond what the same controller does on the nominal arm
  (:func:`tracking_limits`, :func:`classify`; the engine runs that nominal
  run once per controller);
* ``"diverged"``: a state beyond its bound or non-finite (a
  :class:`fjctl.SimulationError` with ``reason`` ``"bound"`` or
  ``"non-finite"``);
* ``"failed"``: any other exception (a solver that gave up, a budget that
  ran out, an error building the loop).

Every finished run records its tracking error after the settle time,
:data:`TRACKING_COLUMNS`: ``tracking_rms`` and ``tracking_peak``, the RMS
and peak of ``|q_d - q|`` over ``[settle_time, horizon]`` of the worst link,
and ``reference_rms`` and ``reference_peak``, the RMS and peak of ``q_d``
itself over that window (of the link where they are smallest).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from .._validate import as_timebase
from ..scenario.robots import RobotSpec
from ..scenario.tracking import (
    CONTROLLERS,
    DIVERGED_REASONS,
    EKF_COVARIANCES,
    GAIN_CHOICES,
    TRAJECTORY_AMPLITUDE,
    TrackingScenario,
)
from ..scenario.tracking import run_status as simulation_status  # as the map judges runs
from ..sensors import SENSORS
from .space import PARAMETERS, unknown_name_error

__all__ = [
    "CONTROLLERS",
    "CONSISTENCY_COLUMNS",
    "CONTROLLER_LABELS",
    "DIVERGED_REASONS",
    "FINISHED_STATUSES",
    "METRICS",
    "STATUSES",
    "TRACKING_COLUMNS",
    "ScenarioSettings",
    "build_loop",
    "classify",
    "failure_fields",
    "parameter_value",
    "prepare",
    "run_one",
    "simulation_status",
    "tracking_limits",
    "tracking_record",
]

#: Outcome of a run, in the order tables and plots list them: finished and
#: tracking, finished without tracking, stopped as diverging, or raised.
STATUSES: tuple[str, ...] = ("ok", "lost_tracking", "diverged", "failed")

#: The EKF consistency record of a finished run with an EKF, discrete or continuous
#: (:mod:`fjctl.consistency`): the time (s) its average normalised
#: innovation squared spent above its chi-square interval, and its median
#: NIS; NaN for runs without one.
CONSISTENCY_COLUMNS: tuple[str, ...] = ("nis_overconfident_s", "nis_median")

#: The tracking record of every finished run (see the module notes).
TRACKING_COLUMNS: tuple[str, ...] = ("tracking_rms", "tracking_peak", "reference_rms",
                                     "reference_peak")

#: The statuses of the runs that finished: their metrics and tracking record
#: are measured.
FINISHED_STATUSES: tuple[str, ...] = STATUSES[:2]

#: Their names in the paper.
CONTROLLER_LABELS = {"smc": "SMC", "smc_rbf": "SMC+RBF", "smc_rbf_ekf": "SMC+RBF+EKF",
                     "smc_do": "SMC+DO", "spc_ffc": "SPC+FFC"}

#: Metrics a study can ask for.  Per-link metrics give the columns
#: ``<name>[i]`` and the worst link, ``<name>`` (the largest value).
#: ``"margins"`` gives ``margin_51``, ``margin_57``, ``margin_58``,
#: ``margin_59``: the stability conditions of :mod:`fjctl.gains` for the
#: paper's gains, with ``sigma_max(M^-1)`` bounded over the *plant's* arm
#: (NaN for SPC+FFC, which they do not concern).
METRICS = ("rms_e", "max_deviation", "adjusting_time", "recovery_time", "tv_u", "hf_u",
           "margins")

_NON_NEGATIVE_SETTINGS = ("Ts", "chatter_start", "noise_amplitude", "settle_time")
#: Settings that name a choice, and the choices.
_CHOICE_SETTINGS: dict[str, tuple[str, ...]] = {
    "gains": GAIN_CHOICES,
    "ekf_covariances": EKF_COVARIANCES,
    "ekf_sensors": SENSORS,
}
_OPTIONAL_SETTINGS = ("max_wall_time", "settle_time", "lost_rms", "lost_peak",
                      "ekf_link_torque")
#: Settings that take one number or one per joint (None where optional).
_JOINT_SETTINGS = ("trajectory_offset", "disturbance_link", "disturbance_motor")
MARGINS = ("margin_51", "margin_57", "margin_58", "margin_59")


@dataclass(frozen=True)
class ScenarioSettings:
    """Settings of the tracking scenario shared by every run of a study.

    Parameters
    ----------
    horizon : float
        Simulated time (s).
    Ts : float
        Sampling period (s) of the runs that do not vary ``Ts``; 0 is
        continuous time.
    t_on : float
        Onset of the disturbance (s) of the runs that do not vary it.
    noise_amplitude : float
        Amplitude (rad) of the uniform noise on the EKF's measured motor
        positions (Section 7.2: 1e-3).
    rate : float
        Output rate (Hz) of a continuous run; a sampled run records every sample.
    chatter_start : float
        Start (s) of the chattering window ``[chatter_start, t_on]``.
    cutoff_hz : float
        Cutoff of the high-frequency power share (Hz).
    band : float
        Half-width (rad) of the band of the adjusting and recovery times;
        default that of the reproduction's Table 2, 2 % of the amplitude of
        (74).
    max_wall_time : float or None
        Wall-time budget (s) of one run; None: the default of
        :class:`fjctl.closedloop.SolverSettings`.
    settle_time : float or None
        End (s) of the initial transient from the arm at rest: the tracking
        record (:data:`TRACKING_COLUMNS`) and the ``"lost_tracking"``
        outcome use ``[settle_time, horizon]``.  None: ``chatter_start``
        (the chattering window also starts after the transient).
    lost_factor : float
        A finished run has lost tracking when its tracking RMS (or peak)
        exceeds ``lost_factor`` times that of the same controller's nominal
        run *and* the floor ``lost_rms`` (``lost_peak``).  Default 10: an
        order of magnitude worse than the controller does on the nominal arm.
        At least 1 (a run as good as the nominal one has not lost tracking).
    lost_rms : float or None
        Floor (rad) of the RMS limit, positive.  None: the RMS of the
        reference ``q_d`` itself over the window (about ``1 / (5 pi sqrt 2)``
        = 0.045 rad for trajectory (74), whose amplitude is ``1 / (5 pi)``):
        an error RMS above it is worse than an arm held still at ``q = 0``.
    lost_peak : float or None
        Floor (rad) of the peak limit, positive.  None: the peak of
        ``|q_d|`` over the window (``1 / (5 pi)`` = 0.064 rad for (74) over a
        window of a period or more): an error larger than the reference's
        whole excursion from ``q = 0``.
    ekf_covariances : {"paper", "per_sample", "physical"}
        The covariances of the ``"smc_rbf_ekf"`` controller's filter:
        ``"paper"`` (default, the paper's scenario) gives the sampled filter
        the paper's ``Q = R = P0 = I`` per sample and the continuous one
        the same as printed in (43)-(44); ``"per_sample"`` gives a
        continuous filter ``Q = I / 1 ms``, ``R = 1 ms I`` (the sampled
        one as ``"paper"``); ``"physical"`` gives both the defaults of
        :func:`fjctl.ekf.covariances` (from the stated model uncertainty
        and sensors).
    ekf_sensors : {"motor", "motor+torque", "motor+link"}
        The filter's measurement model (:data:`fjctl.sensors.SENSORS`); the
        link encoders read with the motor encoders' noise
        (``noise_amplitude``), the torque sensors with
        :data:`fjctl.ekf.TORQUE_SENSOR_NOISE_AMPLITUDE`.
    ekf_link_torque : float or None
        Standard deviation (N m) of the unmodelled link torque the
        ``"physical"`` filter expects (:class:`fjctl.scenario.TrackingScenario`);
        None (default): the pulse's, 15 N m on the paper's arm.  A study
        whose plants carry a payload states the payload's torques here.
    ekf_stiffness : float
        The filter's joint stiffness, times the nominal robot's
        (:class:`fjctl.scenario.TrackingScenario`); 1 by default.
    robot : RobotSpec
        The robot (:class:`fjctl.scenario.RobotSpec`; a spec file's
        ``[robot]`` table); default the paper's arm.
    gains : {"auto", "paper", "designed"}
        The SMC gains: ``"auto"`` the paper's on its arm and
        :func:`fjctl.gain_design.design_gains` at the run's ``Ts`` on any
        other (:func:`fjctl.scenario.scenario_gains`).
    gain_margin : float
        The margin of that design (0.2 by default, a design choice).
    trajectory_offset : float or sequence of float
        The configuration (rad) trajectory (74) moves about on every joint,
        and the arm's start (:class:`fjctl.scenario.TrackingScenario`).
    disturbance_link, disturbance_motor : float, sequence of float or None
        The pulse's torques (N m); None scales the paper's 15 and 5 N m to
        the arm (:func:`fjctl.scenario.scenario_disturbance`).

    Raises
    ------
    ValueError
        For a setting that is not a finite number (or None where allowed), a
        negative ``Ts``, ``chatter_start``, ``noise_amplitude`` or
        ``settle_time``, another setting that is not positive, a
        ``lost_factor`` below 1, windows out of order (``chatter_start <
        t_on < horizon``) or a settle time at or after the horizon; each
        message names the setting; ``ekf_covariances`` or ``ekf_sensors``
        not one of its choices.
    """

    horizon: float = 10.0
    Ts: float = 1.0e-4
    t_on: float = 5.5
    noise_amplitude: float = 1.0e-3
    rate: float = 1000.0
    chatter_start: float = 1.0
    cutoff_hz: float = 25.0
    band: float = 0.02 * TRAJECTORY_AMPLITUDE
    max_wall_time: float | None = None
    settle_time: float | None = None
    lost_factor: float = 10.0
    lost_rms: float | None = None
    lost_peak: float | None = None
    ekf_covariances: str = "paper"
    ekf_sensors: str = "motor"
    ekf_link_torque: float | None = None
    ekf_stiffness: float = 1.0
    robot: RobotSpec = field(default_factory=RobotSpec)
    gains: str = "auto"
    gain_margin: float = 0.2
    trajectory_offset: float | tuple[float, ...] = 0.0
    disturbance_link: float | tuple[float, ...] | None = None
    disturbance_motor: float | tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if isinstance(self.robot, Mapping):
            object.__setattr__(self, "robot", RobotSpec.from_mapping(self.robot))
        if not isinstance(self.robot, RobotSpec):
            raise ValueError(f"settings.robot must be a RobotSpec or a table, got "
                             f"{type(self.robot).__name__}")
        for name in _JOINT_SETTINGS:
            object.__setattr__(self, name, _joint_setting(getattr(self, name), name))
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "robot" or f.name in _JOINT_SETTINGS:
                continue
            if f.name in _OPTIONAL_SETTINGS and value is None:
                continue
            if f.name in _CHOICE_SETTINGS:
                if not isinstance(value, str) or value not in _CHOICE_SETTINGS[f.name]:
                    raise ValueError(f"settings.{f.name} must be one of "
                                     f"{', '.join(map(repr, _CHOICE_SETTINGS[f.name]))}, "
                                     f"got {value!r}")
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(float(value)):
                raise ValueError(f"settings.{f.name} must be a finite number, got {value!r}")
            if f.name in _NON_NEGATIVE_SETTINGS:
                if value < 0:
                    raise ValueError(f"settings.{f.name} must be >= 0, got {value!r}")
            elif not value > 0:
                raise ValueError(f"settings.{f.name} must be positive, got {value!r}")
        if self.lost_factor < 1:
            raise ValueError(f"settings.lost_factor must be >= 1 (a run as good as the nominal "
                             f"one has not lost tracking), got {self.lost_factor!r}")
        as_timebase(self.Ts, "settings.Ts")  # 0: continuous; else a period
        if not self.chatter_start < self.t_on < self.horizon:
            raise ValueError("settings: need chatter_start < t_on < horizon, got "
                             f"chatter_start={self.chatter_start}, t_on={self.t_on}, "
                             f"horizon={self.horizon}")
        if not self.settle < self.horizon:
            raise ValueError(f"settings.settle_time must be before the horizon = "
                             f"{self.horizon} s, got {self.settle}")

    @property
    def settle(self) -> float:
        """The settle time in effect (s): ``settle_time``, or ``chatter_start`` when None."""
        return float(self.chatter_start if self.settle_time is None else self.settle_time)

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any],
                     robot: Mapping[str, Any] | RobotSpec | None = None,
                     base: Any = None) -> ScenarioSettings:
        """Settings from a mapping (a TOML table), unknown keys refused.

        Parameters
        ----------
        values : mapping
            Setting names (the fields above) to values; the others keep
            their defaults.
        robot : mapping or RobotSpec, optional
            The robot (a spec file's ``[robot]`` table).
        base : path, optional
            Directory a relative URDF path of ``robot`` is read against.

        Returns
        -------
        ScenarioSettings

        Raises
        ------
        ValueError
            For an unknown name (the message lists close matches) or a bad
            value (the message names the setting).
        """
        names = [f.name for f in fields(cls) if f.name != "robot"]
        for key in values:
            if key not in names:
                raise unknown_name_error(key, names, "setting")
        data = dict(values)
        if isinstance(robot, Mapping):
            data["robot"] = RobotSpec.from_mapping(robot, base)
        elif robot is not None:
            data["robot"] = robot
        return cls(**data)

    def record(self) -> dict[str, Any]:
        """JSON description (the robot's by :meth:`RobotSpec.record`)."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "robot"}
        out = {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
        out["robot"] = self.robot.record()
        return out


def _joint_setting(value: Any, name: str) -> Any:
    """One finite number or a non-empty list of them (as a tuple); None where optional."""
    if value is None and name != "trajectory_offset":
        return None
    items = list(value) if isinstance(value, (list, tuple)) else [value]
    if not items or any(isinstance(v, bool) or not isinstance(v, (int, float))
                        or not math.isfinite(float(v)) for v in items):
        raise ValueError(f"settings.{name} must be a finite number or a list of them (one "
                         f"per joint), got {value!r}")
    return tuple(float(v) for v in items) if isinstance(value, (list, tuple)) \
        else float(items[0])


def parameter_value(values: Mapping[str, float], name: str,
                    settings: ScenarioSettings) -> float:
    """The run's value of a parameter: varied, or the setting, or the parameter's default.

    Parameters
    ----------
    values : mapping
        The parameters the run varies.
    name : str
        A key of :data:`fjctl.studies.PARAMETERS`.
    settings : ScenarioSettings
        Gives ``Ts`` and ``t_on`` when the run does not vary them.

    Returns
    -------
    float
        (An int for the integer parameter ``noise_seed``.)
    """
    parameter = PARAMETERS[name]
    if name in values:
        value = values[name]
    elif name in ("Ts", "t_on"):
        value = getattr(settings, name)
    else:
        value = parameter.default
    return int(value) if parameter.integer else float(value)


def failure_fields(metrics: Sequence[str], status: str, reason: str,
                   n: int = 2) -> dict[str, Any]:
    """The metric and outcome columns of a run that did not finish (metrics NaN).

    Parameters
    ----------
    metrics : sequence of str
        The study's metrics.
    status : {"diverged", "failed"}
        Its status.
    reason : str
        Why.
    n : int
        Number of joints of the study's robot (of the per-link columns).

    Returns
    -------
    dict
        The metric columns, :data:`TRACKING_COLUMNS` and
        :data:`CONSISTENCY_COLUMNS`, NaN, and the outcome.
    """
    row: dict[str, Any] = dict.fromkeys(
        [*metric_columns(metrics, n), *TRACKING_COLUMNS, *CONSISTENCY_COLUMNS], math.nan)
    row.update(status=status, reason=reason, evaluations=0, solver="")
    return row


def tracking_record(resp: Any, settings: ScenarioSettings) -> dict[str, float]:
    """:data:`TRACKING_COLUMNS` of a finished run, over ``[settings.settle, horizon]``.

    Parameters
    ----------
    resp : control.TimeResponseData
        The run's response, with the signals ``qd`` and ``q``.
    settings : ScenarioSettings
        Give the window.

    Returns
    -------
    dict
        ``tracking_rms`` and ``tracking_peak`` (rad) of ``|q_d - q|``, of
        the worst link (each the largest over the links); ``reference_rms``
        and ``reference_peak`` (rad) of ``q_d - trajectory_offset``, each
        the smallest over the links.  RMS by the trapezoidal rule (:func:`fjctl.metrics.rms`);
        peaks over the samples in the window and the values at its ends
        (linearly interpolated, as the RMS takes them).
    """
    import fjctl
    from fjctl import metrics as fm

    t = np.asarray(resp.time, dtype=float)
    qd = np.atleast_2d(fjctl.signal(resp, "qd")).T
    e = qd - np.atleast_2d(fjctl.signal(resp, "q")).T
    # the reference's excursion from the configuration it moves about
    excursion = qd - np.asarray(settings.trajectory_offset, dtype=float)
    start, stop = settings.settle, settings.horizon
    return {
        "tracking_rms": float(np.max(fm.rms(t, e, start, stop))),
        "tracking_peak": float(np.max(_window_peak(t, e, start, stop))),
        "reference_rms": float(np.min(fm.rms(t, excursion, start, stop))),
        "reference_peak": float(np.min(_window_peak(t, excursion, start, stop))),
    }


def joint_count(settings: ScenarioSettings) -> int:
    """The number of joints of the study's robot; 2 when it cannot be built.

    A robot that cannot be built fails every run, each with the reason;
    the count only sizes the NaN columns of those rows.
    """
    try:
        return int(settings.robot.build().n)
    except Exception:  # noqa: BLE001 - the run that builds it records the error
        return 2


def _window_peak(t: np.ndarray, x: np.ndarray, start: float, stop: float) -> np.ndarray:
    """Per column of ``x`` (shape (N, n)), the largest ``|x|`` over ``[start, stop]``."""
    inside = np.abs(x[(t >= start) & (t <= stop)])
    ends = np.abs(np.array([[np.interp(b, t, col) for col in x.T] for b in (start, stop)]))
    return np.max(np.vstack([inside, ends]), axis=0)


def _finished(row: Mapping[str, Any]) -> bool:
    """Whether a row is of a run that finished with a tracking record (errors not NaN)."""
    if str(row.get("status")) not in FINISHED_STATUSES:
        return False
    try:
        return not any(math.isnan(float(row[c])) for c in ("tracking_rms", "tracking_peak"))
    except (KeyError, TypeError, ValueError):
        return False


def tracking_limits(nominal: Mapping[str, Any] | None, settings: ScenarioSettings,
                    row: Mapping[str, Any]) -> tuple[float, float]:
    """The limits ``(rms, peak)`` (rad) beyond which a finished run has lost tracking.

    ``rms_limit = max(lost_factor * nominal tracking_rms, lost_rms)`` and
    ``peak_limit = max(lost_factor * nominal tracking_peak, lost_peak)``,
    the floors defaulting to the reference's own RMS and peak over the
    window (``row``'s ``reference_rms``, ``reference_peak``): see
    :class:`ScenarioSettings`.

    Parameters
    ----------
    nominal : mapping or None
        The same controller's nominal run (every parameter at its default):
        its row.  None, or a nominal run that did not finish (or has no
        finite tracking record), leaves the floors alone as the limits.
    settings : ScenarioSettings
        ``lost_factor``, ``lost_rms``, ``lost_peak``.
    row : mapping
        The run's row (for the default floors).

    Returns
    -------
    (float, float)
        NaN where the floor is the default and ``row`` has no finite
        reference record.
    """
    rms_limit = float(settings.lost_rms if settings.lost_rms is not None
                      else row.get("reference_rms", math.nan))
    peak_limit = float(settings.lost_peak if settings.lost_peak is not None
                       else row.get("reference_peak", math.nan))
    if not math.isfinite(rms_limit):
        rms_limit = math.nan
    if not math.isfinite(peak_limit):
        peak_limit = math.nan
    if nominal is not None and _finished(nominal):
        nominal_rms, nominal_peak = float(nominal["tracking_rms"]), float(nominal["tracking_peak"])
        if math.isfinite(nominal_rms) and not math.isnan(rms_limit):
            rms_limit = max(rms_limit, settings.lost_factor * nominal_rms)
        if math.isfinite(nominal_peak) and not math.isnan(peak_limit):
            peak_limit = max(peak_limit, settings.lost_factor * nominal_peak)
    return rms_limit, peak_limit


def classify(row: dict[str, Any], nominal: Mapping[str, Any] | None,
             settings: ScenarioSettings) -> dict[str, Any]:
    """Mark a finished run ``"lost_tracking"`` if its tracking error is beyond the limits.

    A finished run (status ``"ok"`` or ``"lost_tracking"``, with a tracking
    record) is ``"lost_tracking"`` when ``tracking_rms > rms_limit`` or
    ``tracking_peak > peak_limit`` (:func:`tracking_limits`; an infinite
    error is beyond any limit), and ``"ok"`` otherwise: a row marked
    before is judged again.  The status of a run that did not finish, or
    whose limits are NaN (default floors without a reference record), is
    left alone.

    Parameters
    ----------
    row : dict
        A run's row (changed in place); ``rms_limit`` and ``peak_limit``
        are set on every row (NaN for a run that did not finish, or
        without a tracking record, whose status is left alone).
    nominal : mapping or None
        The same controller's nominal run.
    settings : ScenarioSettings
        The study's settings.

    Returns
    -------
    dict
        ``row``.
    """
    if not _finished(row):
        row.update(rms_limit=math.nan, peak_limit=math.nan)
        return row
    rms_limit, peak_limit = tracking_limits(nominal, settings, row)
    row.update(rms_limit=rms_limit, peak_limit=peak_limit)
    if math.isnan(rms_limit) or math.isnan(peak_limit):
        return row  # no reference record to set the floors: nothing to judge against
    over = []
    if float(row["tracking_rms"]) > rms_limit:
        over.append(f"RMS {row['tracking_rms']:.3g} rad > {rms_limit:.3g} rad")
    if float(row["tracking_peak"]) > peak_limit:
        over.append(f"peak {row['tracking_peak']:.3g} rad > {peak_limit:.3g} rad")
    if over:
        row.update(status="lost_tracking",
                   reason=f"lost tracking after t = {settings.settle:g} s: " + ", ".join(over))
    elif row["status"] == "lost_tracking":
        row.update(status="ok", reason="")
    return row


def scenario_for(controller: str, values: Mapping[str, float],
                 settings: ScenarioSettings) -> TrackingScenario:
    """The description of one run: the study's settings with the run's parameters.

    Parameters
    ----------
    controller : str
        One of :data:`CONTROLLERS`.
    values : mapping
        The run's parameters (:attr:`fjctl.studies.space.Run.values`).
    settings : ScenarioSettings
        The study's settings.

    Returns
    -------
    fjctl.scenario.TrackingScenario
    """
    if controller not in CONTROLLERS:
        raise unknown_name_error(controller, list(CONTROLLERS), "controller")
    varied: dict[str, Any] = {name: parameter_value(values, name, settings) for name in (
        "Ts", "t_on", "disturbance_duration", "disturbance_scale", "eps_s", "sat_width",
        "scale_M", "scale_C", "scale_G", "scale_K", "scale_J", "payload")}
    return TrackingScenario(
        robot=settings.robot, controller=controller, horizon=settings.horizon,
        gains=settings.gains, gain_margin=settings.gain_margin,
        offset=settings.trajectory_offset, disturbance_link=settings.disturbance_link,
        disturbance_motor=settings.disturbance_motor, noise_amplitude=settings.noise_amplitude,
        noise_seed=int(values.get("noise_seed", 0)), ekf_covariances=settings.ekf_covariances,
        ekf_sensors=settings.ekf_sensors, ekf_stiffness=settings.ekf_stiffness,
        ekf_link_torque=settings.ekf_link_torque, **varied)


def prepare(settings: ScenarioSettings, runs: Sequence[Any]) -> None:
    """Build the study's robot and design its gains once, before the workers start.

    The derived model and the designed gains are cached on disk
    (:func:`fjctl.scenario.scenario_gains`), so the workers load them
    instead of each deriving and designing at once.  A robot or a design
    that fails is left to the runs, which record the error.

    Parameters
    ----------
    settings : ScenarioSettings
    runs : sequence of Run
        The study's runs (their ``Ts`` values).  At most 8 distinct periods
        are designed here, a grid's; a study that draws ``Ts`` from a
        distribution has one per run, which its runs design (and cache).
    """
    from ..scenario import scenario_gains

    try:
        settings.robot.build()
        periods = sorted({parameter_value(dict(run.values), "Ts", settings) for run in runs})
        if settings.gains == "paper" or (settings.gains == "auto"
                                         and settings.robot.is_paper_arm):
            return
        for Ts in periods[:8]:
            if Ts > 0:
                scenario_gains(settings.robot, settings.gains, Ts, settings.gain_margin)
    except Exception:  # noqa: BLE001 - every run that meets the error records it
        return


def build_loop(controller: str, values: Mapping[str, float],
               settings: ScenarioSettings) -> tuple[Any, np.ndarray, dict[str, Any]]:
    """The closed loop of one run and its initial state (:func:`scenario_for`, built).

    Parameters
    ----------
    controller : str
        One of :data:`CONTROLLERS`.
    values : mapping
        The run's parameters (:attr:`fjctl.studies.space.Run.values`).
    settings : ScenarioSettings
        The study's settings.

    Returns
    -------
    loop : control.InterconnectedSystem
    x0 : ndarray
        Arm at rest at ``q = theta = trajectory_offset`` (0 on the paper's
        arm); the SMC's derivative filter at ``h_s(0)``; RBF weights and
        observer at zero; the EKF estimate at the start.
    info : dict
        ``Ts``, ``t_on``, ``t_off``, the plant robot (``"plant"``), the
        nominal robot (``"robot"``) and the SMC gains (``"gains"``).
    """
    return scenario_for(controller, values, settings).build()


def _margins(controller: str, plant: Any, gains: Any) -> dict[str, float]:
    if controller == "spc_ffc":
        return dict.fromkeys(MARGINS, math.nan)
    from ..gains import stability_conditions

    # 512 configurations bound sigma_max(M^-1) of a two-link arm (a function of
    # q[1] alone) closely, where the default 2048 would cost a fifth of a run;
    # a longer chain keeps the default
    report = stability_conditions(gains, plant, samples=512 if plant.n == 2 else 2048)
    return {f"margin_{k}": float(v) for k, v in report.margins.items()}


def _per_link(name: str, values: Any) -> dict[str, float]:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    out = {f"{name}[{i}]": float(v) for i, v in enumerate(arr)}
    out[name] = float(np.max(arr))
    return out


def metric_columns(metrics: Sequence[str], n: int = 2) -> list[str]:
    """The table columns the ``metrics`` give, for an ``n``-link arm."""
    cols: list[str] = []
    for m in metrics:
        if m == "margins":
            cols.extend(MARGINS)
        else:
            cols.extend([*(f"{m}[{i}]" for i in range(n)), m])
    return cols


def measure(resp: Any, info: Mapping[str, Any], controller: str, metrics: Sequence[str],
            settings: ScenarioSettings) -> dict[str, float]:
    """The ``metrics`` of a finished run."""
    import fjctl
    from fjctl import metrics as fm

    t = np.asarray(resp.time, dtype=float)
    e = (fjctl.signal(resp, "qd") - fjctl.signal(resp, "q")).T
    t_on, t_off, horizon = info["t_on"], info["t_off"], settings.horizon
    out: dict[str, float] = {}
    if "rms_e" in metrics:
        out.update(_per_link("rms_e", fm.rms(t, e, 0.0, horizon)))
    if "max_deviation" in metrics:
        out.update(_per_link("max_deviation",
                             fm.maximum_deviation(t, e, t_on, min(t_off + 1.0, horizon))))
    if "adjusting_time" in metrics:
        out.update(_per_link("adjusting_time",
                             fm.adjusting_time(t, e, settings.band, 0.0, t_stop=t_on)))
    if "recovery_time" in metrics:
        out.update(_per_link("recovery_time",
                             fm.recovery_time(t, e, t_on, settings.band,
                                              t_stop=min(t_off, horizon))))
    if "tv_u" in metrics or "hf_u" in metrics:
        u = fjctl.signal(resp, "u").T
        chatter = fm.chattering_measures(t, u, settings.cutoff_hz,
                                         t_start=settings.chatter_start, t_stop=t_on)
        if "tv_u" in metrics:
            out.update(_per_link("tv_u", chatter.total_variation_rate))
        if "hf_u" in metrics:
            out.update(_per_link("hf_u", chatter.high_frequency_power_share))
    if "margins" in metrics:
        out.update(_margins(controller, info["plant"], info["gains"]))
    return out


def run_one(controller: str, values: Mapping[str, float], settings: ScenarioSettings,
            metrics: Sequence[str]) -> dict[str, Any]:
    """Simulate and measure one run; a failure is recorded, never raised.

    Parameters
    ----------
    controller : str
        One of :data:`CONTROLLERS`.
    values : mapping
        The run's parameters.
    settings : ScenarioSettings
        The study's settings.
    metrics : sequence of str
        Names from :data:`METRICS`.

    Returns
    -------
    dict
        The metric columns, :data:`TRACKING_COLUMNS` and
        :data:`CONSISTENCY_COLUMNS` (NaN unless the run
        finished), ``status`` (``"ok"`` for a finished run, which
        :func:`classify` may mark ``"lost_tracking"`` against the nominal
        run; ``"diverged"`` for a :class:`fjctl.SimulationError` of
        :data:`DIVERGED_REASONS`: a state beyond its bound or non-finite;
        ``"failed"`` for any other exception, a budget exhausted or a solver
        that gave up included), ``reason`` (the exception's type and
        message), ``wall_time_s``, ``evaluations`` and ``solver``.
    """
    import fjctl

    from ..closedloop import SolverSettings

    start = time.perf_counter()
    row = failure_fields(metrics, "ok", "", joint_count(settings))
    try:
        # method "auto": BDF, or RK45 for the noisy EKF loop, as in the reproduction
        solver = (None if settings.max_wall_time is None
                  else SolverSettings(max_wall_time=settings.max_wall_time))
        # quiet: a diverged run has said why in its reason, and the EKF's
        # consistency is a column of the table, not a warning per run
        resp, _, info = scenario_for(controller, values, settings).simulate(
            rate=settings.rate, solver=solver)
        row["evaluations"] = int(getattr(resp, "rhs_calls", 0) or 0)
        row["solver"] = str(resp.solver.get("method", "")) if isinstance(
            getattr(resp, "solver", None), dict) else ""
        row.update(measure(resp, info, controller, metrics, settings))
        row.update(tracking_record(resp, settings))
        for record in (getattr(resp, "consistency", None) or {}).values():
            row.update(nis_overconfident_s=float(record["overconfident_time_s"]),
                       nis_median=float(record["median_nis"]))
    except fjctl.SimulationError as exc:
        row.update(status=simulation_status(exc), reason=f"SimulationError: {exc}")
    except Exception as exc:  # noqa: BLE001 - a study records every failure and goes on
        row.update(status="failed", reason=f"{type(exc).__name__}: {exc}")
    row["wall_time_s"] = time.perf_counter() - start
    return row
