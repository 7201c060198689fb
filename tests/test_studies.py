"""fjctl.studies: the parameter space, specs, the Dask engine and the tracking scenario."""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import time

import numpy as np
import pandas as pd
import pytest

from fjctl import studies
from fjctl.studies import engine
from fjctl.studies.scenario import MARGINS, ScenarioSettings, metric_columns, run_one
from fjctl.studies.space import Space

# -- a cheap scenario: the engine's properties do not need a simulation ------------------


def toy_scenario(controller, values, settings, metrics):
    """A deterministic function of the run's values and noise seed (and a pseudo-random delay).

    The delay (0-40 ms, from the values) makes chunks finish out of order.
    """
    rng = np.random.default_rng(int(values["noise_seed"]))
    noise = rng.normal(size=3)
    offset = {"smc": 0.0, "smc_rbf": 1.0}[controller]
    payload = values.get("payload", 0.0)
    time.sleep(0.04 * ((payload * 7919.0) % 1.0))
    if values.get("scale_M", 1.0) > 1.25:
        raise RuntimeError("toy failure for a heavy arm")
    row = dict.fromkeys(metric_columns(metrics), math.nan)
    row.update({"rms_e[0]": payload + offset + noise[0], "rms_e[1]": noise[1] ** 2,
                "tv_u[0]": abs(noise[2]), "tv_u[1]": 0.5})
    row["rms_e"] = max(row["rms_e[0]"], row["rms_e[1]"])
    row["tv_u"] = max(row["tv_u[0]"], row["tv_u[1]"])
    row.update(status="ok", reason="", evaluations=1, solver="toy", wall_time_s=0.0)
    return row


def toy_spec(**overrides):
    fields = dict(name="toy", controllers=("smc", "smc_rbf"), samples=7, seed=11,
                  space={"payload": studies.Uniform(0.0, 2.0),
                         "scale_M": studies.Uniform(0.7, 1.3),
                         "eps_s": studies.Grid((10.0, 40.0))},
                  metrics=("rms_e", "tv_u"), scenario=toy_scenario, chunk_size=3,
                  settings={"horizon": 2.0, "t_on": 1.0, "chatter_start": 0.2, "Ts": 1e-4})
    fields.update(overrides)
    return studies.StudySpec(**fields)


def _stable(table):
    return table.drop(columns=list(engine.VOLATILE_COLUMNS))


@pytest.fixture(scope="module")
def toy_tables(tmp_path_factory):
    """The toy study on 1 worker (in this process) and on 2 local worker processes."""
    spec = toy_spec()
    with _inprocess_client() as client:
        one = studies.run_study(spec, client=client, progress=False)
    out = tmp_path_factory.mktemp("toy2")
    two = studies.run_study(spec, out, workers=2, progress=False, figures=False)
    return spec, one, two, out


# -- space -----------------------------------------------------------------------------


def test_sample_draws_follow_the_documented_seeding_rule():
    space = Space({"payload": studies.Uniform(0.0, 2.0),
                   "disturbance_scale": studies.LogUniform(0.5, 2.0)})
    draws = space.draws(5, 123)
    for j, draw in enumerate(draws):
        # independent of the code: child j of SeedSequence(123) has spawn key (j,)
        rng = np.random.default_rng(np.random.SeedSequence(123, spawn_key=(j,)))
        payload = rng.uniform(0.0, 2.0)
        scale = np.exp(rng.uniform(np.log(0.5), np.log(2.0)))
        seed = rng.integers(0, 2**31 - 1)
        assert draw == {"payload": payload, "disturbance_scale": scale, "noise_seed": seed}


def test_a_sample_does_not_depend_on_how_many_samples_there_are():
    space = Space({"payload": studies.Uniform(0.0, 2.0)})
    assert space.draws(3, 7) == space.draws(10, 7)[:3]


def test_runs_cross_grids_and_share_samples_across_controllers_and_cells():
    space = Space({"eps_s": studies.Grid((10.0, 40.0)), "payload": studies.Uniform(0.0, 2.0),
                   "Ts": studies.Grid((1e-4, 2e-4, 3e-4))})
    runs = list(space.runs(("smc", "smc_rbf"), 4, 5))
    assert len(runs) == 2 * 6 * 4
    assert [r.index for r in runs] == list(range(len(runs)))
    cells = {(r.values["eps_s"], r.values["Ts"]) for r in runs}
    assert len(cells) == 6
    # common random numbers: sample j has the same draws in every cell and controller
    for j in range(4):
        payloads = {r.values["payload"] for r in runs if r.sample == j}
        seeds = {r.values["noise_seed"] for r in runs if r.sample == j}
        assert len(payloads) == 1 and len(seeds) == 1
    assert len({r.values["payload"] for r in runs}) == 4


def test_normal_truncated_by_redrawing_stays_in_its_window():
    dist = studies.Normal(1.0, 0.5, low=0.8, high=1.1)
    rng = np.random.default_rng(0)
    draws = np.array([dist.draw(rng) for _ in range(500)])
    assert draws.min() >= 0.8 and draws.max() <= 1.1


@pytest.mark.parametrize("space, match", [
    ({"paylod": studies.Uniform(0, 1)}, r"unknown study parameter 'paylod'; did you mean "
                                        r"'payload'"),
    ({"scale_M": studies.Uniform(-0.5, 1.0)}, "scale_M must be > 0"),
    ({"payload": studies.Grid((0.0, -1.0))}, "payload must be >= 0"),
    ({"Ts": studies.Grid((math.nan,))}, "Ts must be finite"),
    ({"noise_seed": studies.Uniform(0, 10)}, "noise_seed takes integers"),
])
def test_bad_spaces_are_refused_with_the_parameter_named(space, match):
    with pytest.raises(ValueError, match=match):
        Space(space)


@pytest.mark.parametrize("make, match", [
    (lambda: studies.Uniform(1.0, 1.0), "empty range"),
    (lambda: studies.Uniform(1.3, 0.7), "empty range"),
    (lambda: studies.Grid(()), "grid: empty list"),
    (lambda: studies.Grid.linspace(1.0, 1.0, 3), "empty range"),
    (lambda: studies.Grid.linspace(1.0, 2.0, 0), "num must be a positive integer"),
    (lambda: studies.Choice(()), "choice: empty list"),
    (lambda: studies.LogUniform(0.0, 1.0), "lower bound must be positive"),
    (lambda: studies.Normal(0.0, 1.0, low=5.0, high=6.0), "holds only"),
])
def test_empty_or_degenerate_entries_are_refused(make, match):
    with pytest.raises(ValueError, match=match):
        make()


# -- specs -----------------------------------------------------------------------------


@pytest.mark.parametrize("overrides, match", [
    ({"samples": 0}, "samples must be a positive integer"),
    ({"samples": -3}, "samples must be a positive integer"),
    ({"chunk_size": 0}, "chunk_size must be a positive integer"),
    ({"controllers": ("smc", "smc_rfb"), "scenario": "tracking"},
     "unknown controller 'smc_rfb'; did you mean 'smc_rbf'"),
    ({"metrics": ("rms",)}, "unknown metric 'rms'"),
    ({"settings": {"horizn": 3.0}}, "unknown setting 'horizn'; did you mean 'horizon'"),
    ({"settings": {"horizon": 2.0, "t_on": 3.0}}, "t_on < horizon"),
    ({"space": {"t_on": studies.Grid((0.5, 5.0))}}, "space.t_on: values must lie in"),
])
def test_bad_specs_are_refused_before_any_work(overrides, match):
    with pytest.raises(ValueError, match=match):
        toy_spec(**overrides)


def test_the_shipped_specs_parse_and_meet_the_issue(tmp_path):
    robust = studies.StudySpec.from_toml("robustness")
    assert set(robust.controllers) == {"smc", "smc_rbf", "smc_rbf_ekf", "smc_do", "spc_ffc"}
    assert robust.samples >= 500 and robust.n_runs == 5 * robust.samples
    for name in ("scale_M", "scale_C", "scale_G", "scale_K", "scale_J"):
        dist = robust.space.parameters[name]
        assert (dist.low, dist.high) == (0.7, 1.3)
    assert (robust.space.parameters["payload"].low, robust.space.parameters["payload"].high) \
        == (0.0, 2.0)
    grid = studies.StudySpec.from_toml("eps_ts_grid")
    assert set(grid.controllers) == {"smc", "smc_rbf"}
    assert len(grid.space.parameters["eps_s"].values) > 1
    assert len(grid.space.parameters["Ts"].values) > 1
    assert robust.with_samples(3).n_runs == 15
    # the same study with the physical covariances: one setting apart
    physical = studies.StudySpec.from_toml("robustness_physical")
    assert physical.settings.ekf_covariances == "physical"
    assert robust.settings.ekf_covariances == "paper"
    assert dataclasses.replace(physical.settings, ekf_covariances="paper") == robust.settings
    assert (physical.controllers, physical.samples, physical.seed) == (
        robust.controllers, robust.samples, robust.seed)
    assert physical.space.parameters == robust.space.parameters


def test_toml_text_is_data(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text('[study]\nname = "x"\ncontrollers = ["smc"]\nsamples = 2\n'
                    '[space]\npayload = { uniform = ["__import__(\'os\')", 1.0] }\n')
    with pytest.raises(TypeError, match=r"space.payload.uniform\[0\] must be a number"):
        studies.StudySpec.from_toml(path)
    path.write_text('[study]\nname = "x"\ncontrollers = ["smc"]\nsamples = 2\nextra = 1\n')
    with pytest.raises(ValueError, match="unknown key of \\[study\\] 'extra'"):
        studies.StudySpec.from_toml(path)
    path.write_text("not toml = = 3")
    with pytest.raises(ValueError, match="not valid TOML"):
        studies.StudySpec.from_toml(path)
    with pytest.raises(FileNotFoundError, match="is not a file"):
        studies.StudySpec.from_toml(tmp_path / "missing.toml")


def test_the_digest_covers_the_spec():
    assert toy_spec().digest() == toy_spec().digest()
    assert toy_spec().digest() != toy_spec(seed=12).digest()
    assert toy_spec().digest() != toy_spec(samples=8).digest()


# -- engine ----------------------------------------------------------------------------


def test_results_are_bit_identical_for_one_and_two_workers(toy_tables):
    spec, one, two, _ = toy_tables
    assert len(one.table) == spec.n_runs == 2 * 2 * 7
    assert list(one.table["run"]) == list(range(spec.n_runs))
    pd.testing.assert_frame_equal(_stable(one.table), _stable(two.table), check_exact=True)
    # both workers did work, so the chunks completed in an order of their own
    assert two.table["worker"].nunique() == 2
    assert two.summary["execution"]["workers"] == 2


def test_the_table_holds_inputs_and_the_toy_metrics(toy_tables):
    spec, one, _, _ = toy_tables
    table = one.table
    runs = engine.study_runs(spec)
    for run, (_, row) in zip(runs, table.iterrows(), strict=True):
        assert row["payload"] == run.values["payload"]
        assert row["eps_s"] == run.values["eps_s"]
        assert row["Ts"] == 1e-4 and row["scale_K"] == 1.0  # settings and defaults
    ok = table[table["status"] == "ok"]
    rng = np.random.default_rng(int(ok.iloc[0]["noise_seed"]))
    offset = 1.0 if ok.iloc[0]["controller"] == "smc_rbf" else 0.0
    assert ok.iloc[0]["rms_e[0]"] == ok.iloc[0]["payload"] + offset + rng.normal(size=3)[0]


def test_a_failing_run_is_recorded_and_the_study_goes_on(toy_tables):
    _, one, _, _ = toy_tables
    table = one.table
    heavy = table["scale_M"] > 1.25
    assert heavy.any() and (~heavy).any()
    assert (table.loc[heavy, "status"] == "failed").all()
    assert table.loc[heavy, "reason"].str.contains("toy failure for a heavy arm").all()
    assert table.loc[heavy, "rms_e"].isna().all()
    assert (table.loc[~heavy, "status"] == "ok").all()
    summary = one.summary
    assert summary["execution"]["chunks"] == math.ceil(len(table) / 3)


def test_outputs_are_written_and_a_study_resumes_its_finished_chunks(toy_tables):
    spec, _, two, out = toy_tables
    assert (out / "runs.parquet").is_file() and (out / "summary.json").is_file()
    saved = pd.read_parquet(out / "runs.parquet")
    pd.testing.assert_frame_equal(_stable(saved), _stable(two.table), check_exact=True)
    assert json.loads((out / "spec.json").read_text())["seed"] == spec.seed
    chunk_dir = out / "chunks" / spec.digest()
    files = sorted(chunk_dir.glob("chunk-*.parquet"))
    assert len(files) == two.summary["execution"]["chunks"]
    for f in files[1::2]:
        f.unlink()
    with _inprocess_client() as client:
        again = studies.run_study(spec, out, client=client, progress=False, figures=False)
    assert again.summary["execution"]["chunks_resumed"] == len(files[0::2])
    pd.testing.assert_frame_equal(_stable(again.table), _stable(two.table), check_exact=True)


def _inprocess_client():
    from distributed import Client

    return Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0")


def test_an_unreachable_scheduler_is_an_error_before_any_work(tmp_path):
    out = tmp_path / "never"
    start = time.perf_counter()
    with pytest.raises(ConnectionError, match="no Dask scheduler answers at 'tcp://127.0.0.1:9'"):
        studies.run_study(toy_spec(), out, scheduler="tcp://127.0.0.1:9", progress=False)
    assert time.perf_counter() - start < 30
    assert not out.exists()


def test_bad_engine_arguments_are_refused(tmp_path):
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        studies.run_study(toy_spec(), workers=0)
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match="out must be a directory"):
        studies.run_study(toy_spec(), tmp_path / "file", workers=1)
    with pytest.raises(TypeError, match="spec must be a fjctl.studies.StudySpec"):
        studies.run_study({"name": "x"})


def test_the_cli_refuses_bad_input_with_status_2(tmp_path):
    def run(*args):
        return subprocess.run([sys.executable, "-m", "fjctl", "study", *args],
                              capture_output=True, text=True, timeout=120)

    bad = run(str(tmp_path / "missing.toml"))
    assert bad.returncode == 2 and "is not a file" in bad.stderr
    zero = run("robustness", "--samples", "0")
    assert zero.returncode == 2 and "samples must be a positive integer" in zero.stderr


# -- the tracking scenario --------------------------------------------------------------

SHORT = ScenarioSettings(horizon=0.6, Ts=2e-4, t_on=0.3, chatter_start=0.1)


@pytest.fixture(scope="module")
def payload_runs():
    """SMC, sampled, without and with a 2 kg payload, and beyond the stable period."""
    metrics = ("rms_e", "max_deviation", "tv_u", "margins")
    light = run_one("smc", {"payload": 0.0, "noise_seed": 1}, SHORT, metrics)
    heavy = run_one("smc", {"payload": 2.0, "noise_seed": 1}, SHORT, metrics)
    unstable = run_one("smc", {"Ts": 6e-4, "noise_seed": 1}, SHORT, metrics)
    return light, heavy, unstable


def test_an_unmodelled_payload_makes_tracking_worse(payload_runs):
    light, heavy, _ = payload_runs
    assert light["status"] == heavy["status"] == "ok", (light["reason"], heavy["reason"])
    assert heavy["rms_e"] > 1.5 * light["rms_e"]
    assert heavy["solver"] == "discrete"
    assert heavy["evaluations"] == round(SHORT.horizon / SHORT.Ts) + 1


def test_the_margins_are_those_of_fjctl_gains_on_the_plant(payload_runs):
    from fjctl.gains import PAPER_GAINS, condition_51, stability_conditions
    from fjctl.models import paper_two_link_payload

    light, heavy, _ = payload_runs
    assert light["margin_51"] == pytest.approx(condition_51(PAPER_GAINS.A_f, PAPER_GAINS.B_f),
                                               rel=1e-12)
    report = stability_conditions(PAPER_GAINS, paper_two_link_payload(2.0), samples=512)
    assert heavy["margin_57"] == pytest.approx(report.margins["57"], rel=1e-12)
    # a heavier arm has a smaller sigma_max(M^-1): a larger margin (57)
    assert heavy["margin_57"] > light["margin_57"]
    assert set(MARGINS) <= set(light)


def test_a_period_beyond_the_stability_limit_is_recorded_as_diverged(payload_runs):
    _, _, unstable = payload_runs
    assert unstable["status"] == "diverged"
    assert unstable["reason"].startswith("SimulationError")
    assert math.isnan(unstable["rms_e"]) and math.isnan(unstable["tv_u[0]"])


@pytest.mark.parametrize(("key", "value"), [
    ("ekf_covariances", "identity"), ("ekf_covariances", 1.0),
    ("ekf_sensors", "torque"), ("ekf_sensors", None),
])
def test_the_filter_settings_name_their_choices(key, value):
    with pytest.raises(ValueError, match=f"settings.{key} must be one of"):
        ScenarioSettings(**{key: value})


@pytest.mark.parametrize("Ts", [2e-4, 0.0])
def test_the_filter_settings_choose_its_covariances_and_sensors(Ts):
    from fjctl.ekf import covariance_matrix, covariances
    from fjctl.models import paper_two_link
    from fjctl.studies.scenario import build_loop

    def filter_of(**options):
        settings = ScenarioSettings(horizon=0.6, Ts=Ts, t_on=0.3, chatter_start=0.1, **options)
        loop, _, _ = build_loop("smc_rbf_ekf", {"noise_seed": 1}, settings)
        return loop.syslist[[s.name for s in loop.syslist].index("ekf")]

    paper, physical = filter_of(), filter_of(ekf_covariances="physical")
    robot = paper_two_link()
    expected = covariances(robot, "new", ts=Ts or None)
    P0 = covariance_matrix(physical.block.x0[8:], 8)
    np.testing.assert_allclose(P0, expected["P0"], rtol=1e-12)
    np.testing.assert_allclose(physical.params["ekf.Q"], expected["Q"], rtol=1e-12)
    if Ts:  # the paper's identity per sample, the scenario's default
        np.testing.assert_array_equal(paper.params["ekf.Q"], np.eye(8))
    torque = filter_of(ekf_sensors="motor+torque")
    link = filter_of(ekf_sensors="motor+link", ekf_covariances="physical")
    assert "tau_J_m[0]" in torque.input_labels and "q_m[1]" in link.input_labels
    assert "tau_J_m[0]" not in paper.input_labels


def test_a_run_with_link_encoders_and_physical_covariances_tracks():
    settings = ScenarioSettings(horizon=0.6, Ts=2e-4, t_on=0.3, chatter_start=0.1,
                                ekf_covariances="physical", ekf_sensors="motor+link")
    row = run_one("smc_rbf_ekf", {"noise_seed": 1}, settings, ("rms_e",))
    assert row["status"] == "ok", row["reason"]
    assert row["tracking_rms"] < 0.01


@pytest.mark.slow
def test_a_real_study_is_bit_identical_across_workers_and_writes_its_figures(tmp_path):
    spec = studies.StudySpec(
        name="real", controllers=("smc", "smc_rbf"), samples=3, seed=2,
        space={"payload": studies.Uniform(0.0, 2.0), "scale_K": studies.Uniform(0.7, 1.3)},
        metrics=("rms_e", "tv_u", "hf_u", "margins"), settings=SHORT, chunk_size=2)
    one = studies.run_study(spec, tmp_path / "one", workers=1, progress=False)
    two = studies.run_study(spec, tmp_path / "two", workers=2, progress=False)
    # every run finishes; a heavy payload on soft joints can make SMC+RBF lose tracking
    table = one.table
    assert table["status"].isin(["ok", "lost_tracking"]).all(), table["reason"].tolist()
    beyond = (table["tracking_rms"] > table["rms_limit"]) | (
        table["tracking_peak"] > table["peak_limit"])
    assert ((table["status"] == "lost_tracking") == beyond).all()
    pd.testing.assert_frame_equal(_stable(one.table), _stable(two.table), check_exact=True)
    assert list((tmp_path / "two" / "figures").glob("*.png"))
    spec_file = tmp_path / "grid.toml"
    spec_file.write_text(
        '[study]\nname = "grid"\ncontrollers = ["smc", "smc_rbf"]\nsamples = 1\n'
        'metrics = ["rms_e", "tv_u"]\n[settings]\nhorizon = 0.6\nt_on = 0.3\n'
        'chatter_start = 0.1\n[space]\neps_s = [10.0, 40.0]\nTs = [1.0e-4, 2.0e-4]\n')
    cli = subprocess.run(
        [sys.executable, "-m", "fjctl", "study", str(spec_file), "--workers", "1", "--quiet",
         "--out", str(tmp_path / "cli")], capture_output=True, text=True, timeout=3600)
    assert cli.returncode == 0, cli.stderr
    table = pd.read_parquet(tmp_path / "cli" / "runs.parquet")
    assert len(table) == 2 * 4 and (table["status"] == "ok").all()
    assert (tmp_path / "cli" / "figures" / "heatmap_rms_e.png").is_file()
