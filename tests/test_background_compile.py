"""The step loop compiled in a helper process on a machine's first simulation.

The unit tests replace the helper process and the compiler by stand-ins and
check when a helper is started and what ``join`` leaves behind; the slow
test runs the real thing in fresh processes with empty caches and reads
numba's cache statistics: the simulating process loads the loop the helper
compiled, and the solution is the one of a process that compiled the loop
itself.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import pytest

from fjctl import _background


class _Helper:
    """Stands in for subprocess.Popen: records the command and its waits."""

    started: list[list[str]] = []

    def __init__(self, cmd, **kwargs):
        self.cmd = cmd
        self.waited = False
        _Helper.started.append(cmd)

    def wait(self, timeout=None):
        self.waited = True
        return 0


@pytest.fixture
def helper_env(monkeypatch, tmp_path):
    monkeypatch.setenv("FJCTL_CACHE_DIR", str(tmp_path))
    monkeypatch.delenv(_background.ENV_SWITCH, raising=False)
    monkeypatch.setattr(_background, "_HELPERS", {})
    monkeypatch.setattr(_background, "_DONE", set())
    monkeypatch.setattr(_background, "_cpus", lambda: 2)
    monkeypatch.setattr("fjctl.integrators.caching.disk_cache_enabled", lambda: True)
    monkeypatch.setattr(_background.subprocess, "Popen", _Helper)
    loops: list[str] = []
    monkeypatch.setattr("fjctl.integrators.compiled_loop", loops.append)
    _Helper.started = []
    return loops


def test_a_helper_compiles_the_loop_of_a_compiled_method_once(helper_env):
    assert _background.start("BDF")
    assert _Helper.started == [[sys.executable, "-m", "fjctl._background", "BDF"]]
    # started once per process and method
    assert not _background.start("BDF")
    helper = _background._HELPERS["BDF"]
    _background.join("BDF")
    # the helper was waited for, then the loop loaded here, and marked on disk
    assert helper.waited and helper_env == ["BDF"]
    assert _background.marker("BDF").exists()
    assert not _background.start("BDF")
    _background.join("BDF")
    assert helper_env == ["BDF"]


@pytest.mark.parametrize("why", ["marker", "switch", "one cpu", "no disk cache", "method"])
def test_no_helper_where_it_cannot_help(helper_env, monkeypatch, why):
    method = "RK45"
    if why == "marker":
        _background.marker(method).parent.mkdir(parents=True)
        _background.marker(method).touch()
    elif why == "switch":
        monkeypatch.setenv(_background.ENV_SWITCH, "0")
    elif why == "one cpu":
        monkeypatch.setattr(_background, "_cpus", lambda: 1)
    elif why == "no disk cache":
        monkeypatch.setattr("fjctl.integrators.caching.disk_cache_enabled", lambda: False)
    else:
        method = "LSODA"  # SciPy's: nothing to compile
    assert not _background.start(method)
    assert _Helper.started == []
    _background.join(method)
    assert helper_env == ([] if method == "LSODA" else [method])


def test_the_marker_names_the_method_and_changes_with_the_toolchain(helper_env, monkeypatch):
    bdf, rk45 = _background.marker("BDF"), _background.marker("RK45")
    assert bdf != rk45 and bdf.name.startswith("BDF-") and rk45.name.startswith("RK45-")
    monkeypatch.setattr("fjctl._cache.toolchain", lambda: ("another numba",))
    assert _background.marker("BDF") != bdf


def test_the_helper_command_refuses_an_unknown_method():
    done = subprocess.run([sys.executable, "-m", "fjctl._background", "Radau"],
                          capture_output=True, text=True, check=False, timeout=120)
    assert done.returncode == 2
    assert "usage: python -m fjctl._background {RK45,BDF}" in done.stderr


_SIMULATE = textwrap.dedent(
    """
    import json
    import fjctl
    from fjctl import _background
    from fjctl.baselines import spc_ffc_controller
    from fjctl.closedloop import SolverSettings, closed_loop, closed_loop_x0, simulate
    from fjctl.integrators import compiled_loop
    from fjctl.closedloop import compiled as c_path

    # the numba-fused path, whose step loop the helper compiles (the C path
    # has integrators of its own)
    c_path.c_obstacle = lambda sys: "the numba path, on purpose"
    robot = fjctl.models.paper_two_link()
    loop = closed_loop(robot, spc_ffc_controller(robot))
    resp = simulate(loop, 0.05, closed_loop_x0(loop), solver=SolverSettings("BDF"))
    stats = compiled_loop("BDF").stats
    print(json.dumps({
        "hits": sum(stats.cache_hits.values()),
        "misses": sum(stats.cache_misses.values()),
        "marker": _background.marker("BDF").exists(),
        "x_end": resp.states[:, -1].tolist(),
    }))
    """
)


def _simulate(cache, background: bool) -> dict:
    env = dict(os.environ, FJCTL_CACHE_DIR=str(cache), NUMBA_CACHE_DIR=str(cache / "numba"),
               NUMBA_OPT="1", FJCTL_BACKGROUND_COMPILE="1" if background else "0")
    done = subprocess.run([sys.executable, "-c", _SIMULATE], env=env, capture_output=True,
                          text=True, check=False, timeout=900)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow
@pytest.mark.skipif(len(os.sched_getaffinity(0)) < 2, reason="a helper needs a second CPU")
def test_the_first_simulation_loads_the_loop_its_helper_compiled(tmp_path):
    helped = _simulate(tmp_path / "helped", background=True)
    alone = _simulate(tmp_path / "alone", background=False)
    # the helper compiled and cached the loop; the simulating process loaded it
    assert helped["hits"] >= 1 and helped["misses"] == 0 and helped["marker"]
    # without a helper the process compiles it (and marks it for the next one)
    assert alone["misses"] >= 1 and alone["hits"] == 0 and alone["marker"]
    # the same machine code: the same solution
    assert helped["x_end"] == alone["x_end"]
