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
a sampled one has the saturation factor ``1 / sat_width``.  The sampled EKF
has ``Q = R = P(0) = I`` per sample, the continuous one the covariances of
:func:`fjctl.ekf.physical_covariances`.

Metrics (:data:`METRICS`) use the windows of the reproduction's Table 2
(:class:`fjctl.experiments.config.Table2Criteria`, with the run's
disturbance window) and its chattering window ``[chatter_start, t_on]``.
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from .._validate import as_timebase
from .space import PARAMETERS, unknown_name_error

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_LABELS",
    "METRICS",
    "ScenarioSettings",
    "build_loop",
    "failure_fields",
    "parameter_value",
    "run_one",
]

#: Controllers of the tracking scenario.
CONTROLLERS = ("smc", "smc_rbf", "smc_rbf_ekf", "smc_do", "spc_ffc")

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

_NON_NEGATIVE_SETTINGS = ("Ts", "chatter_start", "noise_amplitude")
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
        default that of the reproduction's Table 2.
    max_wall_time : float or None
        Wall-time budget (s) of one run; None: the default of
        :class:`fjctl.closedloop.SolverSettings`.
    """

    horizon: float = 10.0
    Ts: float = 1.0e-4
    t_on: float = 5.5
    noise_amplitude: float = 1.0e-3
    rate: float = 1000.0
    chatter_start: float = 1.0
    cutoff_hz: float = 25.0
    band: float = field(default_factory=lambda: _default_band())
    max_wall_time: float | None = None

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "max_wall_time" and value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(float(value)):
                raise ValueError(f"settings.{f.name} must be a finite number, got {value!r}")
            if f.name in _NON_NEGATIVE_SETTINGS:
                if value < 0:
                    raise ValueError(f"settings.{f.name} must be >= 0, got {value!r}")
            elif not value > 0:
                raise ValueError(f"settings.{f.name} must be positive, got {value!r}")
        as_timebase(self.Ts, "settings.Ts")  # 0: continuous; else a period
        if not self.chatter_start < self.t_on < self.horizon:
            raise ValueError("settings: need chatter_start < t_on < horizon, got "
                             f"chatter_start={self.chatter_start}, t_on={self.t_on}, "
                             f"horizon={self.horizon}")

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> ScenarioSettings:
        """Settings from a mapping (a TOML table), unknown keys refused."""
        names = [f.name for f in fields(cls)]
        for key in values:
            if key not in names:
                raise unknown_name_error(key, names, "setting")
        return cls(**dict(values))

    def record(self) -> dict[str, Any]:
        """JSON description."""
        return asdict(self)


def _default_band() -> float:
    from ..experiments.config import Table2Criteria

    return float(Table2Criteria().band)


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


def failure_fields(metrics: Sequence[str], status: str, reason: str) -> dict[str, Any]:
    """The metric and outcome columns of a run that did not finish (metrics NaN).

    Parameters
    ----------
    metrics : sequence of str
        The study's metrics.
    status : {"diverged", "failed"}
        Its status.
    reason : str
        Why.

    Returns
    -------
    dict
    """
    row: dict[str, Any] = dict.fromkeys(metric_columns(metrics), math.nan)
    row.update(status=status, reason=reason, evaluations=0, solver="")
    return row


def _plant_robot(values: Mapping[str, float], settings: ScenarioSettings) -> Any:
    from ..models import paper_two_link_payload

    arm = paper_two_link_payload(parameter_value(values, "payload", settings),
                                 K=1.0e4 * parameter_value(values, "scale_K", settings),
                                 J=0.1 * parameter_value(values, "scale_J", settings))
    return arm.perturbed(*(parameter_value(values, f"scale_{m}", settings) for m in "MCG"))


def build_loop(controller: str, values: Mapping[str, float],
               settings: ScenarioSettings) -> tuple[Any, np.ndarray, dict[str, Any]]:
    """The closed loop of one run and its initial state.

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
        Arm at rest at ``q = theta = 0``; the SMC's derivative filter at
        ``h_s(0)``; RBF weights, observer and EKF estimate at zero.
    info : dict
        ``Ts``, ``t_on``, ``t_off`` and the plant robot (``"plant"``).
    """
    import fjctl

    from ..ekf import ekf, physical_covariances
    from ..experiments.loops import full_state_loop, loop_x0
    from ..experiments.runs import ControllerSpec
    from ..reference import paper_trajectory_74
    from ..signals import disturbance_pulse, measurement_noise

    if controller not in CONTROLLERS:
        raise unknown_name_error(controller, list(CONTROLLERS), "controller")
    robot = fjctl.models.paper_two_link()
    n = robot.n
    Ts = parameter_value(values, "Ts", settings)
    t_on = parameter_value(values, "t_on", settings)
    t_off = t_on + parameter_value(values, "disturbance_duration", settings)
    eps_s = parameter_value(values, "eps_s", settings)
    kind = {"smc": "smc", "smc_rbf": "smc", "smc_rbf_ekf": "smc"}.get(controller, controller)
    spec = ControllerSpec(kind, rbf=controller in ("smc_rbf", "smc_rbf_ekf"), eps_s=eps_s)
    block = (spec.build(robot, dt=Ts, saturation_factor=1.0 / parameter_value(values, "sat_width",
                                                                       settings))
             if Ts else spec.build(robot))
    scale = parameter_value(values, "disturbance_scale", settings)
    disturbance = disturbance_pulse(n, link=15.0 * scale, motor=5.0 * scale, t_on=t_on,
                                    t_off=t_off, dt=Ts)
    estimator = noise = None
    if controller == "smc_rbf_ekf":
        seed = int(values.get("noise_seed", 0))
        if Ts:
            estimator = ekf(robot, "new", "paper", dt=Ts, Q=np.eye(4 * n),
                            R=np.eye(2 * n), name="ekf")
            noise = measurement_noise(n, settings.noise_amplitude,
                                      duration=settings.horizon + Ts, rate=1.0 / Ts,
                                      seed=seed, dt=Ts)
        else:
            covariances = physical_covariances(robot, "new")
            estimator = ekf(robot, "new", "paper", Q=covariances["Q"], R=covariances["R"],
                            P0=covariances["P0"],
                            name="ekf")
            noise = measurement_noise(n, settings.noise_amplitude, duration=settings.horizon,
                                      seed=seed)
    plant = _plant_robot(values, settings)
    trajectory = paper_trajectory_74()
    with warnings.catch_warnings():
        # a period beyond the stable one is a result of the study, not a mistake
        from ..digital.stability import SamplingPeriodWarning

        warnings.simplefilter("ignore", SamplingPeriodWarning)
        loop = full_state_loop(robot, block, plant, trajectory, disturbance=disturbance,
                               estimator=estimator, noise=noise, dt=Ts)
    zeros = np.zeros(n)
    x0 = loop_x0(loop, block, trajectory, {"q": zeros, "dq": zeros, "theta": zeros,
                                           "dtheta": zeros})
    return loop, x0, {"Ts": Ts, "t_on": t_on, "t_off": t_off, "plant": plant}


def _margins(controller: str, plant: Any) -> dict[str, float]:
    if controller == "spc_ffc":
        return dict.fromkeys(MARGINS, math.nan)
    from ..gains import PAPER_GAINS, stability_conditions

    # 512 configurations bound sigma_max(M^-1) of a two-link arm (a function of
    # q[1] alone) closely; the default 2048 would cost a fifth of a run
    report = stability_conditions(PAPER_GAINS, plant, samples=512)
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
        out.update(_margins(controller, info["plant"]))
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
        The metric columns (NaN unless the run finished), ``status``
        (``"ok"``; ``"diverged"`` for a :class:`fjctl.SimulationError`: a
        state beyond its bound, a budget exhausted; ``"failed"`` for any
        other exception), ``reason`` (the exception's type and message),
        ``wall_time_s``, ``evaluations`` and ``solver``.
    """
    import fjctl

    from ..closedloop import SolverSettings

    start = time.perf_counter()
    row: dict[str, Any] = dict.fromkeys(metric_columns(metrics), math.nan)
    row.update(status="ok", reason="", evaluations=0, solver="")
    try:
        loop, x0, info = build_loop(controller, values, settings)
        # method "auto": BDF, or RK45 for the noisy EKF loop, as in the reproduction
        solver = (None if settings.max_wall_time is None
                  else SolverSettings(max_wall_time=settings.max_wall_time))
        with warnings.catch_warnings():
            # a run recorded as diverged has said why; its warnings would
            # repeat it once per run
            warnings.simplefilter("ignore", RuntimeWarning)
            resp = fjctl.simulate(loop, settings.horizon, x0,
                                  rate=None if info["Ts"] else settings.rate, solver=solver)
        row["evaluations"] = int(getattr(resp, "rhs_calls", 0) or 0)
        row["solver"] = str(resp.solver.get("method", "")) if isinstance(
            getattr(resp, "solver", None), dict) else ""
        row.update(measure(resp, info, controller, metrics, settings))
    except fjctl.SimulationError as exc:
        row.update(status="diverged", reason=f"SimulationError: {exc}")
    except Exception as exc:  # noqa: BLE001 - a study records every failure and goes on
        row.update(status="failed", reason=f"{type(exc).__name__}: {exc}")
    row["wall_time_s"] = time.perf_counter() - start
    return row
