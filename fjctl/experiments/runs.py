"""The closed-loop runs of Section 7, each built, simulated and cached once.

The tracking runs are :class:`fjctl.scenario.TrackingScenario` descriptions
(:func:`section7_scenario`), built by the builder studies and the
chattering map use.

Every run starts with the arm at rest at ``q = theta = 0`` (an equilibrium:
``G(0) = 0``, so ``Z(0) = 0``), the plant being the 20 %-perturbed arm
(:meth:`fjctl.robot.FlexibleJointRobot.perturbed`) and every controller and
estimator using the nominal one.  The desired trajectory starts elsewhere
(``q_d(0) != 0`` for (74)), so each run opens with a tracking transient.
RBF weights start at zero; the SMC's filtered ``dh_s/dt`` starts on the slow
manifold (:func:`fjctl.smc.initial_state`); SMC+DO's momentum integral
starts at ``(M + J) dq(0) = 0``.  EKFs start at the true initial state with
``P(0) = I`` and use ``Q = R = I`` (Section 7.2): every EKF here is built
with ``covariances="paper"`` (:data:`fjctl.ekf.PAPER_COVARIANCES`), not the
physical defaults of :func:`fjctl.ekf.ekf`.

Every run exists in two readings.  The continuous reading is the loop in
continuous time.  The sampled reading (``sampled=True``; key suffix
:data:`SAMPLED_SUFFIX`) builds the same run with every block discrete at
``cfg.Ts`` (:func:`fjctl.closed_loop` with ``dt=Ts``): the plant sampled
with a zero-order hold, the disturbance evaluated inside each period, the
control laws and the reference evaluated at the samples ``t_k = k Ts``, the
SMC-type controllers with the saturation factor ``1 / cfg.sat_width``, the
discrete EKFs with the paper's ``Q = R = I`` read per sample (a filter run
"in every sampling period" with ``Q = R = I`` has these covariances per
sample, not per unit time), and the noise drawn once per sample (rate
``1 / Ts``, :attr:`~fjctl.experiments.config.Section7Config.noise_rate`).
Sampled runs record every sample.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import control as ct
import numpy as np

from ..blocks import KernelSystem
from ..closedloop import SolverSettings
from ..ekf import PAPER_COVARIANCES, ekf
from ..reference import Trajectory, paper_trajectory_75
from ..robot import FlexibleJointRobot

# ControllerSpec lives in fjctl.scenario; importable from here as before
from ..scenario.controllers import ControllerSpec as ControllerSpec
from ..signals import measurement_noise
from .config import Section7Config
from .loops import loop_x0, twin_ekf_loop
from .progress import Progress, write_line
from .runner import RunCache, RunResult, run_loop

if TYPE_CHECKING:
    from ..scenario import TrackingScenario

__all__ = [
    "COVARIANCE_READINGS",
    "SAMPLED_SUFFIX",
    "EKF_VARIANTS",
    "ekf_comparison_loop",
    "ekf_comparison_run",
    "ekf_covariances",
    "section7_scenario",
    "tracking_loop",
    "tracking_run",
]

#: How the paper's "Q = I, R = I" is read: as printed for the continuous-time
#: filter (42)-(44), or per sample of a filter run once per closed-loop cycle.
COVARIANCE_READINGS = ("printed", "per_sample")

#: Suffix of the run keys of the sampled reading (``"smc_rbf_sampled"``).
SAMPLED_SUFFIX = "_sampled"

#: The EKFs of Section 7.2: (block name, state, Jacobian, legend label).
EKF_VARIANTS: tuple[tuple[str, str, str, str], ...] = (
    ("ekf_conv", "conventional", "exact", "EKF-Conventional state (38)-(40)"),
    ("ekf_new", "new", "paper", "EKF-New state (45)-(47)"),
    ("ekf_new_exact", "new", "exact", "EKF-New state, exact Jacobian of (46)"),
)

#: The EKF of the SMC+RBF+EKF controller: the paper's new-state filter with (47).
PROPOSED_EKF = ("ekf", "new", "paper")


def ekf_covariances(
    cfg: Section7Config, n: int, reading: str
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """``Q``, ``R`` of the EKFs for a reading of the paper's ``Q = R = I``, and a record.

    Parameters
    ----------
    cfg : Section7Config
        Gives ``ekf_sample_time`` for the per-sample reading.
    n : int
        Number of links.
    reading : {"printed", "per_sample"}
        ``"printed"``: ``Q = I``, ``R = I`` in (43)-(44).  ``"per_sample"``:
        ``Q = I`` and ``R = I`` per sample of period ``Ts`` of a discrete
        filter, i.e. ``Q = I / Ts`` and ``R = Ts I`` in continuous time.

    Returns
    -------
    Q : ndarray, shape (4n, 4n)
    R : ndarray, shape (2n, 2n)
    record : dict
    """
    if reading == "printed":
        return np.eye(4 * n), np.eye(2 * n), {"Q": "I", "R": "I", "P0": "I", "reading": reading}
    if reading == "per_sample":
        ts = cfg.ekf_sample_time
        return (np.eye(4 * n) / ts, np.eye(2 * n) * ts,
                {"Q": "I / Ts", "R": "I Ts", "P0": "I", "Ts_s": ts, "reading": reading})
    raise ValueError(f"reading must be one of {COVARIANCE_READINGS}, got {reading!r}")


def _common_settings(cfg: Section7Config, trajectory: str, plant_scale: float) -> dict[str, Any]:
    return {
        "trajectory": trajectory,
        "plant": {"robot": "paper_two_link", "scale_M_C_G": [plant_scale] * 3},
        "model_in_controller_and_ekf": "nominal (scale 1)",
        "initial_state": "arm at rest at q = theta = 0; RBF weights 0; "
        "SMC filter at h_s(0); SMC+DO sigma(0) = 0",
    }


def _noise(cfg: Section7Config, n: int, duration: float, sampled: bool = False) -> KernelSystem:
    if sampled:
        # one draw per sample, evaluated at the samples (see Section7Config.noise_rate);
        # one period more than the run so that its last sample has its own draw
        return measurement_noise(n, cfg.noise_amplitude, duration=duration + cfg.Ts,
                                 rate=cfg.noise_rate, seed=cfg.seed, dt=cfg.Ts)
    return measurement_noise(n, cfg.noise_amplitude, duration=duration, seed=cfg.seed)


def _noise_record(cfg: Section7Config, sampled: bool = False) -> dict[str, Any]:
    if sampled:
        return {"distribution": "uniform", "amplitude_rad": cfg.noise_amplitude,
                "on": "measured motor positions theta (not velocities)", "seed": cfg.seed,
                "sample_rate_hz": cfg.noise_rate, "between_samples": "one draw per sample"}
    return {"distribution": "uniform", "amplitude_rad": cfg.noise_amplitude,
            "on": "measured motor positions theta (not velocities)", "seed": cfg.seed,
            "sample_rate_hz": 1000.0, "between_samples": "linear interpolation"}


def _reading_record(cfg: Section7Config, sampled: bool) -> dict[str, Any]:
    """The ``settings["reading"]`` of a run."""
    if not sampled:
        return {"reading": "continuous", "dt_s": 0.0}
    return {"reading": "sampled", "dt_s": float(cfg.Ts), "sat_width": float(cfg.sat_width),
            "saturation_factor": cfg.saturation_factor, "recorded": "every sample"}


def sampled_ekf(
    cfg: Section7Config, robot: FlexibleJointRobot, state: str, jacobian: str, name: str,
) -> KernelSystem:
    """The discrete EKF of the sampled reading: ``Q = R = P(0) = I`` per sample, period ``cfg.Ts``.

    The paper's covariances (``covariances="paper"``), not the physical
    defaults of :func:`fjctl.ekf.ekf`: the reproduction runs the filter as
    printed.

    Parameters
    ----------
    cfg : Section7Config
        Gives ``Ts``.
    robot : FlexibleJointRobot
        The nominal robot.
    state, jacobian : str
        As in :func:`fjctl.ekf.ekf`.
    name : str
        Block name.

    Returns
    -------
    KernelSystem
    """
    return ekf(robot, state, jacobian, dt=cfg.Ts,  # type: ignore[arg-type]
               covariances=PAPER_COVARIANCES, name=name)


_SAMPLED_COVARIANCES = {"Q": "I per sample", "R": "I per sample", "P0": "I",
                        "reading": "per sample (discrete filter)"}


def section7_scenario(
    cfg: Section7Config,
    spec: ControllerSpec,
    *,
    with_ekf: bool = False,
    reading: str = "printed",
    sampled: bool = False,
) -> TrackingScenario:
    """The tracking run of Sections 7.1-7.3 as a :class:`~fjctl.scenario.TrackingScenario`.

    The paper's arm, trajectory (74), the plant at ``cfg.uncertainty``
    times ``M``, ``C`` and ``G``, the disturbance of ``cfg``, the paper's
    gains, and for the EKF the paper's ``Q = R = P0 = I`` in the reading
    asked for.

    Parameters
    ----------
    cfg : Section7Config
        Scenario settings.
    spec : ControllerSpec
        The controller, with the paper's gains and SMC+DO's 50 rad/s observer.
    with_ekf : bool
        SMC+RBF fed by the new-state EKF with (47) (``spec`` must be SMC+RBF).
    reading : {"printed", "per_sample"}
        The continuous EKF's reading of ``Q = R = I`` (:func:`ekf_covariances`).
    sampled : bool
        The sampled reading at ``cfg.Ts``.

    Returns
    -------
    TrackingScenario

    Raises
    ------
    ValueError
        For an EKF on another controller than SMC+RBF, an unknown reading,
        or a spec with other gains than the paper's.
    """
    from ..gains import PAPER_GAINS
    from ..scenario import TrackingScenario
    from ..scenario.tracking import PAPER_OBSERVER_GAIN

    if reading not in COVARIANCE_READINGS:
        raise ValueError(f"reading must be one of {COVARIANCE_READINGS}, got {reading!r}")
    if with_ekf and not (spec.kind == "smc" and spec.rbf):
        raise ValueError(f"with_ekf: the EKF of Section 7 feeds SMC+RBF, got {spec.label}")
    if spec.gains != PAPER_GAINS or spec.observer_gain != PAPER_OBSERVER_GAIN:
        raise ValueError(f"{spec.label}: the reproduction runs the paper's gains "
                         "(ControllerSpec's defaults)")
    controller = spec.kind if spec.kind != "smc" else (
        "smc_rbf_ekf" if with_ekf else "smc_rbf" if spec.rbf else "smc")
    t_on, t_off = cfg.disturbance_window
    return TrackingScenario(
        controller=controller, Ts=cfg.Ts if sampled else 0.0, horizon=cfg.horizon,
        eps_s=spec.eps_s, sat_width=cfg.sat_width, disturbance_link=cfg.d_link,
        disturbance_motor=cfg.d_motor, t_on=t_on, disturbance_duration=t_off - t_on,
        scale_M=cfg.uncertainty, scale_C=cfg.uncertainty, scale_G=cfg.uncertainty,
        noise_amplitude=cfg.noise_amplitude, noise_seed=cfg.seed,
        ekf_covariances="per_sample" if reading == "per_sample" and not sampled else "paper",
        ekf_sample_time=cfg.ekf_sample_time,
    )


def _check_paper_arm(robot: FlexibleJointRobot) -> None:
    """The reproduction's robot must be the paper's arm (the scenario builds that one)."""
    from ..scenario import RobotSpec

    paper = RobotSpec().build()
    same = robot.module.__name__ == paper.module.__name__ and all(
        np.array_equal(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
        for a, b in ((robot.K, paper.K), (robot.J, paper.J),
                     (robot.parameters, paper.parameters), (robot.scale, paper.scale)))
    if not same:
        raise ValueError("robot: the reproduction of Section 7 runs on the paper's two-link arm "
                         "(fjctl.models.paper_two_link()); for another robot build a "
                         "fjctl.scenario.TrackingScenario")


def tracking_loop(
    cfg: Section7Config,
    robot: FlexibleJointRobot,
    spec: ControllerSpec,
    *,
    with_ekf: bool = False,
    reading: str = "printed",
    sampled: bool = False,
) -> tuple[ct.InterconnectedSystem, np.ndarray, SolverSettings, dict[str, Any]]:
    """The diagram of a tracking run (:func:`tracking_run`), before it is simulated.

    Built by :meth:`fjctl.scenario.TrackingScenario.build` from
    :func:`section7_scenario`: the loop studies and the chattering map build.

    Parameters
    ----------
    cfg : Section7Config
        Scenario settings.
    robot : FlexibleJointRobot
        The nominal robot: the paper's arm.
    spec : ControllerSpec
        The controller.
    with_ekf : bool
        Feed the controller from the new-state EKF with (47), which sees the
        motor states with seeded position noise.
    reading : {"printed", "per_sample"}
        Covariances of the EKF (:func:`ekf_covariances`); the sampled
        reading has one, ``Q = R = I`` per sample.
    sampled : bool
        Build the sampled-data loop at ``cfg.Ts`` (module notes).

    Returns
    -------
    loop : control.InterconnectedSystem
        The closed loop on (74) with uncertainty and disturbances.
    x0 : ndarray
        Its initial state (arm at rest, the SMC filter at ``h_s(0)``).
    solver : SolverSettings
        The settings the reproduction simulates it with.
    settings : dict
        The run's JSON record.

    Raises
    ------
    ValueError
        For another robot than the paper's arm, or as :func:`section7_scenario`.
    """
    _check_paper_arm(robot)
    n = robot.n
    scenario = section7_scenario(cfg, spec, with_ekf=with_ekf, reading=reading,
                                 sampled=sampled)
    loop, x0, _ = scenario.build()
    settings = _common_settings(cfg, "(74)", cfg.uncertainty)
    settings["reading"] = _reading_record(cfg, sampled)
    settings["controller"] = spec.record(
        robot, cfg.saturation_factor if sampled and spec.kind != "spc_ffc" else None)
    settings["disturbance"] = {"d1_link_side_Nm": cfg.d_link, "d2_motor_side_Nm": cfg.d_motor,
                               "window_s": [cfg.t_on, cfg.t_off]}
    settings["scenario"] = scenario.record()
    if with_ekf and sampled:
        name, state, jac = PROPOSED_EKF
        settings["estimator"] = {"state": state, "jacobian": jac, **_SAMPLED_COVARIANCES,
                                 "xhat0": "true initial state (zeros)"}
        settings["noise"] = _noise_record(cfg, sampled=True)
        solver = cfg.solver_ekf
    elif with_ekf:
        name, state, jac = PROPOSED_EKF
        cov = ekf_covariances(cfg, n, reading)[2]
        settings["estimator"] = {"state": state, "jacobian": jac, **cov,
                                 "xhat0": "true initial state (zeros)"}
        settings["noise"] = _noise_record(cfg)
        solver = cfg.solver_ekf
    else:
        settings["estimator"] = None
        solver = cfg.solver
    return loop, x0, solver, settings


def tracking_run(
    cache: RunCache,
    cfg: Section7Config,
    robot: FlexibleJointRobot,
    spec: ControllerSpec,
    *,
    with_ekf: bool = False,
    reading: str = "printed",
    progress: Progress = write_line,
    sampled: bool = False,
) -> RunResult:
    """A tracking run on (74) with uncertainty and disturbances (Sections 7.1-7.3).

    Parameters
    ----------
    cache : RunCache
        Runs already simulated (returned from there if present).
    cfg : Section7Config
        Scenario settings.
    robot : FlexibleJointRobot
        The nominal robot.
    spec : ControllerSpec
        The controller.
    with_ekf : bool
        Feed the controller from the new-state EKF with (47) (the paper's
        SMC+RBF+EKF), which sees the motor states with seeded position noise;
        otherwise full-state feedback (Section 7.1, the baselines of 7.3).
    reading : {"printed", "per_sample"}
        Covariances of the EKF (:func:`ekf_covariances`).
    progress : callable
        Progress lines (default: standard error).
    sampled : bool
        The sampled reading at ``cfg.Ts`` (module notes); ``reading`` is
        then ignored (its EKF has ``Q = R = I`` per sample).

    Returns
    -------
    RunResult
        Key ``spec.key`` (+ ``"_ekf"``, + ``"_per_sample"``, + ``"_sampled"``).
    """
    key = spec.key + ("_ekf" if with_ekf else "")
    if sampled:
        reading = "printed"
    key += "_per_sample" if (with_ekf and reading == "per_sample") else ""
    key += SAMPLED_SUFFIX if sampled else ""
    cached = cache.get(key)
    if cached is not None:
        return cached
    loop, x0, solver, settings = tracking_loop(cfg, robot, spec, with_ekf=with_ekf,
                                               reading=reading, sampled=sampled)
    label = spec.label + ("+EKF" if with_ekf else "")
    label += " (Q, R per 1 ms sample)" if key.endswith("_per_sample") else ""
    label += f" (sampled, Ts = {cfg.Ts:g} s)" if sampled else ""
    fused = with_ekf or sampled or spec.kind not in cfg.interpreted
    return cache.put(run_loop(key, label, loop, x0, cfg.horizon, solver=solver,
                              rate=None if sampled else cfg.rate, settings=settings,
                              progress=progress, fused=fused))


def ekf_comparison_loop(
    cfg: Section7Config,
    robot: FlexibleJointRobot,
    *,
    plant_scale: float | None = None,
    variants: Sequence[tuple[str, str, str, str]] = EKF_VARIANTS,
    reading: str = "printed",
    sampled: bool = False,
) -> tuple[ct.InterconnectedSystem, np.ndarray, dict[str, Any]]:
    """The diagram of an EKF comparison run (:func:`ekf_comparison_run`), before it is simulated.

    Parameters
    ----------
    cfg : Section7Config
        Settings.
    robot : FlexibleJointRobot
        The nominal robot.
    plant_scale : float, optional
        Factor on the plant's ``M, C, G``; default ``cfg.uncertainty``.
    variants : sequence
        ``(name, state, jacobian, label)`` of the EKFs.
    reading : {"printed", "per_sample"}
        Covariances of the EKFs (:func:`ekf_covariances`).
    sampled : bool
        The sampled loop at ``cfg.Ts`` with the discrete EKFs
        (``Q = R = I`` per sample; ``reading`` ignored).

    Returns
    -------
    loop : control.InterconnectedSystem
        SMC+RBF on (75) with full-state feedback, the EKFs observing.
    x0 : ndarray
        Its initial state (arm at rest).
    covariances : dict
        The covariance record of :func:`ekf_covariances`.
    """
    scale = cfg.uncertainty if plant_scale is None else float(plant_scale)
    n = robot.n
    trajectory: Trajectory = paper_trajectory_75()
    if sampled:
        controller = ControllerSpec("smc", rbf=True).build(
            robot, dt=cfg.Ts, saturation_factor=cfg.saturation_factor)
        estimators = [sampled_ekf(cfg, robot, st, jac, name) for name, st, jac, _ in variants]
        loop = twin_ekf_loop(controller, robot.perturbed(scale, scale, scale), trajectory,
                             estimators, _noise(cfg, n, cfg.ekf_horizon, sampled=True),
                             dt=cfg.Ts)
        zeros = np.zeros(n)
        x0 = loop_x0(loop, controller, trajectory,
                     {"q": zeros, "dq": zeros, "theta": zeros, "dtheta": zeros})
        return loop, x0, dict(_SAMPLED_COVARIANCES)
    controller = ControllerSpec("smc", rbf=True).build(robot)
    Q, R, cov = ekf_covariances(cfg, n, reading)
    estimators = [
        ekf(robot, st, jac, Q=Q, R=R, covariances=PAPER_COVARIANCES,  # type: ignore[arg-type]
            name=name)
        for name, st, jac, _ in variants
    ]
    loop = twin_ekf_loop(controller, robot.perturbed(scale, scale, scale), trajectory, estimators,
                         _noise(cfg, n, cfg.ekf_horizon))
    zeros = np.zeros(n)
    x0 = loop_x0(loop, controller, trajectory,
                 {"q": zeros, "dq": zeros, "theta": zeros, "dtheta": zeros})
    return loop, x0, cov


def ekf_comparison_run(
    cache: RunCache,
    cfg: Section7Config,
    robot: FlexibleJointRobot,
    *,
    plant_scale: float | None = None,
    variants: Sequence[tuple[str, str, str, str]] = EKF_VARIANTS,
    reading: str = "printed",
    progress: Progress = write_line,
    sampled: bool = False,
) -> RunResult:
    """Section 7.2 (a): the EKFs side by side on trajectory (75).

    SMC+RBF with full-state feedback drives the plant along (75); the EKFs
    observe the same measurements (motor positions with seeded uniform
    noise of ``cfg.noise_amplitude``, exact motor velocities) and the same
    torque; none of them acts on the loop.  ``Q = R = P0 = I`` (Section
    7.2), initial estimates equal to the true initial state (the arm at
    rest), nominal model in the filters.  No disturbance falls inside the
    0.6 s trip.

    Parameters
    ----------
    cache : RunCache
        Run cache.
    cfg : Section7Config
        Settings (``ekf_horizon``, noise, seed, uncertainty).
    robot : FlexibleJointRobot
        The nominal robot.
    plant_scale : float, optional
        Factor on the plant's ``M, C, G``; default ``cfg.uncertainty``.  With
        1.0 the filters' model is exact (a sensitivity run).
    variants : sequence
        ``(name, state, jacobian, label)`` of the EKFs.
    reading : {"printed", "per_sample"}
        Covariances of the EKFs (:func:`ekf_covariances`).
    progress : callable
        Progress lines (default: standard error).
    sampled : bool
        The sampled reading at ``cfg.Ts`` (``reading`` ignored).

    Returns
    -------
    RunResult
        Key ``"ekf_twin"`` (+ ``"_scale<factor>"``, + ``"_per_sample"``, +
        ``"_sampled"``); EKF signals are named ``<ekf name>_q_hat`` etc.
    """
    scale = cfg.uncertainty if plant_scale is None else float(plant_scale)
    if sampled:
        reading = "printed"
    key = "ekf_twin" if plant_scale is None else f"ekf_twin_scale{scale:g}"
    key += "_per_sample" if reading == "per_sample" else ""
    key += SAMPLED_SUFFIX if sampled else ""
    cached = cache.get(key)
    if cached is not None:
        return cached
    loop, x0, cov = ekf_comparison_loop(cfg, robot, plant_scale=plant_scale, variants=variants,
                                        reading=reading, sampled=sampled)
    settings = _common_settings(cfg, "(75)", scale)
    settings["reading"] = _reading_record(cfg, sampled)
    settings["controller"] = ControllerSpec("smc", rbf=True).record(
        robot, cfg.saturation_factor if sampled else None)
    settings["controller"]["feedback"] = "full state (the EKFs only observe)"
    settings["disturbance"] = None
    settings["estimators"] = [
        {"name": name, "state": st, "jacobian": jac, "label": label, **cov,
         "xhat0": "true initial state (zeros)"}
        for name, st, jac, label in variants
    ]
    settings["noise"] = _noise_record(cfg, sampled)
    label = "EKF comparison" + ("" if plant_scale is None else f" (plant scale {scale:g})")
    label += " (Q, R per 1 ms sample)" if reading == "per_sample" else ""
    label += f" (sampled, Ts = {cfg.Ts:g} s)" if sampled else ""
    return cache.put(run_loop(key, label, loop, x0, cfg.ekf_horizon, solver=cfg.solver_ekf,
                              rate=None if sampled else cfg.rate, settings=settings,
                              progress=progress))
