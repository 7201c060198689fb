"""What a python-control user meets on every loop: linearisation names, offline docs, progress.

* ``control.linearize`` of an fjctl block keeps its signal names, and its
  matrices are those of the analytic linearisation of (1)-(2) at rest.
* The documentation's equations are typeset by a MathJax shipped with the
  build (``sphinx-mathjax-offline``), not fetched from a CDN.
* The reproduction's progress goes through tqdm to standard error: lines
  always (unless quiet), a bar only on a terminal or when asked.
"""

from __future__ import annotations

import ast
import io
import queue
from dataclasses import dataclass
from pathlib import Path

import control as ct
import numpy as np
import pytest

from fjctl.experiments.plan import Task, execute
from fjctl.experiments.progress import (
    ProgressReport,
    QueueProgress,
    advance,
    relay,
    write_line,
)
from fjctl.models import paper_two_link
from fjctl.plant import plant

ROOT = Path(__file__).resolve().parents[1]

# -- control.linearize keeps the signal names ----------------------------------------------


def _paper_M(q):
    """M(q) of the paper's Section 7 arm, as printed."""
    c2 = np.cos(q[1])
    return np.array([[9.77 + 2.02 * c2, 1.26 + 1.01 * c2], [1.26 + 1.01 * c2, 1.12]])


def _paper_G(q):
    """G(q) of the paper's Section 7 arm, as printed."""
    s12 = np.sin(q[0] + q[1])
    return np.array([79.38 * np.sin(q[0]) + 11.074 * s12, 11.074 * s12])


def _paper_dG(q):
    """dG/dq of the printed G, by hand."""
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    return np.array([[79.38 * c1 + 11.074 * c12, 11.074 * c12], [11.074 * c12, 11.074 * c12]])


def _rest(q0, K):
    """An equilibrium of (1)-(2) at link angles q0: theta = q + K^-1 G(q), u = G(q)."""
    G = _paper_G(q0)
    x0 = np.concatenate([q0, np.zeros(2), q0 + G / K, np.zeros(2)])
    u0 = np.concatenate([G, np.zeros(4)])  # torque, d_link, d_motor
    return x0, u0


def _analytic_AB(q0, K, J):
    """Linearisation of (1)-(2) at rest (dq = dtheta = 0, M ddq = -G - K (q - theta)).

    At an equilibrium the terms with dM^-1/dq multiply a zero torque, and
    C(q, dq) dq is quadratic in dq, so only M^-1 (dG/dq + K), M^-1 K and
    K/J remain.
    """
    Minv = np.linalg.inv(_paper_M(q0))
    I2, Z2 = np.eye(2), np.zeros((2, 2))
    Kd, Jinv = np.diag(K), np.diag(1.0 / J)
    A = np.block([
        [Z2, I2, Z2, Z2],
        [-Minv @ (_paper_dG(q0) + Kd), Z2, Minv @ Kd, Z2],
        [Z2, Z2, Z2, I2],
        [Jinv @ Kd, Z2, -Jinv @ Kd, Z2],
    ])
    # inputs u (motor torque), d_link (added to the link side of (1)), d_motor (added to u)
    B = np.block([[Z2, Z2, Z2], [Z2, Minv, Z2], [Z2, Z2, Z2], [Jinv, Z2, Jinv]])
    return A, B


@pytest.fixture(scope="module")
def robot():
    return paper_two_link()


def test_linearize_keeps_the_names_of_states_inputs_and_outputs(robot):
    sys_ = plant(robot)
    x0, u0 = _rest(np.array([0.3, -0.5]), robot.K)
    lin = ct.linearize(sys_, x0, u0)
    assert lin.state_labels == sys_.state_labels
    assert lin.input_labels == sys_.input_labels
    assert lin.output_labels == sys_.output_labels
    assert lin.state_labels[:3] == ["q[0]", "q[1]", "dq[0]"]
    prefix = ct.config.defaults["iosys.linearized_system_name_prefix"]
    suffix = ct.config.defaults["iosys.linearized_system_name_suffix"]
    assert lin.name == f"{prefix}plant{suffix}"
    # the method and the function agree
    assert sys_.linearize(x0, u0).state_labels == lin.state_labels


def test_linearized_plant_at_rest_matches_the_analytic_linearisation(robot):
    q0 = np.array([0.3, -0.5])
    x0, u0 = _rest(q0, robot.K)
    sys_ = plant(robot)
    # the operating point is an equilibrium of the block itself
    assert np.max(np.abs(sys_._rhs(0.0, x0, u0))) < 1e-9
    lin = ct.linearize(sys_, x0, u0)
    A_ref, B_ref = _analytic_AB(q0, robot.K, robot.J)
    # python-control's forward differences (step 1e-6): the error is about
    # step * |second derivative|, at most ~2e-2 on entries up to 1e5 here
    # (d/dq of M^-1 K times K ~ 1e4); the dq columns, zero analytically, carry
    # step * C ~ 1e-6.  Relative to the largest entry that is < 1e-6.
    scale = np.max(np.abs(A_ref))
    assert np.max(np.abs(lin.A - A_ref)) <= 1e-6 * scale
    # the link-side block, entries of order 1e3-1e4, to 1e-6 relative each
    np.testing.assert_allclose(lin.A[2:4, [0, 1, 4, 5]], A_ref[2:4, [0, 1, 4, 5]], rtol=1e-6)
    np.testing.assert_allclose(lin.B, B_ref, rtol=1e-7, atol=1e-7)
    np.testing.assert_allclose(lin.C, np.eye(8), atol=1e-9)
    np.testing.assert_allclose(lin.D, np.zeros((8, 6)), atol=1e-9)


def test_linearize_passes_python_controls_arguments_through(robot):
    sys_ = plant(robot)
    x0, u0 = _rest(np.array([0.0, 0.0]), robot.K)
    generic = ct.linearize(sys_, x0, u0, copy_names=False)
    assert generic.state_labels[0] == "x[0]" and generic.input_labels[0] == "u[0]"
    assert generic.name != "plant$linearized"
    named = ct.linearize(sys_, x0, u0, name="arm_at_rest")
    assert named.name == "arm_at_rest" and named.state_labels == sys_.state_labels
    # params reach the block: a stiffer joint changes the K/J entries
    K2 = 2.0 * robot.K
    x2, u2 = _rest(np.zeros(2), K2)
    stiff = ct.linearize(sys_, x2, u2, params={"plant.K": K2})
    assert stiff.A[6, 0] == pytest.approx(K2[0] / robot.J[0], rel=1e-7)
    with pytest.raises(TypeError, match="copy_names must be a bool"):
        sys_.linearize(x0, u0, copy_names="yes")


# -- docs render equations offline -----------------------------------------------------------


def _conf_assignments() -> dict[str, object]:
    """Literal assignments of docs/conf.py, read without executing it."""
    tree = ast.parse((ROOT / "docs" / "conf.py").read_text())
    values: dict[str, object] = {}
    for node in tree.body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            target = node.targets[0]
            if isinstance(target, ast.Name):
                try:
                    values[target.id] = ast.literal_eval(node.value)
                except ValueError:
                    pass
    return values


def test_docs_configuration_uses_a_bundled_mathjax():
    conf = _conf_assignments()
    extensions = conf["extensions"]
    assert "sphinx.ext.mathjax" in extensions and "sphinx-mathjax-offline" in extensions
    path = conf["mathjax_path"]
    assert isinstance(path, str) and "://" not in path and not path.startswith("//")
    offline = pytest.importorskip("sphinx-mathjax-offline")
    # the package's static/mathjax becomes the build's _static/mathjax, and
    # mathjax_path is relative to _static
    bundled = Path(offline.__file__).parent / "static" / path
    assert bundled.is_file() and bundled.stat().st_size > 100_000, bundled
    # the extension points sphinx at the same script it copies
    recorded: dict[str, object] = {}

    class App:
        class config:  # noqa: N801 - stands in for sphinx's Config
            pass

        def connect(self, event, handler):
            recorded[event] = handler

    app = App()
    offline.setup(app)
    assert app.config.mathjax_path == path and "build-finished" in recorded


def test_docs_extra_and_core_dependencies_name_the_packages():
    tomllib = pytest.importorskip("tomllib")
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    names = [d.split(">")[0].split("=")[0].split("<")[0].strip()
             for d in project["optional-dependencies"]["docs"]]
    assert "sphinx-mathjax-offline" in names
    assert any(d.startswith("tqdm") for d in project["dependencies"])


def test_a_page_with_an_equation_loads_mathjax_from_static(tmp_path):
    sphinx_build = pytest.importorskip("sphinx.cmd.build")
    conf = _conf_assignments()
    src, out = tmp_path / "src", tmp_path / "html"
    src.mkdir()
    # the math extensions of docs/conf.py, and its mathjax_path
    math_extensions = [e for e in conf["extensions"] if "math" in e]
    (src / "conf.py").write_text(
        f"extensions = {math_extensions!r}\nmathjax_path = {conf['mathjax_path']!r}\n")
    (src / "index.rst").write_text("Title\n=====\n\n.. math::\n\n   M(q) \\ddot q + G(q) = 0\n")
    assert sphinx_build.build_main(["-q", "-b", "html", str(src), str(out)]) == 0
    page = (out / "index.html").read_text()
    assert f'src="_static/{conf["mathjax_path"]}"' in page
    assert "cdn.jsdelivr" not in page and "mathjax@" not in page
    assert (out / "_static" / str(conf["mathjax_path"])).is_file()
    # the CHTML output's fonts come along (MathJax loads them relative to the script)
    assert any((out / "_static" / "mathjax" / "output" / "chtml" / "fonts").rglob("*.woff"))


# -- progress through tqdm ---------------------------------------------------------------


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_lines_without_a_bar_when_the_stream_is_not_a_terminal():
    stream = io.StringIO()
    with ProgressReport(2, file=stream) as report:
        assert not report.shows_bar
        report("  SMC: simulating 3 s ...")
        report.advance()
        report.advance()
    assert stream.getvalue() == "  SMC: simulating 3 s ...\n"
    assert report.done == 2


def test_progress_bar_on_a_terminal_or_when_asked():
    for stream, bar in ((_Terminal(), None), (io.StringIO(), True)):
        report = ProgressReport(3, file=stream, bar=bar, desc="simulations")
        assert report.shows_bar
        report("a line")
        report.advance(2)
        report.close()
        text = stream.getvalue()
        assert "a line\n" in text and "simulations" in text and "2/3" in text
    stream = _Terminal()
    ProgressReport(3, file=stream, bar=False).advance()
    assert stream.getvalue() == ""


def test_quiet_reports_nothing_even_with_a_bar_requested():
    stream = _Terminal()
    lines: list[str] = []
    report = ProgressReport(3, file=stream, bar=True, quiet=True, sink=lines.append)
    report("hidden")
    report.advance()
    report.close()
    assert stream.getvalue() == "" and lines == [] and not report.shows_bar


def test_progress_report_rejects_bad_arguments():
    with pytest.raises(TypeError, match="quiet must be a bool"):
        ProgressReport(quiet=1)
    with pytest.raises(TypeError, match="bar must be True, False or None"):
        ProgressReport(bar="auto")
    with pytest.raises(TypeError, match="sink must be a callable"):
        ProgressReport(sink="stderr")
    with pytest.raises(ValueError, match="total must be an integer >= 0"):
        ProgressReport(-1)
    with pytest.raises(TypeError, match="total must be an integer >= 0"):
        ProgressReport(2.5)


def test_default_progress_goes_to_stderr(capsys):
    write_line("a progress line")
    advance(write_line)  # plain callables take lines only
    captured = capsys.readouterr()
    assert captured.out == "" and captured.err == "a progress line\n"


def test_queued_progress_is_relayed_in_order_and_counted():
    shared: queue.Queue = queue.Queue()
    worker = QueueProgress(shared, prefix="[SMC] ")
    worker("  SMC (eps_s = 10): simulating 3 s ...")
    advance(worker)
    worker("  SMC (eps_s = 10): done")
    lines: list[str] = []
    report = ProgressReport(1, sink=lines.append, bar=False)
    assert relay(shared, report) == 3
    assert lines == ["[SMC] SMC (eps_s = 10): simulating 3 s ...", "[SMC] SMC (eps_s = 10): done"]
    assert report.done == 1
    assert relay(shared, report) == 0  # nothing left, and no waiting


@dataclass(frozen=True)
class _StubRequest:
    """Stands in for a RunRequest: reports a line, simulates nothing."""

    key: str

    def execute(self, cache, cfg, progress):
        progress(f"  {self.key}: simulated")
        return None


def _stub_tasks() -> list[Task]:
    return [Task("A", (_StubRequest("a1"), _StubRequest("a2"))),
            Task("B", (_StubRequest("b1"),))]


@pytest.mark.parametrize("jobs", [1, 2])
def test_execute_counts_every_run_and_relays_worker_lines(jobs):
    lines: list[str] = []
    report = ProgressReport(3, sink=lines.append, bar=False)
    finished: list[str] = []
    execute(_stub_tasks(), None, jobs=jobs, progress=report,
            task_done=lambda task, cache: finished.append(task.name))
    assert report.done == 3
    assert sorted(finished) == ["A", "B"]
    if jobs == 1:
        assert lines == ["[A]", "  a1: simulated", "  a2: simulated", "[B]", "  b1: simulated"]
    else:
        # from the workers, through the queue, prefixed with their task
        assert sorted(lines) == ["[A] a1: simulated", "[A] a2: simulated", "[B] b1: simulated"]


# -- fjctl reproduce: --quiet and --progress-bar ---------------------------------------------


def _parsed_reproduce_kwargs(argv, monkeypatch, tmp_path):
    from fjctl.cli import main

    seen: dict[str, object] = {}
    monkeypatch.setattr("fjctl.experiments.reproduce.reproduce",
                        lambda out, **kwargs: seen.update(kwargs))
    assert main(["reproduce", "--out", str(tmp_path / "o"), *argv]) == 0
    return seen


def test_reproduce_options_quiet_and_progress_bar(monkeypatch, tmp_path, capsys):
    seen = _parsed_reproduce_kwargs([], monkeypatch, tmp_path)
    assert seen["quiet"] is False and seen["bar"] is None
    seen = _parsed_reproduce_kwargs(["--quiet"], monkeypatch, tmp_path)
    assert seen["quiet"] is True
    seen = _parsed_reproduce_kwargs(["-q"], monkeypatch, tmp_path)
    assert seen["quiet"] is True
    seen = _parsed_reproduce_kwargs(["--progress-bar"], monkeypatch, tmp_path)
    assert seen["bar"] is True and seen["quiet"] is False
    # the recorded command does not change with how progress is shown
    assert "--progress-bar" not in str(seen["command"])
    from fjctl.cli import main

    with pytest.raises(SystemExit) as info:
        main(["reproduce", "--quiet", "--progress-bar"])
    assert info.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


class _Stop(Exception):
    pass


@pytest.mark.parametrize("quiet", [False, True])
def test_reproduce_reports_on_stderr_unless_quiet(quiet, monkeypatch, tmp_path, capsys):
    from fjctl.experiments.reproduce import reproduce

    def fake_execute(tasks, cfg, *, progress, **kwargs):
        progress("  a run: simulated")
        advance(progress)
        raise _Stop  # nothing more to see

    monkeypatch.setattr("fjctl.experiments.reproduce.execute", fake_execute)
    with pytest.raises(_Stop):
        reproduce(tmp_path / "o", sections=["7.1"], quick=True, quiet=quiet, formats=["png"])
    captured = capsys.readouterr()
    assert captured.out == ""
    if quiet:
        assert captured.err == ""
    else:
        assert captured.err.startswith("fjctl reproduce: sections 7.1, quick settings")
        assert "  a run: simulated\n" in captured.err
        assert "\r" not in captured.err  # stderr is not a terminal here: no bar

