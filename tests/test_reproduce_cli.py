"""End to end: ``fjctl reproduce --quick`` writes every figure, table and result.

Runs in this process (``--jobs 1``) so that kernels compiled by other tests of
the session are reused.
"""

from __future__ import annotations

import json
import os

import pytest

from fjctl.cli import main
from fjctl.experiments.figures import FIGURE_NAMES
from fjctl.experiments.report import TOP_LEVEL_KEYS

VERDICTS = {"reproduced", "partly reproduced", "not reproduced", "not evaluated"}


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("section7")
    status = main(["reproduce", "--quick", "--out", str(out), "--jobs", "1"])
    return status, out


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


def test_results_json_has_every_top_level_key(quick_run):
    _, out = quick_run
    results = json.loads((out / "results.json").read_text())
    for key in TOP_LEVEL_KEYS:
        assert results.get(key) is not None, key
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
    assert {p.name for p in out.iterdir()} == listed


def test_tables_and_report_show_paper_beside_ours(quick_run):
    _, out = quick_run
    tables = (out / "tables.md").read_text()
    assert "Table 1" in tables and "Table 2" in tables and "1.379" in tables
    report = (out / "report.md").read_text()
    for cid in ("7.1-a", "7.2-a", "7.2-c", "7.3-b"):
        assert f"## {cid}" in report


def test_reproduce_only_one_section(tmp_path):
    out = tmp_path / "only71"
    assert main(["reproduce", "--quick", "--only", "7.1", "--out", str(out), "--jobs", "1",
                 "--formats", "png"]) == 0
    assert (out / "fig04_tracking_error.png").is_file()
    assert not (out / "fig08_ekf_position_link1.png").exists()
    results = json.loads((out / "results.json").read_text())
    assert results["scenarios"]["7.2"] is None and results["tables"]["table1"] is None
    verdicts = {c["id"]: c["verdict"] for c in results["claims"]}
    assert verdicts["7.2-a"] == "not evaluated" and verdicts["7.1-a"] != "not evaluated"
