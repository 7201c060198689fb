"""fjctl.studies: the four outcomes of a run (ok, lost_tracking, diverged, failed).

The lost-tracking limits, the tracking record, the mapping of exceptions to statuses, the
settings that set them (in Python and in a spec file), and a small real study with its
nominal run, summary and resume.  Expected values are written out by hand or computed from
closed forms here, not taken from the code under test.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
from types import SimpleNamespace

import control as ct
import numpy as np
import pandas as pd
import pytest

import fjctl
from fjctl import studies
from fjctl.closedloop import SimulationError
from fjctl.studies import engine, scenario
from fjctl.studies.scenario import (
    ScenarioSettings,
    classify,
    simulation_status,
    tracking_limits,
    tracking_record,
)

NAN = math.nan
#: Trajectory (74): amplitude 1 / (5 pi), angular frequency 5 pi, phases pi/6 and pi/7.
A74 = 1.0 / (5.0 * math.pi)
W74 = 5.0 * math.pi
PHASES74 = (math.pi / 6.0, math.pi / 7.0)


def sine_rms(amplitude, omega, phase, a, b):
    """RMS of ``amplitude sin(omega t + phase)`` over ``[a, b]``, in closed form.

    mean of sin^2 = 1/2 - (sin(2 (omega b + phase)) - sin(2 (omega a + phase))) / (4 omega (b - a))
    """
    mean_square = 0.5 - (math.sin(2.0 * (omega * b + phase))
                         - math.sin(2.0 * (omega * a + phase))) / (4.0 * omega * (b - a))
    return abs(amplitude) * math.sqrt(mean_square)


def tracking_row(rms, peak, *, status="ok", reference_rms=0.045, reference_peak=0.064,
                 reason=""):
    return {"controller": "smc", "status": status, "reason": reason, "tracking_rms": rms,
            "tracking_peak": peak, "reference_rms": reference_rms,
            "reference_peak": reference_peak}


DEFAULT = ScenarioSettings()  # lost_factor 10, floors from the reference, settle 1 s


# -- tracking_limits --------------------------------------------------------------------


@pytest.mark.parametrize("nominal_rms, nominal_peak, want_rms, want_peak", [
    # 10 x nominal below both floors (0.045, 0.064): the floors
    (0.001, 0.004, 0.045, 0.064),
    # 10 x nominal above both floors: 10 x nominal
    (0.02, 0.01, 0.2, 0.1),
    # mixed: RMS from the factor (0.3 > 0.045), peak from the floor (0.05 < 0.064)
    (0.03, 0.005, 0.3, 0.064),
    # just below and just above a floor
    (0.0044, 0.0065, 0.045, 0.065),
])
def test_limits_are_ten_times_the_nominal_run_or_the_reference_floor(nominal_rms, nominal_peak,
                                                                     want_rms, want_peak):
    nominal = tracking_row(nominal_rms, nominal_peak)
    row = tracking_row(0.01, 0.02)
    rms_limit, peak_limit = tracking_limits(nominal, DEFAULT, row)
    assert rms_limit == pytest.approx(want_rms, rel=1e-12)
    assert peak_limit == pytest.approx(want_peak, rel=1e-12)


def test_explicit_floors_and_factor_replace_the_defaults():
    settings = ScenarioSettings(lost_factor=4.0, lost_rms=0.5, lost_peak=0.7)
    nominal = tracking_row(0.1, 0.2)
    # 4 x 0.1 = 0.4 < 0.5: the floor; 4 x 0.2 = 0.8 > 0.7: the factor
    assert tracking_limits(nominal, settings, tracking_row(0.0, 0.0)) == pytest.approx(
        (0.5, 0.8), rel=1e-12)
    # the row's own reference plays no part once the floors are given
    assert tracking_limits(nominal, settings, tracking_row(0.0, 0.0, reference_rms=9.0,
                                                           reference_peak=9.0)) \
        == pytest.approx((0.5, 0.8), rel=1e-12)
    # without a nominal run: the floors
    assert tracking_limits(None, settings, tracking_row(0.0, 0.0)) == (0.5, 0.7)


@pytest.mark.parametrize("nominal", [
    None,
    tracking_row(NAN, NAN, status="diverged"),
    tracking_row(NAN, NAN, status="failed"),
    # a finished nominal run without a tracking record
    tracking_row(NAN, NAN, status="ok"),
    # the status is what counts: a diverged run's leftover numbers are not used
    tracking_row(0.5, 0.5, status="diverged"),
], ids=["none", "diverged", "failed", "no-record", "diverged-with-numbers"])
def test_a_nominal_run_that_did_not_finish_leaves_the_floors(nominal):
    row = tracking_row(0.05, 0.03)
    assert tracking_limits(nominal, DEFAULT, row) == (0.045, 0.064)
    out = classify(dict(row), nominal, DEFAULT)
    # 0.05 > 0.045: lost against the floor
    assert out["status"] == "lost_tracking"
    assert (out["rms_limit"], out["peak_limit"]) == (0.045, 0.064)


def test_a_nominal_run_that_itself_lost_tracking_still_sets_the_limits():
    nominal = tracking_row(0.1, 0.2, status="lost_tracking")
    assert tracking_limits(nominal, DEFAULT, tracking_row(0.0, 0.0)) == pytest.approx(
        (1.0, 2.0), rel=1e-12)


# -- classify ---------------------------------------------------------------------------


@pytest.mark.parametrize("rms, peak, status, over", [
    (0.05, 0.06, "lost_tracking", ["RMS 0.05 rad > 0.045 rad"]),   # RMS alone
    (0.03, 0.07, "lost_tracking", ["peak 0.07 rad > 0.064 rad"]),  # peak alone
    (0.05, 0.07, "lost_tracking", ["RMS 0.05 rad > 0.045 rad", "peak 0.07 rad > 0.064 rad"]),
    (0.03, 0.06, "ok", []),
    (0.045, 0.064, "ok", []),  # at the limits: not beyond them
    (math.inf, 0.01, "lost_tracking", ["RMS inf rad > 0.045 rad"]),  # beyond any limit
])
def test_classify_marks_a_run_beyond_either_limit(rms, peak, status, over):
    row = tracking_row(rms, peak)
    out = classify(row, None, DEFAULT)
    assert out is row  # in place
    assert out["status"] == status
    assert (out["rms_limit"], out["peak_limit"]) == (0.045, 0.064)
    if over:
        assert out["reason"] == "lost tracking after t = 1 s: " + ", ".join(over)
    else:
        assert out["reason"] == ""


def test_classify_against_the_nominal_run():
    nominal = tracking_row(0.02, 0.05)  # limits 0.2 and 0.5
    assert classify(tracking_row(0.19, 0.49), nominal, DEFAULT)["status"] == "ok"
    lost = classify(tracking_row(0.21, 0.49), nominal, DEFAULT)
    assert lost["status"] == "lost_tracking"
    assert lost["reason"] == "lost tracking after t = 1 s: RMS 0.21 rad > 0.2 rad"
    # the settle time in the reason is the one in effect
    later = ScenarioSettings(settle_time=2.5)
    assert classify(tracking_row(0.3, 0.1), nominal, later)["reason"].startswith(
        "lost tracking after t = 2.5 s: ")


@pytest.mark.parametrize("status", ["diverged", "failed"])
def test_a_run_that_did_not_finish_keeps_its_status_and_nan_limits(status):
    reason = "SimulationError: closed_loop: diverging" if status == "diverged" else \
        "ValueError: no loop"
    for rms, peak in ((NAN, NAN), (5.0, 5.0)):  # leftover numbers change nothing
        row = tracking_row(rms, peak, status=status, reason=reason)
        out = classify(row, tracking_row(0.001, 0.001), DEFAULT)
        assert out["status"] == status and out["reason"] == reason
        assert math.isnan(out["rms_limit"]) and math.isnan(out["peak_limit"])


def test_a_finished_run_without_a_tracking_record_is_left_alone():
    row = tracking_row(NAN, NAN)
    out = classify(row, None, DEFAULT)
    assert out["status"] == "ok" and math.isnan(out["rms_limit"])
    # without a reference record the default floors are unknown: not judged
    row = tracking_row(0.5, 0.5, reference_rms=NAN, reference_peak=NAN)
    out = classify(row, None, DEFAULT)
    assert out["status"] == "ok" and math.isnan(out["rms_limit"])
    # explicit floors need no reference record
    out = classify(tracking_row(0.5, 0.5, reference_rms=NAN, reference_peak=NAN), None,
                   ScenarioSettings(lost_rms=0.1, lost_peak=1.0))
    assert out["status"] == "lost_tracking" and (out["rms_limit"], out["peak_limit"]) == (0.1, 1.0)


def test_a_lost_row_back_under_the_limits_is_ok_again():
    row = tracking_row(0.05, 0.06)
    assert classify(row, None, DEFAULT)["status"] == "lost_tracking"
    # judged again against a larger nominal error (limits 0.5 and 0.6): back to ok
    again = classify(row, tracking_row(0.05, 0.06), DEFAULT)
    assert again["status"] == "ok" and again["reason"] == ""
    assert (again["rms_limit"], again["peak_limit"]) == pytest.approx((0.5, 0.6), rel=1e-12)


def test_classify_rows_uses_each_controllers_nominal_run_and_copies():
    spec = studies.StudySpec(name="c", controllers=("smc", "smc_rbf"), samples=1, space={},
                             metrics=("rms_e",))
    rows = [dict(tracking_row(0.1, 0.1), controller="smc"),
            dict(tracking_row(0.1, 0.1), controller="smc_rbf")]
    nominal = {"smc": tracking_row(0.02, 0.02), "smc_rbf": tracking_row(0.001, 0.001)}
    out = engine.classify_rows(spec, rows, nominal)
    # smc: limits 0.2, 0.2 -> ok; smc_rbf: the floors 0.045, 0.064 -> lost
    assert [r["status"] for r in out] == ["ok", "lost_tracking"]
    assert out[0]["rms_limit"] == pytest.approx(0.2, rel=1e-12)
    assert out[1]["rms_limit"] == 0.045
    assert all(r["status"] == "ok" and "rms_limit" not in r for r in rows)  # not changed


# -- tracking_record ----------------------------------------------------------------------


def synthetic_response(t, settle):
    """``qd`` and ``q`` with a known error, and a large transient before ``settle``.

    Link 0: ``qd = 0.3 sin(2 pi t)``, error ``0.1 sin(2 pi t + pi/3)``.
    Link 1: ``qd = 0.25``, error ``0.08``.
    Both errors carry ``1 - t / settle`` (1 at t = 0) before ``settle``.
    """
    transient = np.clip(1.0 - t / settle, 0.0, None)
    qd = np.vstack([0.3 * np.sin(2 * np.pi * t), np.full_like(t, 0.25)])
    e = np.vstack([0.1 * np.sin(2 * np.pi * t + np.pi / 3), np.full_like(t, 0.08)]) + transient
    return ct.TimeResponseData(t, np.vstack([qd, qd - e]), issiso=False,
                               output_labels=["qd[0]", "qd[1]", "q[0]", "q[1]"])


def test_tracking_record_of_a_sine_error_over_the_window():
    t = np.linspace(0.0, 1.8, 18001)
    resp = synthetic_response(t, 0.5)
    record = tracking_record(resp, ScenarioSettings(horizon=1.8, t_on=1.0, chatter_start=0.2,
                                                    settle_time=0.5))
    w = 2.0 * math.pi
    rms0 = sine_rms(0.1, w, math.pi / 3, 0.5, 1.8)
    assert 0.06 < rms0 < 0.08  # link 1 (0.08) has the larger RMS, link 0 the larger peak
    assert record["tracking_rms"] == pytest.approx(0.08, rel=1e-9)
    assert record["tracking_peak"] == pytest.approx(0.1, rel=1e-6)
    # the reference: link 0 has the smaller RMS, link 1 (constant 0.25) the smaller peak
    ref0 = sine_rms(0.3, w, 0.0, 0.5, 1.8)
    assert ref0 < 0.25
    assert record["reference_rms"] == pytest.approx(ref0, rel=1e-6)
    assert record["reference_peak"] == pytest.approx(0.25, rel=1e-12)
    assert set(record) == set(scenario.TRACKING_COLUMNS)

    # the link-0 error alone: its RMS in closed form
    alone = ct.TimeResponseData(t, np.vstack([np.zeros_like(t), 0.1 * np.sin(w * t + np.pi / 3)]),
                                issiso=False, output_labels=["qd[0]", "q[0]"])
    one = tracking_record(alone, ScenarioSettings(horizon=1.8, t_on=1.0, chatter_start=0.2,
                                                  settle_time=0.5))
    assert one["tracking_rms"] == pytest.approx(rms0, rel=1e-6)


def test_tracking_record_defaults_to_the_chattering_window_start():
    t = np.linspace(0.0, 1.8, 18001)
    resp = synthetic_response(t, 0.5)
    # settle_time None: the window starts at chatter_start = 0.2, inside the transient,
    # where link 1's error is 0.08 + (1 - 0.2 / 0.5) = 0.68
    record = tracking_record(resp, ScenarioSettings(horizon=1.8, t_on=1.0, chatter_start=0.2))
    assert record["tracking_peak"] == pytest.approx(0.68, rel=1e-9)
    # from t = 0 the whole transient counts: link 0's 1 + 0.1 sin(pi/3) at t = 0 (its error
    # falls from there: slope 0.1 2 pi cos(pi/3) - 2 < 0) beats link 1's 1 + 0.08
    record = tracking_record(resp, ScenarioSettings(horizon=1.8, t_on=1.0, chatter_start=0.2,
                                                    settle_time=0.0))
    assert record["tracking_peak"] == pytest.approx(1.0 + 0.1 * math.sin(math.pi / 3),
                                                    rel=1e-12)


def test_tracking_record_of_a_window_between_two_samples():
    # samples at 0, 1, 2 s; no sample in [1.5, 1.9]: the ends, interpolated, give the peak
    t = np.array([0.0, 1.0, 2.0])
    resp = ct.TimeResponseData(t, np.vstack([np.zeros(3), np.array([0.0, -2.0, 0.0])]),
                               issiso=False, output_labels=["qd[0]", "q[0]"])
    record = tracking_record(resp, ScenarioSettings(horizon=1.9, t_on=1.0, chatter_start=0.2,
                                                    settle_time=1.5))
    assert record["tracking_peak"] == pytest.approx(1.0, rel=1e-12)  # |e(1.5)| = 1
    # the trapezoid between the interpolated ends 1.0 and 0.2: sqrt((1 + 0.04) / 2)
    assert record["tracking_rms"] == pytest.approx(math.sqrt(0.52), rel=1e-12)
    assert record["reference_rms"] == 0.0 and record["reference_peak"] == 0.0


# -- exceptions and statuses ------------------------------------------------------------------


@pytest.mark.parametrize("reason, status", [
    ("bound", "diverged"),
    ("non-finite", "diverged"),
    ("solver", "failed"),
    ("rhs_calls", "failed"),
    ("wall_time", "failed"),
])
def test_simulation_status_of_each_reason(reason, status):
    assert simulation_status(SimulationError("stopped", reason=reason, t=0.1)) == status
    assert fjctl.SimulationError is SimulationError


def test_simulation_status_of_other_exceptions_is_failed():
    assert simulation_status(RuntimeError("boom")) == "failed"
    impostor = ValueError("not a simulation error")
    impostor.reason = "bound"  # an attribute alone does not make it a divergence
    assert simulation_status(impostor) == "failed"


@pytest.mark.parametrize("exc, status, reason", [
    (SimulationError("x diverging", reason="bound"), "diverged", "SimulationError: x diverging"),
    (SimulationError("x is NaN", reason="non-finite"), "diverged", "SimulationError: x is NaN"),
    (SimulationError("gave up", reason="solver"), "failed", "SimulationError: gave up"),
    (SimulationError("budget", reason="rhs_calls"), "failed", "SimulationError: budget"),
    (ValueError("bad loop"), "failed", "ValueError: bad loop"),
])
def test_run_one_records_each_exception_with_its_status(monkeypatch, exc, status, reason):
    from fjctl.scenario import TrackingScenario

    def simulate(self, **kwargs):
        raise exc

    # the run's scenario is simulated by TrackingScenario.simulate, the runner
    # of the studies and the chattering map
    monkeypatch.setattr(TrackingScenario, "simulate", simulate)
    row = scenario.run_one("smc", {}, DEFAULT, ("rms_e",))
    assert row["status"] == status and row["reason"] == reason
    for column in ("rms_e", "rms_e[0]", *scenario.TRACKING_COLUMNS):
        assert math.isnan(row[column])


# -- settings ----------------------------------------------------------------------------------


@pytest.mark.parametrize("values, match", [
    ({"settle_time": -0.1}, r"settings\.settle_time must be >= 0, got -0\.1"),
    ({"settle_time": 10.0}, r"settings\.settle_time must be before the horizon = 10\.0 s, got "
                            r"10\.0"),
    ({"settle_time": 12.0}, r"settings\.settle_time must be before the horizon"),
    ({"settle_time": math.nan}, r"settings\.settle_time must be a finite number, got nan"),
    ({"settle_time": "1"}, r"settings\.settle_time must be a finite number, got '1'"),
    ({"lost_factor": "ten"}, r"settings\.lost_factor must be a finite number, got 'ten'"),
    ({"lost_factor": None}, r"settings\.lost_factor must be a finite number, got None"),
    ({"lost_factor": True}, r"settings\.lost_factor must be a finite number, got True"),
    ({"lost_factor": math.inf}, r"settings\.lost_factor must be a finite number, got inf"),
    ({"lost_factor": 0.0}, r"settings\.lost_factor must be positive, got 0\.0"),
    ({"lost_factor": 0.5}, r"settings\.lost_factor must be >= 1 .*got 0\.5"),
    ({"lost_rms": 0.0}, r"settings\.lost_rms must be positive, got 0\.0"),
    ({"lost_rms": -0.1}, r"settings\.lost_rms must be positive"),
    ({"lost_peak": math.nan}, r"settings\.lost_peak must be a finite number, got nan"),
    ({"lost_peak": [0.1]}, r"settings\.lost_peak must be a finite number, got \[0\.1\]"),
])
def test_bad_outcome_settings_are_refused_with_the_field_named(values, match):
    with pytest.raises(ValueError, match=match):
        ScenarioSettings(**values)
    with pytest.raises(ValueError, match=match):
        ScenarioSettings.from_mapping(values)


def test_outcome_settings_defaults_and_settle_time():
    s = ScenarioSettings()
    assert (s.settle_time, s.lost_factor, s.lost_rms, s.lost_peak) == (None, 10.0, None, None)
    assert s.settle == s.chatter_start == 1.0
    assert ScenarioSettings(settle_time=0.0).settle == 0.0
    assert ScenarioSettings(settle_time=9.5).settle == 9.5
    assert ScenarioSettings(lost_factor=1).lost_factor == 1  # an integer is a number
    record = ScenarioSettings(settle_time=2.0, lost_rms=0.01).record()
    assert record["settle_time"] == 2.0 and record["lost_rms"] == 0.01
    assert record["lost_peak"] is None and record["lost_factor"] == 10.0


SPEC_HEAD = ('[study]\nname = "x"\ncontrollers = ["smc"]\nsamples = 1\nmetrics = ["rms_e"]\n'
             '[settings]\nhorizon = 3.0\nt_on = 1.5\nchatter_start = 0.5\n')


def test_a_spec_file_sets_the_outcome_settings(tmp_path):
    path = tmp_path / "outcomes.toml"
    path.write_text(SPEC_HEAD + "settle_time = 0.25\nlost_factor = 5\nlost_rms = 0.01\n"
                    "lost_peak = 0.02\n")
    spec = studies.StudySpec.from_toml(path)
    s = spec.settings
    assert (s.settle_time, s.lost_factor, s.lost_rms, s.lost_peak) == (0.25, 5, 0.01, 0.02)
    assert s.settle == 0.25
    assert spec.record()["settings"]["lost_factor"] == 5
    plain = tmp_path / "plain.toml"
    plain.write_text(SPEC_HEAD)
    default = studies.StudySpec.from_toml(plain)
    assert default.settings.settle == 0.5 and default.settings.lost_factor == 10.0
    # the outcome settings are part of the study: another digest, other chunks on disk
    assert spec.digest() != default.digest()


@pytest.mark.parametrize("line, error, match", [
    ('lost_factor = "ten"', ValueError, r"settings\.lost_factor must be a finite number, "
                                        r"got 'ten'"),
    ("lost_factor = 0.5", ValueError, r"settings\.lost_factor must be >= 1"),
    ("settle_time = -1.0", ValueError, r"settings\.settle_time must be >= 0"),
    ("settle_time = 3.0", ValueError, r"settings\.settle_time must be before the horizon = 3\.0 s"),
    ("lost_rms = 0", ValueError, r"settings\.lost_rms must be positive"),
    ("lost_peak = true", ValueError, r"settings\.lost_peak must be a finite number, got True"),
    ("lost_factr = 5.0", ValueError, r"unknown setting 'lost_factr'; did you mean 'lost_factor'"),
])
def test_a_spec_file_with_a_bad_outcome_setting_is_refused(tmp_path, line, error, match):
    path = tmp_path / "bad.toml"
    path.write_text(SPEC_HEAD + line + "\n")
    with pytest.raises(error, match=match):
        studies.StudySpec.from_toml(path)


def test_the_cli_refuses_a_bad_outcome_setting_with_status_2(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(SPEC_HEAD + "settle_time = 7.0\n")
    cli = subprocess.run([sys.executable, "-m", "fjctl", "study", str(path), "--quiet"],
                         capture_output=True, text=True, timeout=120, cwd=tmp_path)
    assert cli.returncode == 2
    assert "settings.settle_time must be before the horizon = 3.0 s, got 7.0" in cli.stderr


def test_the_cli_closing_line_counts_every_status(tmp_path, monkeypatch, capsys):
    from fjctl.studies import cli

    path = tmp_path / "spec.toml"
    path.write_text(SPEC_HEAD)
    table = pd.DataFrame({"status": ["diverged", "ok", "lost_tracking", "diverged"]})
    nominal = {"smc": {"status": "lost_tracking", "reason": "lost tracking after t = 1 s: "
                                                            "RMS 0.29 rad > 0.045 rad"},
               "smc_rbf": {"status": "ok", "reason": ""}}
    monkeypatch.setattr(engine, "run_study",
                        lambda spec, out, **kwargs: SimpleNamespace(table=table,
                                                                    nominal=nominal))
    args = argparse.Namespace(spec=str(path), samples=None, workers=None, out=str(tmp_path / "o"),
                              scheduler=None, no_resume=False, quiet=False)
    assert cli._cmd_study(args) == 0
    err = capsys.readouterr().err
    # in the order of the statuses, zeros included
    assert "4 runs (1 ok, 1 lost_tracking, 2 diverged, 0 failed)" in err
    # a controller that does not track even on the nominal arm is named, the others not
    assert "the nominal run of smc is lost_tracking (lost tracking after t = 1 s: RMS 0.29" in err
    assert "smc_rbf is" not in err


# -- a real study -----------------------------------------------------------------------------

SHORT = ScenarioSettings(horizon=0.6, Ts=2e-4, t_on=0.3, chatter_start=0.1)


def _inprocess_client():
    from distributed import Client

    return Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0")


def _stable(table):
    return table.drop(columns=list(engine.VOLATILE_COLUMNS))


def outcome_spec():
    """SMC+RBF on its nominal arm, with a 30 kg payload, with 1 % of the motor inertia, both."""
    return studies.StudySpec(
        name="outcomes", controllers=("smc_rbf",), samples=1, seed=3,
        space={"payload": studies.Grid((0.0, 30.0)), "scale_J": studies.Grid((1.0, 0.01))},
        metrics=("rms_e",), settings=SHORT, chunk_size=2)


@pytest.fixture(scope="module")
def outcome_study(tmp_path_factory):
    out = tmp_path_factory.mktemp("outcomes")
    with _inprocess_client() as client:
        result = studies.run_study(outcome_spec(), out, client=client, progress=False)
    return result, out


def _row(table, payload, scale_j):
    rows = table[(table["payload"] == payload) & (table["scale_J"] == scale_j)]
    assert len(rows) == 1
    return rows.iloc[0]


def test_a_real_study_classifies_its_runs_against_the_nominal_run(outcome_study):
    result, _ = outcome_study
    table = result.table
    assert len(table) == 4 and list(table["run"]) == [0, 1, 2, 3]  # the nominal is not a row
    ok, lost = _row(table, 0.0, 1.0), _row(table, 30.0, 1.0)
    assert ok["status"] == "ok", ok["reason"]
    assert lost["status"] == "lost_tracking", lost["reason"]
    assert lost["reason"].startswith("lost tracking after t = 0.1 s: ")
    for payload in (0.0, 30.0):
        # a hundredth of the motor inertia: the motor runs away at once
        soft = _row(table, payload, 0.01)
        assert soft["status"] == "diverged", soft["reason"]
        assert soft["reason"].startswith("SimulationError: ")
        assert math.isnan(soft["rms_limit"]) and math.isnan(soft["tracking_rms"])

    nominal = result.nominal["smc_rbf"]
    assert nominal["status"] == "ok" and nominal["chunk"] == engine.NOMINAL_CHUNK
    assert nominal["run"] == -1 and nominal["payload"] == 0.0 and nominal["scale_J"] == 1.0
    # the study's run at the nominal values is the nominal run (deterministic without noise)
    assert ok["tracking_rms"] == nominal["tracking_rms"]
    assert ok["tracking_peak"] == nominal["tracking_peak"]

    # the reference of trajectory (74) over [0.1, 0.6]: its RMS in closed form (smaller
    # link), its peak the amplitude (the window is longer than the period 0.4 s)
    ref_rms = min(sine_rms(A74, W74, p, 0.1, 0.6) for p in PHASES74)
    for row in (ok, lost):
        assert row["reference_rms"] == pytest.approx(ref_rms, rel=1e-5)
        assert row["reference_peak"] == pytest.approx(A74, rel=1e-6)
        want_rms = max(10.0 * nominal["tracking_rms"], ref_rms)
        want_peak = max(10.0 * nominal["tracking_peak"], A74)
        assert row["rms_limit"] == pytest.approx(want_rms, rel=1e-5)
        assert row["peak_limit"] == pytest.approx(want_peak, rel=1e-6)
    assert ok["tracking_rms"] <= ok["rms_limit"] and ok["tracking_peak"] <= ok["peak_limit"]
    assert lost["tracking_rms"] > lost["rms_limit"] or lost["tracking_peak"] > lost["peak_limit"]
    # a payload 30 times the arm's tip mass is worse than holding the arm still
    assert lost["tracking_rms"] > ref_rms


def test_the_summary_has_the_nominal_run_and_counts_every_status(outcome_study):
    result, out = outcome_study
    summary = json.loads((out / "summary.json").read_text())
    counts = {"ok": 1, "lost_tracking": 1, "diverged": 2, "failed": 0}
    assert summary["totals"]["statuses"] == counts
    assert [g["statuses"] for g in summary["groups"]] == [counts]
    assert list(summary["nominal"]) == ["smc_rbf"]
    record = summary["nominal"]["smc_rbf"]
    assert record["status"] == "ok" and record["reason"] == ""
    for key in scenario.TRACKING_COLUMNS:
        assert record[key] == result.nominal["smc_rbf"][key]
    assert summary["execution"]["chunks"] == 3  # two chunks of two runs, and the nominal
    assert summary == json.loads(json.dumps(result.summary))
    assert (out / "figures" / "outcomes.png").is_file()
    saved = pd.read_parquet(out / "runs.parquet")
    assert list(saved["status"]) == list(result.table["status"])
    assert {"rms_limit", "peak_limit", *scenario.TRACKING_COLUMNS} <= set(saved.columns)


def test_a_study_resumes_with_its_nominal_chunk(outcome_study, tmp_path):
    first, out = outcome_study
    spec = outcome_spec()
    work = tmp_path / "copy"
    shutil.copytree(out, work)
    chunk_dir = work / "chunks" / spec.digest()
    assert sorted(p.name for p in chunk_dir.glob("*.parquet")) == [
        "chunk-000000.parquet", "chunk-000001.parquet", "nominal.parquet"]
    # the chunk files hold the rows as the scenario returned them, before classification
    stored = pd.read_parquet(chunk_dir / "chunk-000001.parquet")
    assert "rms_limit" not in stored
    assert _row(stored, 30.0, 1.0)["status"] == "ok"  # lost_tracking only in the table
    nominal_file = chunk_dir / "nominal.parquet"
    assert list(pd.read_parquet(nominal_file)["chunk"]) == [engine.NOMINAL_CHUNK]

    def again():
        with _inprocess_client() as client:
            return studies.run_study(spec, work, client=client, progress=False, figures=False)

    whole = again()
    assert whole.summary["execution"]["chunks_resumed"] == 3
    pd.testing.assert_frame_equal(_stable(whole.table), _stable(first.table), check_exact=True)

    # without the nominal chunk: it alone runs again, with the same result
    nominal_file.unlink()
    rerun = again()
    assert rerun.summary["execution"]["chunks_resumed"] == 2
    assert nominal_file.is_file()
    pd.testing.assert_frame_equal(_stable(rerun.table), _stable(first.table), check_exact=True)

    # the nominal rows are read back from nominal.parquet: a larger nominal error there
    # (1 rad) makes limits of 10 rad, under which the heavy run is ok again
    rows = pd.read_parquet(nominal_file)
    rows["tracking_rms"] = 1.0
    rows["tracking_peak"] = 1.0
    rows.to_parquet(nominal_file, engine="pyarrow", index=False)
    lenient = again()
    assert lenient.summary["execution"]["chunks_resumed"] == 3
    assert lenient.nominal["smc_rbf"]["tracking_rms"] == 1.0
    heavy = _row(lenient.table, 30.0, 1.0)
    assert heavy["status"] == "ok" and heavy["reason"] == ""
    assert heavy["rms_limit"] == 10.0 and heavy["peak_limit"] == 10.0
    assert list(lenient.table["status"]).count("diverged") == 2


def test_the_nominal_run_is_itself_judged_against_the_floors(outcome_study):
    result, _ = outcome_study
    nominal = result.nominal["smc_rbf"]
    # SMC+RBF on its nominal arm tracks: within both floors, so "ok"
    assert nominal["status"] == "ok"
    assert nominal["tracking_rms"] <= nominal["rms_limit"] == nominal["reference_rms"]
    assert nominal["tracking_peak"] <= nominal["peak_limit"] == nominal["reference_peak"]
    assert result.summary["nominal"]["smc_rbf"]["status"] == "ok"
    # a nominal row beyond a floor is marked, and still sets the relative limits
    worse = classify(dict(nominal, tracking_rms=2 * nominal["reference_rms"]), None,
                     result.spec.settings)
    assert worse["status"] == "lost_tracking" and "RMS" in worse["reason"]
    assert tracking_limits(worse, result.spec.settings, tracking_row(0.0, 0.0))[0] == \
        pytest.approx(result.spec.settings.lost_factor * worse["tracking_rms"], rel=1e-12)
