"""End to end: ``fjctl reproduce --quick`` writes every figure, table and result.

Runs in this process (``--jobs 1``) so that kernels compiled by other tests of
the session are reused.  The default tests run the continuous reading
(``--no-sampled``); the quick reproduction with its sampled reading, whose
discrete EKF loops take minutes to compile at the tests' optimisation level,
is the slow test at the end of the reproduction tests.
"""

from __future__ import annotations

import contextlib
import io
import json
import os

import pytest

from fjctl.cli import main
from fjctl.experiments.figures import FIGURE_NAMES
from fjctl.experiments.report import TOP_LEVEL_KEYS

VERDICTS = {"reproduced", "partly reproduced", "not reproduced", "not evaluated"}


@pytest.fixture(scope="module")
def quick_run_streams(tmp_path_factory):
    """The quick reproduction, with what it wrote to stdout and stderr."""
    out = tmp_path_factory.mktemp("section7")
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = main(["reproduce", "--quick", "--out", str(out), "--jobs", "1",
                       "--no-sampled"])
    return status, out, stdout.getvalue(), stderr.getvalue()


@pytest.fixture(scope="module")
def quick_run(quick_run_streams):
    return quick_run_streams[:2]


def test_progress_goes_to_stderr_as_lines_without_a_bar(quick_run_streams):
    status, out, stdout, stderr = quick_run_streams
    assert status == 0
    assert stdout == ""
    lines = stderr.splitlines()
    assert lines[0].startswith("fjctl reproduce: sections 7.1, 7.2, 7.3, quick settings")
    assert any(line.endswith("simulating 3 s ...") for line in lines)
    assert any(line.startswith("Section 7.3:") for line in lines)
    # every claim's verdict is listed, as in report.md
    results = json.loads((out / "results.json").read_text())
    for claim in results["claims"]:
        assert any(line.split()[:1] == [claim["id"]] and claim["verdict"] in line
                   for line in lines), claim["id"]
        assert claim["sampled"] is None
    assert lines[-1].startswith("fjctl reproduce: done in") and "report.md" in lines[-1]
    # stderr is not a terminal here: no progress bar (no carriage returns)
    assert "\r" not in stderr


def test_reproduce_quick_exits_zero_and_writes_every_file(quick_run):
    status, out = quick_run
    assert status == 0
    for number in range(4, 16):
        for ext in ("png", "pdf"):
            path = out / f"{FIGURE_NAMES[number]}.{ext}"
            assert path.is_file() and path.stat().st_size > 1000, path
    assert FIGURE_NAMES[4] == "fig04_tracking_error"
    for name in ("tables.md", "results.json", "report.md"):
        assert (out / name).is_file()
    assert not (out / "sampled").exists()


def test_results_json_has_every_top_level_key(quick_run):
    _, out = quick_run
    results = json.loads((out / "results.json").read_text())
    for key in TOP_LEVEL_KEYS:
        # "sampled" is null for the continuous reading alone (--no-sampled)
        assert key in results and (key == "sampled" or results[key] is not None), key
    assert results["sampled"] is None
    meta = results["meta"]
    assert meta["quick"] is True and meta["total_wall_time_s"] > 0
    # workers included: a quick run compiles and simulates for many CPU seconds
    assert meta["cpu_time_s"] > 1.0
    # steal is read from /proc/stat where there is one
    assert ("steal_time_s" in meta) == os.path.exists("/proc/stat")
    assert {"fjctl", "python-control", "numpy"} <= set(meta["versions"])
    assert set(results["scenarios"]) == {"7.1", "7.2", "7.3"}
    assert results["tables"]["table1"] is not None and results["tables"]["table2"] is not None
    for run in results["runs"].values():
        assert run["rhs_calls"] > 0 and "method" in run["solver"]
    assert {c["verdict"] for c in results["claims"]} <= VERDICTS
    listed = set(results["files"])
    assert {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} == listed
    assert results["settings"]["sampled_reading"]["enabled"] is False


def test_tables_and_report_show_paper_beside_ours(quick_run):
    _, out = quick_run
    tables = (out / "tables.md").read_text()
    assert "Table 1" in tables and "Table 2" in tables and "1.379" in tables
    report = (out / "report.md").read_text()
    for cid in ("7.1-a", "7.2-a", "7.2-c", "7.3-b"):
        assert f"## {cid}" in report
    assert "| claim | section | verdict | why |" in report  # one reading: one verdict


def test_reproduce_only_one_section(tmp_path):
    out = tmp_path / "only71"
    assert main(["reproduce", "--quick", "--only", "7.1", "--out", str(out), "--jobs", "1",
                 "--formats", "png", "--no-sampled"]) == 0
    assert (out / "fig04_tracking_error.png").is_file()
    assert not (out / "fig08_ekf_position_link1.png").exists()
    results = json.loads((out / "results.json").read_text())
    assert results["scenarios"]["7.2"] is None and results["tables"]["table1"] is None
    # --no-sampled: the continuous reading alone
    assert not (out / "sampled").exists() and results["sampled"] is None
    assert results["settings"]["sampled_reading"]["enabled"] is False
    assert all(c["sampled"] is None for c in results["claims"])
    assert "--no-sampled" in results["meta"]["command"]
    verdicts = {c["id"]: c["verdict"] for c in results["claims"]}
    assert verdicts["7.2-a"] == "not evaluated" and verdicts["7.1-a"] != "not evaluated"


@pytest.mark.slow
def test_quick_reproduction_with_the_sampled_reading(tmp_path, quick_run):
    # The default command: both readings.  Every claim has a sampled verdict beside the
    # continuous one, and the continuous reading is that of the run without the sampled
    # reading.
    out = tmp_path / "both"
    stdout, stderr = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
        status = main(["reproduce", "--quick", "--out", str(out), "--jobs", "1"])
    assert status == 0
    results = json.loads((out / "results.json").read_text())
    alone = json.loads((quick_run[1] / "results.json").read_text())
    lines = stderr.getvalue().splitlines()
    for claim, before in zip(results["claims"], alone["claims"], strict=True):
        claim, before = dict(claim), dict(before)
        sampled = claim.pop("sampled")
        assert before.pop("sampled") is None
        if claim["id"] != "7.2-c":  # a timing: a measurement of this moment
            assert claim == before, claim["id"]
        assert sampled["id"] == claim["id"] and sampled["reading"] == "sampled"
        assert sampled["verdict"] in VERDICTS - {"not evaluated"}, claim["id"]
        # the sampled verdict is on the line after the continuous one
        at = next(i for i, line in enumerate(lines) if line.split()[:1] == [claim["id"]])
        assert lines[at + 1].split()[:1] == ["sampled:"]
        assert sampled["verdict"] in lines[at + 1], claim["id"]
    for key, run in results["runs"].items():
        assert key.endswith("_sampled") == (run["solver"]["method"] == "discrete"), key
        if not key.endswith("_sampled"):
            assert run["settings"] == alone["runs"][key]["settings"], key
    assert all(results[key] is not None for key in TOP_LEVEL_KEYS)
    assert results["sampled"]["setting"] == results["settings"]["sampled_reading"]
    assert results["sampled"]["setting"]["enabled"] is True
    assert results["meta"]["sampled_reading"] is True
    assert {k: v["reading"] for k, v in results["sampled"]["scenarios"].items()} == {
        "7.1": "sampled", "7.2": "sampled", "7.3": "sampled"}
    assert all(results["sampled"]["tables"][t] is not None for t in ("table1", "table2"))
    # the sampled figures: same names, in sampled/; every file listed
    for number in range(4, 16):
        for ext in ("png", "pdf"):
            path = out / "sampled" / f"{FIGURE_NAMES[number]}.{ext}"
            assert path.is_file() and path.stat().st_size > 1000, path
    listed = set(results["files"])
    assert {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()} == listed
    # report.md: both readings side by side, per claim
    report = (out / "report.md").read_text()
    assert "| claim | section | continuous | sampled | why (continuous) | why (sampled) |" \
        in report
    for claim in results["claims"]:
        row = next(line for line in report.splitlines() if line.startswith(f"| {claim['id']} |"))
        cells = [c.strip() for c in row.strip("|").split("|")]
        assert cells[2:4] == [f"**{claim['verdict']}**", f"**{claim['sampled']['verdict']}**"]
    assert "# The sampled reading" in (out / "tables.md").read_text()


def test_verdicts_that_do_not_reproduce_are_results_not_failures(quick_run):
    # the quick run has claims that do not reproduce (7.2-d at least) and still exits 0
    status, out = quick_run
    verdicts = {c["id"]: c["verdict"] for c in json.loads((out / "results.json").read_text())
                ["claims"]}
    assert verdicts["7.2-d"] == "not reproduced"
    assert status == 0


def test_a_failing_simulation_exits_one_with_the_error(tmp_path, monkeypatch, capsys):
    from fjctl.closedloop import SimulationError

    def failing_run(key, *args, **kwargs):
        raise SimulationError(f"{key}: non-finite state at t = 0.25 s (stand-in)")

    monkeypatch.setattr("fjctl.experiments.runs.run_loop", failing_run)
    status = main(["reproduce", "--quick", "--only", "7.1", "--out", str(tmp_path / "o"),
                   "--jobs", "1", "--formats", "png"])
    assert status == 1
    err = capsys.readouterr().err
    assert "a simulation failed" in err and "t = 0.25 s" in err
    # nothing was written as if the reproduction had succeeded
    assert not (tmp_path / "o" / "results.json").exists()


def test_a_worker_process_that_dies_exits_one(tmp_path, monkeypatch, capsys):
    from concurrent.futures.process import BrokenProcessPool

    def crash(*args, **kwargs):
        raise BrokenProcessPool("A child process terminated abruptly")

    monkeypatch.setattr("fjctl.experiments.reproduce.execute", crash)
    status = main(["reproduce", "--quick", "--only", "7.1", "--out", str(tmp_path / "o"),
                   "--jobs", "2", "--formats", "png"])
    assert status == 1
    assert "BrokenProcessPool: A child process terminated abruptly" in capsys.readouterr().err


# -- arguments are validated before any simulation starts -----------------------------------


@pytest.fixture
def no_simulation(monkeypatch):
    """Make any start of the reproduction fail the test."""
    def forbidden(*args, **kwargs):
        raise AssertionError("the reproduction started despite bad arguments")

    monkeypatch.setattr("fjctl.experiments.reproduce.reproduce", forbidden)
    monkeypatch.setattr("fjctl.experiments.reproduce.execute", forbidden)
    monkeypatch.setattr("fjctl.experiments.plan.execute", forbidden)


def _usage_error(argv, capsys):
    with pytest.raises(SystemExit) as info:
        main(argv)
    return info.value.code, capsys.readouterr().err


@pytest.mark.parametrize(
    ("option", "value", "message"),
    [
        ("--jobs", "0", "expected an integer >= 1, got 0"),
        ("--jobs", "-3", "expected an integer >= 1, got -3"),
        ("--jobs", "two", "expected an integer >= 1, got 'two'"),
        ("--formats", ",", "without empty entries"),
        ("--formats", "", "without empty entries"),
        ("--formats", "png,,pdf", "without empty entries"),
        ("--formats", "bmpx", "unsupported figure format(s) bmpx"),
        ("--formats", "png,bmpx", "unsupported figure format(s) bmpx"),
    ],
)
def test_bad_option_is_a_usage_error_before_any_simulation(
    option, value, message, tmp_path, capsys, no_simulation
):
    code, err = _usage_error(["reproduce", "--quick", "--out", str(tmp_path / "o"),
                              option, value], capsys)
    assert code == 2
    assert f"argument {option}: " in err and message in err
    assert not (tmp_path / "o").exists()


def test_unwritable_output_directory_is_a_usage_error_before_any_simulation(
    tmp_path, capsys, no_simulation
):
    # below a regular file: not writable whoever runs the test (root included)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    code, err = _usage_error(["reproduce", "--quick", "--out", str(blocker / "out")], capsys)
    assert code == 2
    assert "argument --out: " in err and "not a writable directory" in err
    code, err = _usage_error(["reproduce", "--quick", "--out", str(blocker)], capsys)
    assert code == 2 and "argument --out: " in err


def test_formats_accept_what_matplotlib_writes(tmp_path, monkeypatch):
    import matplotlib.figure

    from fjctl.experiments.figures import check_formats

    seen = {}

    def record(out_dir, **kwargs):
        seen.update(kwargs)
        return {"claims": []}

    monkeypatch.setattr("fjctl.experiments.reproduce.reproduce", record)
    assert main(["reproduce", "--quick", "--out", str(tmp_path), "--jobs", "3",
                 "--formats", " SVG ,png,svg"]) == 0
    assert seen["formats"] == ("svg", "png") and seen["jobs"] == 3
    supported = matplotlib.figure.Figure().canvas.get_supported_filetypes()
    assert check_formats(list(supported)) == tuple(supported)


def test_the_python_entry_validates_too(tmp_path, monkeypatch):
    from fjctl.experiments.reproduce import reproduce

    def forbidden(*args, **kwargs):
        raise AssertionError("the reproduction started despite bad arguments")

    monkeypatch.setattr("fjctl.experiments.reproduce.execute", forbidden)
    (tmp_path / "f").write_text("")
    cases = [
        ({"jobs": 0}, ValueError, "jobs must be an integer >= 1"),
        ({"jobs": 1.5}, TypeError, "jobs must be an integer >= 1"),
        ({"jobs": True}, TypeError, "jobs must be an integer >= 1"),
        ({"formats": []}, ValueError, "formats must name at least one"),
        ({"formats": "png"}, TypeError, "formats must be a sequence"),
        ({"formats": ["bmpx"]}, ValueError, "unsupported figure format"),
        ({"sections": ["7.4"]}, ValueError, "sections must be"),
        ({"sections": []}, ValueError, "sections must be"),
        ({"sampled": "yes"}, TypeError, "sampled must be a bool"),
        ({"out_dir": tmp_path / "f" / "o"}, ValueError, "out_dir .* is not a writable directory"),
    ]
    for kwargs, error, message in cases:
        kwargs.setdefault("out_dir", tmp_path / "o")
        with pytest.raises(error, match=message):
            reproduce(quick=True, progress=lambda line: None, **kwargs)


# -- fjctl derive ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def regenerated(tmp_path_factory):
    """``fjctl derive planar_2`` into a temporary copy of the generated package."""
    root = tmp_path_factory.mktemp("generated")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("fjctl.derive.generated_path", lambda name: root / f"{name}.py")
        status = main(["derive", "planar_2"])
    return status, root


def _derive(argv, root, monkeypatch, capsys):
    monkeypatch.setattr("fjctl.derive.generated_path", lambda name: root / f"{name}.py")
    status = main(["derive", *argv])
    out = capsys.readouterr()
    return status, out.out, out.err


def test_derive_writes_a_module_that_check_finds_fresh(regenerated, monkeypatch, capsys):
    status, root = regenerated
    assert status == 0
    text = (root / "planar_2.py").read_text()
    assert "# inputs-sha256: " in text and "def " in text
    # and its C twin, with the same hash
    c_text = (root / "planar_2.c").read_text()
    assert f"// inputs-sha256: {text.split('# inputs-sha256: ', 1)[1][:64]}\n" in c_text
    status, out, _ = _derive(["--check", "planar_2"], root, monkeypatch, capsys)
    assert status == 0 and out.startswith("ok    planar_2: fresh")


def test_derive_check_reports_a_stale_module(regenerated, tmp_path, monkeypatch, capsys):
    _, root = regenerated
    stale = tmp_path / "planar_2.py"
    text = (root / "planar_2.py").read_text()
    header = text.split("# inputs-sha256: ", 1)[1][:64]
    stale.write_text(text.replace(header, "0" * 64))
    status, out, err = _derive(["--check", "planar_2"], tmp_path, monkeypatch, capsys)
    assert status == 1
    assert f"STALE planar_2: planar_2.py stale (header {'0' * 64}, derivation {header})" in out
    assert "regenerate with: fjctl derive" in err


def test_derive_check_reports_a_missing_module(tmp_path, monkeypatch, capsys):
    status, out, _ = _derive(["--check", "planar_2"], tmp_path, monkeypatch, capsys)
    assert status == 1 and "STALE planar_2: missing" in out


def test_derive_rejects_an_unknown_model(tmp_path, monkeypatch, capsys):
    for argv in (["--check", "planar_9"], ["planar_9"], ["planar_2", "nope"]):
        status, out, err = _derive(argv, tmp_path, monkeypatch, capsys)
        assert status == 2 and "unknown model(s)" in err and "paper_two_link" in err
        assert out == ""
    assert not list(tmp_path.iterdir())  # nothing derived, nothing written
