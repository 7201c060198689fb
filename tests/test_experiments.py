"""Section 7 claims on shortened runs, and the pieces of the reproduction.

The scenarios run once per module with :meth:`Section7Config.quick` (3 s
runs, disturbance at 1.5-2.0 s, EKF trip 0.6 s); each test asserts one
claim of Section 7 that our numbers support, as an ordering or a ratio with
the margin stated beside it.  Claims our numbers do not support are not
asserted; the report says so (``fjctl reproduce``, ``report.md``).  A few
tests pin down those findings too, so that a change that would overturn a
"not reproduced" verdict is noticed.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from fjctl.experiments import RunCache, Section7Config, scenario_7_1, scenario_7_2, scenario_7_3
from fjctl.experiments.claims import evaluate_claims
from fjctl.experiments.config import TRAJECTORY_74_AMPLITUDE, Table2Criteria
from fjctl.experiments.plan import plan
from fjctl.experiments.report import build_results
from fjctl.experiments.runs import ekf_covariances
from fjctl.experiments.tables import table1_markdown, table2_markdown

CFG = Section7Config.quick()


def _quiet(line: str) -> None:
    pass


@pytest.fixture(scope="module")
def section7():
    cache = RunCache()
    s71 = scenario_7_1(config=CFG, cache=cache, progress=_quiet)
    s72 = scenario_7_2(config=CFG, cache=cache, progress=_quiet)
    s73 = scenario_7_3(config=CFG, cache=cache, progress=_quiet)
    return s71, s72, s73, cache


@pytest.fixture(scope="module")
def sampled7(section7):
    """The sampled reading of Section 7.1, on the cache that holds the continuous runs.

    Sections 7.2 and 7.3 in sampled data (the discrete EKF loops, a longer
    run) are checked by the slow end-to-end test of
    ``fjctl reproduce --quick`` (tests/test_reproduce_cli.py).
    """
    return (scenario_7_1(config=CFG, cache=section7[3], progress=_quiet, sampled=True),
            None, None)


@pytest.fixture(scope="module")
def s71(section7):
    return section7[0]


@pytest.fixture(scope="module")
def s72(section7):
    return section7[1]


@pytest.fixture(scope="module")
def s73(section7):
    return section7[2]


def _norm(metrics, key, which="rms"):
    return metrics[key][which]["norm"]


# -- Section 7.1 ------------------------------------------------------------------------


def test_7_1_tracking_improves_as_eps_s_grows(s71):
    m = s71.metrics
    for which in ("rms", "rms_before_disturbance"):
        rms = [_norm(m, k, which) for k in ("smc_eps10", "smc_eps40", "smc_eps50")]
        assert rms[0] > rms[1] > rms[2]
        # Margin: eps_s = 50 at least 40 % below eps_s = 10 (measured: about 60 %).
        assert rms[2] < 0.6 * rms[0]
    peaks = [max(m[k]["disturbance_peak"]["per_link"]) for k in ("smc_eps10", "smc_eps50")]
    # The disturbance does less harm at the higher gain (measured: a third of it).
    assert peaks[1] < 0.6 * peaks[0]


def test_7_1_rbf_at_eps_10_tracks_better_than_smc_at_eps_50(s71):
    m = s71.metrics
    # "eps_s reduced by 80 %" with RBF is at least as good as SMC at 50: measured about a
    # third over the whole run and a tenth before the disturbance; margins 0.6 and 0.3.
    assert _norm(m, "smc_rbf") < 0.6 * _norm(m, "smc_eps50")
    assert (_norm(m, "smc_rbf", "rms_before_disturbance")
            < 0.3 * _norm(m, "smc_eps50", "rms_before_disturbance"))
    assert (max(m["smc_rbf"]["disturbance_peak"]["per_link"])
            < 0.3 * max(m["smc_eps50"]["disturbance_peak"]["per_link"]))
    # And better than SMC at its own gain, by a factor of at least 5 before the disturbance.
    assert (_norm(m, "smc_rbf", "rms_before_disturbance")
            < 0.2 * _norm(m, "smc_eps10", "rms_before_disturbance"))


def test_7_1_rbf_torque_supplies_the_lumped_uncertainty(s71):
    comp = s71.metrics["smc_rbf"]["rbf_compensation"]
    # Figure 7: the slow RBF torque follows the 20 % model error (correlation close to 1
    # measured; margin 0.9) and takes up most of the -(d1 + d2) = -20 N m the
    # disturbances require (measured ~90 %; margin 60 %).
    assert min(comp["correlation_with_model_error_before_disturbance"]) > 0.9
    assert min(comp["fraction_of_disturbance_compensated"]) > 0.6


def test_7_1_chattering_grows_only_slightly_with_eps_s(s71):
    # Finding (claim 7.1-b partly reproduced): the total variation of u grows with
    # eps_s, but by a few per cent only; the continuous-time torque has no chattering.
    m = s71.metrics
    tv = np.array([m[k]["chattering_u"]["total_variation_rate"]
                   for k in ("smc_eps10", "smc_eps50")])
    assert np.all(tv[1] > tv[0])
    assert np.all(tv[1] < 1.10 * tv[0])
    hf = np.array([m[k]["chattering_u"]["hf_power_share"] for k in s71.runs])
    assert np.all(hf < 1e-3)  # practically no power above 25 Hz in any run


# -- Section 7.2 ------------------------------------------------------------------------


def test_7_2_ekfs_have_nearly_equal_accuracy(s72):
    unc = s72.table1["uncertain_plant"]
    conv, new = unc["ekf_conv"]["norm"], unc["ekf_new"]["norm"]
    # Table 1: the new-state EKF with (47) within 10 % of the conventional one in RMS
    # (measured: about 5 %), each link within 25 %.
    assert abs(new / conv - 1.0) < 0.10
    for i in range(2):
        assert abs(unc["ekf_new"]["per_link"][i] / unc["ekf_conv"]["per_link"][i] - 1) < 0.25
    # The error is the 20 % model mismatch: with the exact plant it is 1000 times smaller.
    nominal = s72.table1["nominal_plant"]
    for name in unc:
        assert nominal[name]["norm"] < 1e-2 * unc[name]["norm"]


def test_7_2_table1_rms_is_of_the_papers_order(s72):
    # Paper: 1.37e-2 rad; ours (same noise, our plant mismatch): within a factor 5.
    for name in ("ekf_conv", "ekf_new"):
        value = s72.table1["uncertain_plant"][name]["norm"]
        assert 1.37e-2 / 5 < value < 1.37e-2 * 5


def test_7_2_ekf_timing_is_recorded_for_every_kernel(s72):
    # The ratio itself (claim 7.2-c) is a measurement of speed, which depends
    # on the machine and its load: benchmarks/bench_ekf_timing.py measures it.
    for mode in ("interpreted", "compiled"):
        for case in ("conventional", "new_paper", "new_exact"):
            assert s72.timing[mode][case]["median_us"] > 0
        ratio = s72.timing[mode]["ratio_new_paper_to_conventional"]
        assert ratio == pytest.approx(s72.timing[mode]["new_paper"]["median_us"]
                                      / s72.timing[mode]["conventional"]["median_us"],
                                      rel=1e-12)


def test_7_2_ekf_loop_with_printed_covariances_does_not_match_full_state(s72):
    # Finding (claim 7.2-d not reproduced): with Q = R = I in the continuous-time filter
    # the SMC+RBF+EKF loop tracks far worse than SMC+RBF (ratios of 20 and more measured).
    m = s72.metrics
    assert _norm(m, "smc_rbf_ekf", "rms_before_disturbance") > 5 * _norm(
        m, "smc_rbf", "rms_before_disturbance")


# -- Section 7.3 ------------------------------------------------------------------------


def test_7_3_spc_ffc_is_less_accurate_than_smc_do(s73):
    m = s73.metrics
    # Figure 12 (before the disturbance): SPC+FFC worse than SMC+DO by a factor > 2
    # (measured ~5).  SMC+RBF+EKF is not compared: see the finding above.
    assert (_norm(m, "spc_ffc", "rms_before_disturbance")
            > 2 * _norm(m, "smc_do", "rms_before_disturbance"))
    assert all(a > b for a, b in zip(s73.table2["spc_ffc"]["steady_state_error_rad"],
                                     s73.table2["smc_do"]["steady_state_error_rad"],
                                     strict=True))


def test_7_3_table2_has_every_criterion_and_window(s73):
    for key in ("smc_rbf_ekf", "smc_do", "spc_ffc"):
        t2 = s73.table2[key]
        for crit in ("adjusting_time_s", "recovery_time_s", "steady_state_error_rad",
                     "maximum_deviation_rad", "rms_rad"):
            assert len(t2[crit]) == 2
        win = t2["windows"]
        assert win["band_rad"] == pytest.approx(0.02 * TRAJECTORY_74_AMPLITUDE)
        assert win["recovery_time"] == [CFG.t_on, CFG.t_off]
        assert win["steady_state_error"] == [CFG.horizon - 0.5, CFG.horizon]
    surfaces = s73.surfaces["spc_ffc"]
    assert surfaces["s_s"].shape == surfaces["s_f"].shape == (2, s73.runs["spc_ffc"].time.size)


# -- claims, tables, results ------------------------------------------------------------


def test_claims_have_verdicts_and_numbers(section7):
    s71, s72, s73, _ = section7
    claims = evaluate_claims(s71, s72, s73)
    ids = [c.id for c in claims]
    assert len(ids) == len(set(ids)) == 16
    verdicts = {c.id: c.verdict for c in claims}
    assert set(verdicts.values()) <= {"reproduced", "partly reproduced", "not reproduced"}
    # The verdicts the tests above support.
    assert verdicts["7.1-a"] == verdicts["7.1-d"] == verdicts["7.2-a"] == "reproduced"
    assert verdicts["7.2-d"] == "not reproduced"
    assert all(c.numbers and c.why for c in claims)
    skipped = evaluate_claims(s71, None, None)
    assert {c.verdict for c in skipped if not c.id.startswith("7.1")} == {"not evaluated"}


def test_tables_print_the_papers_numbers_beside_ours(s72, s73):
    t1, t2 = table1_markdown(s72), table2_markdown(s73)
    for text in ("0.951", "1.379", "6.8", "5.0"):
        assert text in t1
    for text in ("0.771", "0.199", "22.600", "0.2072"):
        assert text in t2


def test_results_are_json_with_every_top_level_key(section7):
    s71, s72, s73, cache = section7
    claims = evaluate_claims(s71, s72, s73)
    results = build_results(CFG, s71, s72, s73, cache.runs(), claims, {"command": "test"}, [])
    text = json.dumps(results, allow_nan=False)  # inf is written as "inf"
    back = json.loads(text)
    for key in ("meta", "settings", "definitions", "choices", "runs", "scenarios", "tables",
                "claims", "files"):
        assert key in back
    run = back["runs"]["smc_eps10"]
    assert run["rhs_calls"] > 0 and run["simulation_wall_time_s"] > 0
    assert run["solver"]["method"] == CFG.solver.method
    assert back["settings"]["seed"] == CFG.seed
    assert set(back["meta"]["versions"]) >= {"fjctl", "python-control", "numpy"}


# -- pieces -------------------------------------------------------------------------------


def test_quick_runs_take_the_path_of_the_full_reproduction(section7):
    # The shortened settings differ from the full ones in the horizon and what
    # depends on it only: same diagrams, fused and compiled, same solvers.
    full = Section7Config()
    differ = {f.name for f in dataclasses.fields(Section7Config)
              if getattr(CFG, f.name) != getattr(full, f.name)}
    assert differ == {"horizon", "disturbance_window", "variants", "timing_repeats",
                      "criteria", "quick_mode"}
    runs = section7[3].runs()
    assert {"smc_do", "spc_ffc", "smc_eps10", "smc_rbf", "smc_rbf_ekf", "ekf_twin"} <= set(runs)
    for key, run in runs.items():
        assert run.fused, key
        if key.endswith("_sampled"):  # stepped sample by sample, no solver
            assert run.solver["method"] == "discrete" and run.solver["dt"] == full.Ts, key
            continue
        expected = full.solver_ekf if ("ekf" in key) else full.solver
        assert run.solver["method"] == expected.method, key


def test_quick_config_keeps_the_disturbance_inside_the_run():
    assert 0 < CFG.t_on < CFG.t_off < CFG.horizon - CFG.criteria.steady_window
    full = Section7Config()
    assert (full.horizon, full.disturbance_window, full.d_link, full.d_motor) == (
        10.0, (5.5, 6.5), 15.0, 5.0)
    win = Table2Criteria().windows(5.5, 6.5, 10.0)
    assert win["adjusting_time"] == [0.0, 5.5] and win["maximum_deviation"] == [5.5, 7.5]


def test_per_sample_covariances_scale_with_the_period():
    Q, R, rec = ekf_covariances(CFG, 2, "per_sample")
    np.testing.assert_allclose(Q, np.eye(8) / CFG.ekf_sample_time, rtol=0, atol=0)
    np.testing.assert_allclose(R, np.eye(4) * CFG.ekf_sample_time, rtol=0, atol=0)
    assert rec["reading"] == "per_sample"
    with pytest.raises(ValueError, match="reading must be one of"):
        ekf_covariances(CFG, 2, "discrete")


def test_plan_groups_runs_by_structure_and_validates_sections():
    names = [t.name for t in plan(CFG, ["7.1"])]
    assert sorted(names) == ["SMC", "SMC+RBF", "sampled SMC", "sampled SMC+RBF"]
    continuous = {"SMC+RBF+EKF", "EKF comparison", "SMC", "SMC+RBF", "SMC+DO", "SPC+FFC"}
    assert {t.name for t in plan(CFG)} == continuous | {f"sampled {n}" for n in continuous}
    # the sampled reading off: today's tasks only
    off = dataclasses.replace(CFG, sampled=False)
    assert {t.name for t in plan(off)} == continuous
    assert not any(t.sampled or r.sampled for t in plan(off) for r in t.requests)
    # a sampled task holds sampled requests only, and the other way round
    for task in plan(CFG):
        assert all(r.sampled == task.sampled for r in task.requests), task.name
    with pytest.raises(ValueError, match="unknown sections"):
        plan(CFG, ["7.4"])
    # every run of the full reproduction is requested exactly once, longest
    # task (the two 10 s EKF loops) first
    full = plan(Section7Config())
    assert full[0].name == "SMC+RBF+EKF" and len(full[0].requests) == 2
    requests = [r for t in full for r in t.requests]
    # 11 continuous runs; the sampled reading repeats the 9 that are not per-sample variants
    assert len(requests) == len(set(requests)) == 20
    assert sum(r.sampled for r in requests) == 9
    assert not any(r.sampled and r.reading == "per_sample" for r in requests)
    assert [t.cost for t in full] == sorted((t.cost for t in full), reverse=True)
    # a section is analysed as soon as the tasks tagged with it are done: those
    # must be exactly the tasks a reproduction of that section alone plans
    for section in ("7.1", "7.2", "7.3"):
        tagged = {t.name for t in plan(CFG) if section in t.sections}
        assert tagged == {t.name for t in plan(CFG, [section])}
        assert all(t.sections == (section,) for t in plan(CFG, [section]))
        # and each reading of a section waits for its own tasks
        for sampled in (False, True):
            own = {t.name for t in plan(CFG, [section]) if t.sampled == sampled}
            assert own and all(n.startswith("sampled ") == sampled for n in own)


@pytest.mark.slow
def test_full_length_ekf_loop_with_per_sample_covariances_matches_full_state():
    # The paper's 10 s setting (several minutes).  With Q = R = I read per 1 ms sample
    # (Q / Ts, R Ts), SMC+RBF+EKF tracks like full-state SMC+RBF (measured RMS ratio
    # 1.02; margin 1.10) and beats SMC+DO in most Table 2 comparisons (measured 9 of 10;
    # margin 8), where the covariances as printed lose every comparison.
    cfg = Section7Config()
    cache = RunCache()
    s72 = scenario_7_2(config=cfg, cache=cache, progress=_quiet)
    s73 = scenario_7_3(config=cfg, cache=cache, progress=_quiet)
    m = s72.metrics
    assert _norm(m, "smc_rbf_ekf_per_sample") < 1.10 * _norm(m, "smc_rbf")
    assert _norm(m, "smc_rbf_ekf") > 5 * _norm(m, "smc_rbf")
    claims = {c.id: c for c in evaluate_claims(None, s72, s73)}
    assert claims["7.3-b"].numbers["per_sample_covariances"]["wins_count"] >= 8
    assert claims["7.3-b"].numbers["wins_count"] <= 2


def test_worker_processes_give_the_results_of_this_process():
    # The worker path of execute (spawned processes, tasks and results pickled
    # across) on two real, short runs.  Interpreted, so that the workers need
    # no compiler: the path under test is the process pool, not the C core.
    from fjctl.experiments.plan import RunRequest, Task, execute
    from fjctl.experiments.runs import ControllerSpec

    cfg = dataclasses.replace(CFG, horizon=0.2, disturbance_window=(0.05, 0.1), settle_time=0.02,
                              interpreted=("smc_do", "spc_ffc"))
    tasks = [Task(kind, (RunRequest("tracking", ControllerSpec(kind)),), sections=("7.3",))
             for kind in ("smc_do", "spc_ffc")]
    finished: list[str] = []
    pooled = execute(tasks, cfg, jobs=2, progress=_quiet,
                     task_done=lambda task, cache: finished.append(task.name))
    local = execute(tasks, cfg, jobs=1, progress=_quiet)
    assert sorted(finished) == ["smc_do", "spc_ffc"]
    assert set(pooled.runs()) == set(local.runs()) == {"smc_do", "spc_ffc"}
    for key, here in local.runs().items():
        there = pooled.runs()[key]
        assert not there.fused and there.rhs_calls == here.rhs_calls > 0
        np.testing.assert_array_equal(there.time, here.time)
        assert set(there.signals) == set(here.signals)
        for name, values in here.signals.items():
            # same code, same inputs, same machine: identical to the last bit
            np.testing.assert_array_equal(there.signals[name], values, err_msg=name)
        # the runs moved: the disturbance acted inside the short horizon
        assert np.abs(here.error()).max() > 1e-4


def test_cpu_usage_counts_finished_child_processes():
    # a child that burns about 0.4 s of CPU: counted once it has been waited for
    import subprocess
    import sys

    from fjctl.experiments.report import cpu_usage

    before = cpu_usage()
    subprocess.run([sys.executable, "-c",
                    "import time\nt = time.process_time()\n"
                    "while time.process_time() - t < 0.4: pass"], check=True)
    after = cpu_usage()
    assert after["cpu_s"] - before["cpu_s"] >= 0.35
    if "steal_s" in before:  # Linux: a monotone counter
        assert after["steal_s"] >= before["steal_s"]


# -- the sampled reading ------------------------------------------------------------------


def test_every_claim_has_a_sampled_verdict_beside_the_continuous_one(section7, sampled7):
    from fjctl.experiments.claims import evaluate_readings

    s71, s72, s73, _ = section7
    paired = evaluate_readings((s71, s72, s73), sampled7)
    alone = evaluate_claims(s71, s72, s73)
    assert [p["id"] for p in paired] == [c.id for c in alone]
    verdicts = {"reproduced", "partly reproduced", "not reproduced"}
    for pair, cont in zip(paired, alone, strict=True):
        c, d = pair["continuous"], pair["sampled"]
        # the continuous reading is what evaluating it alone gives
        assert c.record() == cont.record()
        assert c.reading == "continuous" and d.reading == "sampled"
        if c.id.startswith("7.1"):
            assert d.statement == c.statement and d.verdict in verdicts and d.numbers and d.why
        else:  # not run in sampled data here
            assert d.verdict == "not evaluated"
    # the same rule judges both readings: where they differ, the numbers differ
    a = {p["id"]: p for p in paired}["7.1-a"]
    assert a["sampled"].numbers["rms_norm_rad"] != a["continuous"].numbers["rms_norm_rad"]


def _rms_norm(run):
    # an independent trapezoidal RMS of ||e|| over the whole run
    t, e = run.time, run.error()
    return float(np.sqrt(np.trapezoid(np.sum(e**2, axis=1), t) / (t[-1] - t[0])))


def test_sampled_scenarios_read_the_sampled_runs(section7, sampled7):
    # the continuous runs are in the same cache: a sampled scenario must not pick them
    for scen in sampled7[:1]:
        assert scen.reading == "sampled"
        runs = scen.runs.values() if hasattr(scen, "runs") else []
        for run in list(runs) + ([scen.ekf_run, scen.ekf_run_nominal]
                                 if hasattr(scen, "ekf_run") else []):
            assert run.key.endswith("_sampled"), run.key
            assert run.settings["reading"] == {
                "reading": "sampled", "dt_s": CFG.Ts, "sat_width": CFG.sat_width,
                "saturation_factor": 1.0 / CFG.sat_width, "recorded": "every sample"}
            # every sample recorded, t_k = k Ts
            np.testing.assert_allclose(np.diff(run.time), CFG.Ts, rtol=1e-9, atol=0)
            assert run.time[-1] == pytest.approx(run.horizon, rel=1e-12)
    s71 = sampled7[0]
    claim = {c.id: c for c in evaluate_claims(*sampled7)}["7.1-a"]
    keys = [k for k in s71.runs if k.startswith("smc_eps")]
    np.testing.assert_allclose(claim.numbers["rms_norm_rad"],
                               [_rms_norm(s71.runs[k]) for k in keys], rtol=1e-12)
    cont = section7[0]
    assert all(_rms_norm(s71.runs[k]) != _rms_norm(cont.runs[k]) for k in keys)


def test_the_sampled_torque_is_held_over_each_period(sampled7):
    # u is constant between samples, so the total variation over the samples is that of
    # the applied torque: the chattering measure is exact, and independent of a finer grid
    from fjctl import metrics

    run = sampled7[0].runs["smc_eps50"]
    t, u = run.time, run["u"]
    lo, hi = CFG.chattering
    inside = (t >= lo) & (t <= hi)
    by_hand = np.abs(np.diff(u[:, inside], axis=1)).sum(axis=1) / (hi - lo)
    measured = sampled7[0].metrics["smc_eps50"]["chattering_u"]["total_variation_rate"]
    np.testing.assert_allclose(measured, by_hand, rtol=1e-9)
    np.testing.assert_allclose(metrics.total_variation_rate(t, u.T, lo, hi), by_hand, rtol=1e-9)


def test_continuous_runs_are_the_loops_built_as_before(section7):
    # the continuous reading is today's loop: a diagram built by hand from the factories
    # (no sampled machinery), simulated the same way, gives the cached run bit for bit
    from fjctl import closed_loop, smc_controller
    from fjctl.experiments.loops import loop_x0
    from fjctl.experiments.runner import run_loop
    from fjctl.models import paper_two_link
    from fjctl.reference import paper_trajectory_74
    from fjctl.signals import disturbance_pulse

    robot = paper_two_link()
    traj = paper_trajectory_74()
    ctrl = smc_controller(robot, rbf=False, deta="filtered", eps_s=10.0)
    loop = closed_loop(robot, ctrl, plant=robot.perturbed(1.2, 1.2, 1.2), reference=traj,
                       disturbance=disturbance_pulse(2, link=15.0, motor=5.0, t_on=CFG.t_on,
                                                     t_off=CFG.t_off))
    zeros = np.zeros(2)
    x0 = loop_x0(loop, ctrl, traj, {"q": zeros, "dq": zeros, "theta": zeros, "dtheta": zeros})
    here = run_loop("by_hand", "by hand", loop, x0, CFG.horizon, solver=CFG.solver,
                    rate=CFG.rate, settings={}, progress=_quiet)
    cached = section7[3].get("smc_eps10")
    assert loop.dt == 0 and cached.settings["reading"] == {"reading": "continuous", "dt_s": 0.0}
    np.testing.assert_array_equal(here.time, cached.time)
    for name in ("q", "u", "s_s"):
        np.testing.assert_array_equal(here[name], cached[name], err_msg=name)


def test_the_sampled_setting_is_recorded(section7, sampled7):
    from fjctl.experiments.claims import evaluate_readings

    s71, s72, s73, cache = section7
    paired = evaluate_readings((s71, s72, s73), sampled7)
    results = build_results(CFG, s71, s72, s73, cache.runs(),
                            [p["continuous"] for p in paired], {"command": "test"}, [],
                            sampled7, [p["sampled"] for p in paired])
    back = json.loads(json.dumps(results, allow_nan=False))
    rec = back["settings"]["sampled_reading"]
    assert (rec["enabled"], rec["Ts_s"], rec["sat_width"]) == (True, CFG.Ts, CFG.sat_width)
    assert rec["saturation_factor"] == 1.0 / CFG.sat_width
    assert rec["noise_rate_hz"] == pytest.approx(1.0 / CFG.Ts, rel=1e-12)
    assert back["settings"]["Ts"] == CFG.Ts and back["settings"]["sampled"] is True
    assert back["sampled"]["setting"] == rec
    assert back["sampled"]["scenarios"]["7.1"]["reading"] == "sampled"
    assert back["sampled"]["scenarios"]["7.1"]["runs"] == [
        f"{k}_sampled" for k in ("smc_eps10", "smc_eps40", "smc_eps50", "smc_rbf")]
    assert back["sampled"]["scenarios"]["7.2"] is None
    assert back["sampled"]["tables"] == {"table1": None, "table2": None}
    for claim in back["claims"]:
        assert claim["reading"] == "continuous"
        assert claim["sampled"]["id"] == claim["id"] and claim["sampled"]["reading"] == "sampled"
    # the sampled runs are recorded with their period
    run = back["runs"]["smc_rbf_sampled"]
    assert run["solver"]["method"] == "discrete" and run["solver"]["dt"] == CFG.Ts
    assert run["output_samples"] == round(CFG.horizon / CFG.Ts) + 1


def test_sampled_loops_use_the_discrete_blocks_of_the_setting():
    from fjctl.experiments.runs import ControllerSpec, ekf_comparison_loop, tracking_loop
    from fjctl.models import paper_two_link

    robot = paper_two_link()
    cfg = dataclasses.replace(CFG, Ts=2e-4, sat_width=0.1)
    for spec in (ControllerSpec("smc"), ControllerSpec("smc_do")):
        loop, *_ = tracking_loop(cfg, robot, spec, sampled=True)
        assert loop.dt == 2e-4 and all(sub.dt == 2e-4 for sub in loop.syslist)
        ctrl = next(sub for sub in loop.syslist if sub.name == spec.kind)
        for name in ("sat_factor_s", "sat_factor_f"):
            np.testing.assert_allclose(ctrl.block.params[name], 10.0, rtol=1e-15)
        # the continuous reading keeps the paper's factor whatever the width
        cont, *_ = tracking_loop(cfg, robot, spec)
        ctrl = next(sub for sub in cont.syslist if sub.name == spec.kind)
        assert cont.dt == 0
        np.testing.assert_allclose(ctrl.block.params["sat_factor_s"], 1.0, rtol=0)
    loop, *_ = tracking_loop(cfg, robot, ControllerSpec("smc", rbf=True), with_ekf=True,
                             sampled=True)
    est = next(sub for sub in loop.syslist if sub.name == "ekf")
    noise = next(sub for sub in loop.syslist if sub.name == "noise")
    assert est.dt == noise.dt == 2e-4
    # Q = R = I per sample, and one noise draw per sample
    np.testing.assert_array_equal(est.block.params["Q"], np.eye(8))
    np.testing.assert_array_equal(est.block.params["R"], np.eye(4))
    assert float(np.ravel(noise.block.params["rate"])[0]) == pytest.approx(1 / 2e-4, rel=1e-12)
    twin, _, cov = ekf_comparison_loop(cfg, robot, sampled=True)
    assert twin.dt == 2e-4 and cov["Q"] == "I per sample"
    assert {sub.name for sub in twin.syslist} >= {"ekf_conv", "ekf_new", "ekf_new_exact"}


@pytest.mark.parametrize(("field", "value", "error"), [
    ("Ts", 0.0, ValueError), ("Ts", -1e-4, ValueError), ("Ts", float("nan"), ValueError),
    ("Ts", "1e-4", TypeError), ("sat_width", 0.0, ValueError),
    ("sat_width", float("inf"), ValueError),
])
def test_the_sampled_setting_is_validated(field, value, error):
    with pytest.raises(error, match=field):
        Section7Config(**{field: value})


@pytest.mark.parametrize(("value", "error"), [
    (-0.1, ValueError), (5.5, ValueError), (float("nan"), ValueError), ("1", TypeError),
])
def test_the_settle_time_is_validated(value, error):
    # the default disturbance starts at 5.5 s: the window [settle_time, t_on] must not be empty
    with pytest.raises(error, match="settle_time"):
        Section7Config(settle_time=value)


def test_the_before_disturbance_window_follows_the_settle_time():
    cfg = Section7Config(settle_time=2.0)
    assert cfg.before_disturbance == (2.0, 5.5)
    assert cfg.chattering == (2.0, 5.5)  # the default chattering window is the same
    assert Section7Config(settle_time=2.0, chattering_window=(3.0, 4.0)).chattering == (3.0, 4.0)
    assert Section7Config().before_disturbance == (1.0, 5.5)
    assert Section7Config().record()["settle_time"] == 1.0


def test_the_sampled_switch_must_be_a_bool():
    with pytest.raises(TypeError, match="sampled must be a bool"):
        Section7Config(sampled="yes")  # type: ignore[arg-type]


def test_a_sampled_run_is_never_the_cached_continuous_one(monkeypatch):
    # the two readings share one cache: their runs must be kept apart by key
    from fjctl.experiments import runs as R
    from fjctl.experiments.runner import RunResult
    from fjctl.models import paper_two_link

    made = []

    def fake_run_loop(key, label, loop, x0, horizon, **kwargs):
        made.append((key, loop.dt, kwargs["rate"]))
        return RunResult(key, label, np.zeros(1), {}, horizon, {}, 0, 0.0, 0.0)

    monkeypatch.setattr(R, "run_loop", fake_run_loop)
    robot = paper_two_link()
    cache = RunCache()
    cont = cache.put(RunResult("smc_eps10", "c", np.zeros(1), {}, 1.0, {}, 0, 0.0, 0.0))
    twin = cache.put(RunResult("ekf_twin", "c", np.zeros(1), {}, 1.0, {}, 0, 0.0, 0.0))
    spec = R.ControllerSpec("smc", eps_s=10.0)
    out = R.tracking_run(cache, CFG, robot, spec, sampled=True, progress=_quiet)
    assert out is not cont and made == [("smc_eps10_sampled", CFG.Ts, None)]
    # a second request is served from the cache; the continuous one still is the old run
    assert R.tracking_run(cache, CFG, robot, spec, sampled=True, progress=_quiet) is out
    assert R.tracking_run(cache, CFG, robot, spec, progress=_quiet) is cont
    est = R.ekf_comparison_run(cache, CFG, robot, sampled=True, progress=_quiet)
    assert est is not twin and made[-1] == ("ekf_twin_sampled", CFG.Ts, None)
    assert len(made) == 2
