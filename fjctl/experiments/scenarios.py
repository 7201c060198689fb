"""The three scenarios of the paper's Section 7, one function each.

* :func:`scenario_7_1` -- SMC with ``eps_s`` in {10, 40, 50} and SMC+RBF at
  ``eps_s = 10``, full-state feedback (Figures 4-7);
* :func:`scenario_7_2` -- (a) the conventional-state and new-state EKFs on
  the same measurements (Figures 8-9, Table 1, computation period);
  (b) SMC+RBF+EKF against SMC+RBF (Figures 10-11);
* :func:`scenario_7_3` -- SMC+RBF+EKF against SMC+DO and SPC+FFC
  (Figures 12-15, Table 2).

Common setting (Section 7): the two-link arm with ``K = 1e4``, ``J = 0.1``;
the plant's ``M``, ``C``, ``G`` are 20 % larger than the model the
controllers and EKFs use (:meth:`~fjctl.robot.FlexibleJointRobot.perturbed`,
"Delta M, Delta C, Delta G set as 20 % of M, C, G"); ``d1 = 15`` N m on the
link side and ``d2 = 5`` N m on the motor side during 5.5-6.5 s (the paper
says "to the slow subsystem" and "to the fast subsystem"); the gains of
Section 7 (:data:`fjctl.gains.PAPER_GAINS`); ``sat = atan`` with factor 1;
the arm starts at rest at the origin.  Choices the paper leaves open are
listed in each function's notes and recorded in every run's ``settings``.
Each function takes a :class:`~fjctl.experiments.runner.RunCache` so that
runs shared between scenarios are simulated once.

Each function evaluates one reading: ``sampled=False`` the loop in
continuous time, ``sampled=True`` the same runs in sampled data at
``config.Ts`` (:mod:`fjctl.experiments.runs`).  A sampled scenario keeps
the run names of the continuous one (``"smc_rbf"``, ``"smc_eps10"`` ...)
for the runs whose cache keys end in ``"_sampled"``, so that the claim
functions read both alike; its ``reading`` attribute says which it is.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..ekf import covariance_matrix
from ..models import paper_two_link
from ..robot import FlexibleJointRobot
from .analysis import (
    chattering,
    estimation_rms,
    lumped_model_error,
    post_hoc_surfaces,
    table2_criteria,
    tracking_rms,
)
from .config import Section7Config
from .progress import Progress, write_line
from .runner import RunCache, RunResult
from .runs import EKF_VARIANTS, SAMPLED_SUFFIX, ControllerSpec, ekf_comparison_run, tracking_run
from .timing import time_ekf_evaluations

__all__ = [
    "READINGS",
    "ekf_timing",
    "Scenario71",
    "Scenario72",
    "Scenario73",
    "scenario_7_1",
    "scenario_7_2",
    "scenario_7_3",
]


#: The two readings of every claim: the loop in continuous time, and in sampled data.
READINGS = ("continuous", "sampled")


def _reading(sampled: bool) -> str:
    return READINGS[1] if sampled else READINGS[0]


def _setup(
    quick: bool, config: Section7Config | None, cache: RunCache | None
) -> tuple[Section7Config, RunCache, FlexibleJointRobot]:
    cfg = config if config is not None else (Section7Config.quick() if quick else Section7Config())
    return cfg, (cache if cache is not None else RunCache()), paper_two_link()


def _tracking_metrics(run: RunResult, cfg: Section7Config) -> dict[str, Any]:
    window = cfg.criteria.windows(cfg.t_on, cfg.t_off, run.horizon)["maximum_deviation"]
    mask = (run.time >= window[0]) & (run.time <= window[1])
    peak = np.abs(run.error()[mask]).max(axis=0)
    return {
        "rms": tracking_rms(run),
        "rms_before_disturbance": tracking_rms(run, cfg.before_disturbance),
        "disturbance_peak": {"per_link": [float(v) for v in peak], "window_s": window},
        "chattering_u": chattering(run, "u", cfg.chattering, cfg.hf_cutoff_hz),
        "chattering_u_whole_run": chattering(run, "u", (0.0, run.horizon), cfg.hf_cutoff_hz),
    }


@dataclass
class Scenario71:
    """Results of Section 7.1 (Figures 4-7).

    Attributes
    ----------
    config : Section7Config
        The settings.
    runs : dict of str to RunResult
        ``"smc_eps10"``, ``"smc_eps40"``, ``"smc_eps50"``, ``"smc_rbf"``.
    metrics : dict
        Per run: tracking RMS on the whole run and on ``[settle_time, t_on]``
        (rad), chattering of ``u`` (total variation rate in N m/s,
        high-frequency power share above ``hf_cutoff_hz``) on the chattering
        window and on the whole run; for SMC+RBF also statistics of the RBF
        torque compensation ``(M + J) delta_hat_s`` (Figure 7).
    model_error : ndarray, shape (n, N)
        The torque the compensation would have to supply for the 20 % model
        error along SMC+RBF's motion (N m; see
        :func:`~fjctl.experiments.analysis.lumped_model_error`).
    reading : {"continuous", "sampled"}
        Which loop the runs simulate.
    """

    config: Section7Config
    runs: dict[str, RunResult]
    metrics: dict[str, Any] = field(default_factory=dict)
    model_error: np.ndarray | None = None
    reading: str = "continuous"

    def record(self) -> dict[str, Any]:
        """JSON-serialisable numbers (no signals)."""
        return {"reading": self.reading, "runs": [r.key for r in self.runs.values()],
                "metrics": self.metrics}


def scenario_7_1(
    quick: bool = False,
    *,
    config: Section7Config | None = None,
    cache: RunCache | None = None,
    progress: Progress = write_line,
    sampled: bool = False,
) -> Scenario71:
    """Section 7.1: SMC at three switching gains against SMC+RBF, full-state feedback.

    Parameters
    ----------
    quick : bool
        Use :meth:`Section7Config.quick` (3 s runs, disturbance 1.5-2.0 s).
    config : Section7Config, optional
        Explicit settings (overrides ``quick``).
    cache : RunCache, optional
        Shared runs.
    progress : callable
        Progress lines (default: standard error).
    sampled : bool
        The sampled reading (every block discrete at ``config.Ts``).

    Returns
    -------
    Scenario71

    Notes
    -----
    Choices the paper leaves open: the plant is the 20 %-heavier arm and
    the controllers use the nominal model (DESIGN item 3); ``d1`` enters on
    the link side, ``d2`` on the motor side (item 2); ``sat = atan`` with
    saturation factor 1 (item 4); ``deta`` by a 1 ms filtered derivative of
    ``h_s`` started on the slow manifold (item 1); arm at rest at the
    origin, RBF weights zero, horizon 10 s (item 5).  Chattering is measured
    on ``u`` by its total variation rate and its power share above 25 Hz,
    on ``[settle_time, t_on]`` (after the initial transient, before the
    disturbance) -- the paper judges it by eye.
    """
    cfg, cache, robot = _setup(quick, config, cache)
    progress("Section 7.1: SMC (eps_s = " + ", ".join(f"{e:g}" for e in cfg.eps_s_values)
             + ") and SMC+RBF (eps_s = 10), full-state feedback, trajectory (74)"
             + _header(cfg, sampled))
    specs = [ControllerSpec("smc", eps_s=e) for e in cfg.eps_s_values]
    specs.append(ControllerSpec("smc", rbf=True, eps_s=10.0))
    runs = {s.key: tracking_run(cache, cfg, robot, s, progress=progress, sampled=sampled)
            for s in specs}
    out = Scenario71(cfg, runs, reading=_reading(sampled))
    for key, run in runs.items():
        out.metrics[key] = _tracking_metrics(run, cfg)
    out.metrics["smc_rbf"]["rbf_compensation"] = _rbf_compensation(runs["smc_rbf"], robot, cfg)
    out.model_error = lumped_model_error(runs["smc_rbf"], robot, cfg.uncertainty)
    return out


def _header(cfg: Section7Config, sampled: bool) -> str:
    return f" [sampled, Ts = {cfg.Ts:g} s, sat width {cfg.sat_width:g}]" if sampled else ""


def _rbf_compensation(run: RunResult, robot: FlexibleJointRobot, cfg: Section7Config) -> dict:
    """How much of the lumped uncertainty the slow RBF torque (Figure 7) supplies."""
    t, comp = run.time, run["rbf_s"]
    need = lumped_model_error(run, robot, cfg.uncertainty)
    start, onset = cfg.before_disturbance
    before = (t >= start) & (t < onset)
    # Skip the first 0.1 s of the pulse: the network needs the error to grow first.
    during = (t >= cfg.t_on + 0.1) & (t < cfg.t_off)
    corr = [float(np.corrcoef(comp[i, before], need[i, before])[0, 1]) for i in range(robot.n)]
    residual = comp - need
    shift = residual[:, during].mean(axis=1) - residual[:, before].mean(axis=1)
    required = -(cfg.d_link + cfg.d_motor)
    return {
        "signal": "rbf_s = (M + J) delta_hat_s (N m)",
        "reference": "model error (factor - 1)(M ddq + C dq + G) along the true motion (N m)",
        "before_disturbance_window_s": [start, onset],
        "rms_before_disturbance_Nm": [float(v) for v in np.sqrt(np.mean(comp[:, before] ** 2, 1))],
        "model_error_rms_before_disturbance_Nm": [
            float(v) for v in np.sqrt(np.mean(need[:, before] ** 2, 1))
        ],
        "correlation_with_model_error_before_disturbance": corr,
        "shift_during_disturbance_Nm": [float(v) for v in shift],
        "required_shift_Nm": required,
        "fraction_of_disturbance_compensated": [float(v / required) for v in shift],
        "max_abs_Nm": [float(v) for v in np.abs(comp).max(axis=1)],
    }


@dataclass
class Scenario72:
    """Results of Section 7.2 (Figures 8-11, Table 1).

    Attributes
    ----------
    config : Section7Config
        The settings.
    ekf_run : RunResult
        The EKFs side by side on (75) (uncertain plant).
    ekf_run_nominal : RunResult
        The same with the nominal plant (the filters' model exact).
    table1 : dict
        Per EKF (block name): RMS of ``q - q_hat`` per link and of the norm
        over ``[0, ekf_horizon]`` (rad), for both runs.
    timing : dict
        The computation-period row (:func:`~fjctl.experiments.timing.time_ekf_evaluations`).
    runs : dict of str to RunResult
        ``"smc_rbf"`` (full state) and ``"smc_rbf_ekf"`` on (74).
    metrics : dict
        Tracking RMS and chattering of both (Figures 10-11).
    reading : {"continuous", "sampled"}
        Which loop the runs simulate (sampled: the timing is that of one
        discrete filter cycle).
    """

    config: Section7Config
    ekf_run: RunResult
    ekf_run_nominal: RunResult
    table1: dict[str, Any]
    timing: dict[str, Any]
    runs: dict[str, RunResult]
    metrics: dict[str, Any] = field(default_factory=dict)
    reading: str = "continuous"

    def record(self) -> dict[str, Any]:
        """JSON-serialisable numbers (no signals)."""
        return {
            "reading": self.reading,
            "ekf_runs": [self.ekf_run.key, self.ekf_run_nominal.key],
            "table1": self.table1,
            "computation_period": self.timing,
            "runs": [r.key for r in self.runs.values()],
            "metrics": self.metrics,
        }


def ekf_timing(
    cache: RunCache,
    cfg: Section7Config,
    robot: FlexibleJointRobot,
    progress: Progress = write_line,
    *,
    sampled: bool = False,
) -> dict[str, Any]:
    """The computation-period measurement of Table 1, computed once per cache.

    Evaluated at the filters' final state of the EKF comparison run.  In
    the sampled reading the unit timed is one discrete filter cycle, the
    ``raw_update`` of the discrete EKF at ``cfg.Ts``: the update with the
    sample and the prediction over one period, which is what the paper
    times ("the EKF computing ... in every sampling period").

    Parameters
    ----------
    cache : RunCache
        Holds the EKF comparison run (simulated if absent) and the result.
    cfg : Section7Config
        Settings (``timing_repeats``).
    robot : FlexibleJointRobot
        Nominal robot.
    progress : callable
        Progress lines (default: standard error).
    sampled : bool
        Time the discrete filters of the sampled reading (stored as
        ``"ekf_timing_sampled"``).

    Returns
    -------
    dict
        See :func:`~fjctl.experiments.timing.time_ekf_evaluations`.
    """
    name = "ekf_timing" + (SAMPLED_SUFFIX if sampled else "")
    if name not in cache.extras:
        run = ekf_comparison_run(cache, cfg, robot, progress=progress, sampled=sampled)
        if sampled:
            progress("  timing one discrete EKF cycle (update with the sample + prediction "
                     f"over Ts = {cfg.Ts:g} s), interpreted and compiled ...")
            cache.extras[name] = time_ekf_evaluations(
                robot, _timing_samples(run), repeats=cfg.timing_repeats, dt=cfg.Ts)
        else:
            progress("  timing one EKF evaluation (update kernel), interpreted and compiled ...")
            cache.extras[name] = time_ekf_evaluations(
                robot, _timing_samples(run), repeats=cfg.timing_repeats
            )
    return dict(cache.extras[name])


def _timing_samples(run: RunResult) -> dict[str, np.ndarray]:
    """EKF states and inputs at the end of the comparison run (for timing)."""
    samples: dict[str, np.ndarray] = {}
    for name, state, _jac, _label in EKF_VARIANTS:
        x = run.final_states[name]
        # x = [xhat (m), upper triangle of P (m (m + 1) / 2)]
        m = int(round((-3.0 + np.sqrt(9.0 + 8.0 * x.size)) / 2.0))
        samples.setdefault(f"{state}_xhat", x[:m])
        samples.setdefault(f"{state}_P", covariance_matrix(x[m:], m))
    theta_m = run["theta"][:, -1] + run["n_theta"][:, -1]
    samples["u"] = np.concatenate([theta_m, run["dtheta"][:, -1], run["u"][:, -1]])
    return samples


def scenario_7_2(
    quick: bool = False,
    *,
    config: Section7Config | None = None,
    cache: RunCache | None = None,
    progress: Progress = write_line,
    sampled: bool = False,
) -> Scenario72:
    """Section 7.2: conventional- vs new-state EKF, then SMC+RBF+EKF vs SMC+RBF.

    Parameters
    ----------
    quick : bool
        Use :meth:`Section7Config.quick`.
    config : Section7Config, optional
        Explicit settings (overrides ``quick``).
    cache : RunCache, optional
        Shared runs (SMC+RBF is the run of Section 7.1).
    progress : callable
        Progress lines (default: standard error).
    sampled : bool
        The sampled reading: discrete EKFs with ``Q = R = I`` per sample
        (so no separate per-sample variant), the timing of one discrete
        filter cycle.

    Returns
    -------
    Scenario72

    Notes
    -----
    (a) One closed loop: SMC+RBF with full-state feedback drives the
    20 %-heavier plant along (75); three EKFs -- conventional state with
    (40), new state with (47) as printed (the paper's filter), new state
    with the exact Jacobian of (46) -- observe the same motor measurements
    (positions with seeded uniform noise of 0.001 rad, velocities exact)
    and the same torque.  ``Q = R = P(0) = I`` in each filter's own
    coordinates (Section 7.2), initial estimates equal to the true initial
    state (arm at rest), nominal model.  Table 1's RMS is that of
    ``q - q_hat`` over the whole trip ``[0, 0.6]`` s.  The same run with
    the nominal plant shows how much of the error is model mismatch.
    The computation period is one update-kernel call of each filter
    (medians, interpreted and compiled), at the filters' final state.

    (b) SMC+RBF+EKF: the controller is fed ``q_hat, dq_hat, theta_hat,
    dtheta_hat`` of the new-state EKF with (47), which sees the noisy
    measurements; trajectory (74), uncertainty and disturbances as in 7.1.

    With ``config.variants`` both parts are repeated with the per-sample
    reading of ``Q = R = I`` (``Q / Ts``, ``R Ts``, ``Ts = 1 ms``; see
    :func:`~fjctl.experiments.runs.ekf_covariances`): keys
    ``"uncertain_plant_per_sample_covariances"`` of ``table1`` and run
    ``"smc_rbf_ekf_per_sample"``.
    """
    cfg, cache, robot = _setup(quick, config, cache)
    progress(f"Section 7.2 (a): EKF conventional vs new state, trajectory (75), "
             f"{cfg.ekf_horizon:g} s, noise {cfg.noise_amplitude:g} rad, seed {cfg.seed}"
             + _header(cfg, sampled))
    ekf_run = ekf_comparison_run(cache, cfg, robot, progress=progress, sampled=sampled)
    nominal = ekf_comparison_run(cache, cfg, robot, plant_scale=1.0, progress=progress,
                                 sampled=sampled)
    variants = cfg.variants and not sampled
    window = (0.0, cfg.ekf_horizon)

    def rms_of(run: RunResult) -> dict[str, Any]:
        return {name: estimation_rms(run, f"{name}_q_hat", window) for name, *_ in EKF_VARIANTS}

    table1: dict[str, Any] = {
        "window_s": list(window),
        "error": "q - q_hat (true minus estimated link position), rad",
        "uncertain_plant": rms_of(ekf_run),
        "nominal_plant": rms_of(nominal),
        "tracking_rms_of_the_loop": tracking_rms(ekf_run, window),
    }
    if variants:
        per_sample = ekf_comparison_run(cache, cfg, robot, reading="per_sample",
                                        progress=progress)
        table1["uncertain_plant_per_sample_covariances"] = rms_of(per_sample)
    timing = ekf_timing(cache, cfg, robot, progress, sampled=sampled)
    progress("  conventional {:.1f} us, new (47) {:.1f} us, new exact {:.1f} us (compiled); "
             "ratio new/conv {:.2f} (paper 5.0/6.8 = 0.74)".format(
                 timing["compiled"]["conventional"]["median_us"],
                 timing["compiled"]["new_paper"]["median_us"],
                 timing["compiled"]["new_exact"]["median_us"],
                 timing["compiled"]["ratio_new_paper_to_conventional"]))
    progress("Section 7.2 (b): SMC+RBF+EKF vs SMC+RBF, trajectory (74)" + _header(cfg, sampled))
    spec = ControllerSpec("smc", rbf=True, eps_s=10.0)
    runs = {
        "smc_rbf": tracking_run(cache, cfg, robot, spec, progress=progress, sampled=sampled),
        "smc_rbf_ekf": tracking_run(cache, cfg, robot, spec, with_ekf=True, progress=progress,
                                    sampled=sampled),
    }
    if variants:
        runs["smc_rbf_ekf_per_sample"] = tracking_run(cache, cfg, robot, spec, with_ekf=True,
                                                      reading="per_sample", progress=progress)
    out = Scenario72(cfg, ekf_run, nominal, table1, timing, runs, reading=_reading(sampled))
    for key, run in runs.items():
        out.metrics[key] = _tracking_metrics(run, cfg)
        if key.startswith("smc_rbf_ekf"):
            out.metrics[key]["estimation_rms"] = estimation_rms(run, "q_hat", (0.0, run.horizon))
    return out


@dataclass
class Scenario73:
    """Results of Section 7.3 (Figures 12-15, Table 2).

    Attributes
    ----------
    config : Section7Config
        The settings.
    runs : dict of str to RunResult
        ``"smc_rbf_ekf"``, ``"smc_do"``, ``"spc_ffc"``.
    table2 : dict
        Per run: the five criteria (:func:`~fjctl.experiments.analysis.table2_criteria`).
    metrics : dict
        Per run: chattering of ``u``.
    surfaces : dict
        SPC+FFC's post-hoc ``s_s``, ``s_f`` (it has no sliding surfaces).
    reading : {"continuous", "sampled"}
        Which loop the runs simulate.
    """

    config: Section7Config
    runs: dict[str, RunResult]
    table2: dict[str, Any]
    metrics: dict[str, Any] = field(default_factory=dict)
    surfaces: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    reading: str = "continuous"

    def record(self) -> dict[str, Any]:
        """JSON-serialisable numbers (no signals)."""
        return {"reading": self.reading, "runs": [r.key for r in self.runs.values()],
                "table2": self.table2, "metrics": self.metrics}


def scenario_7_3(
    quick: bool = False,
    *,
    config: Section7Config | None = None,
    cache: RunCache | None = None,
    progress: Progress = write_line,
    sampled: bool = False,
) -> Scenario73:
    """Section 7.3: SMC+RBF+EKF against SMC+DO and SPC+FFC (full-state feedback).

    Parameters
    ----------
    quick : bool
        Use :meth:`Section7Config.quick`.
    config : Section7Config, optional
        Explicit settings (overrides ``quick``).
    cache : RunCache, optional
        Shared runs (SMC+RBF+EKF is the run of Section 7.2 (b)).
    progress : callable
        Progress lines (default: standard error).
    sampled : bool
        The sampled reading (every block discrete at ``config.Ts``; no
        per-sample variant, its EKF already has ``Q = R = I`` per sample).

    Returns
    -------
    Scenario73

    Notes
    -----
    SMC+DO is the paper's SMC (Section 7 gains, ``eps_s = 10``) with the
    generalised-momentum disturbance observer of
    :func:`fjctl.baselines.smc_do_controller` (bandwidth 50 rad/s) for
    the paper's unstated [38]; SPC+FFC is
    :func:`fjctl.baselines.spc_ffc_controller` with its default gains for
    [37].  Both get full-state feedback, as in the paper.  With
    ``config.variants`` the SMC+RBF+EKF run with per-sample covariances is
    added (``"smc_rbf_ekf_per_sample"``).  The criteria's
    bands and windows are those of :class:`~fjctl.experiments.config.Table2Criteria`
    (DESIGN item 6).
    """
    cfg, cache, robot = _setup(quick, config, cache)
    progress("Section 7.3: SMC+RBF+EKF vs SMC+DO vs SPC+FFC, trajectory (74)"
             + _header(cfg, sampled))
    runs = {
        "smc_rbf_ekf": tracking_run(cache, cfg, robot, ControllerSpec("smc", rbf=True),
                                    with_ekf=True, progress=progress, sampled=sampled),
        "smc_do": tracking_run(cache, cfg, robot, ControllerSpec("smc_do"), progress=progress,
                               sampled=sampled),
        "spc_ffc": tracking_run(cache, cfg, robot, ControllerSpec("spc_ffc"), progress=progress,
                                sampled=sampled),
    }
    if cfg.variants and not sampled:
        runs["smc_rbf_ekf_per_sample"] = tracking_run(
            cache, cfg, robot, ControllerSpec("smc", rbf=True), with_ekf=True,
            reading="per_sample", progress=progress)
    out = Scenario73(cfg, runs, {key: table2_criteria(run, cfg) for key, run in runs.items()},
                     reading=_reading(sampled))
    for key, run in runs.items():
        out.metrics[key] = _tracking_metrics(run, cfg)
    out.surfaces["spc_ffc"] = post_hoc_surfaces(runs["spc_ffc"], robot)
    return out
