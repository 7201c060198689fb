"""The fused path against the interpreted one, evaluation by evaluation.

A fused diagram (:func:`fjctl.fused.fuse`) must compute exactly what the
interpreted :class:`control.InterconnectedSystem` computes: the same state
derivative and the same outputs, to :data:`fjctl.fused.FUSED_RTOL`, at any
state, time and parameters.  This is checked on every diagram the package
builds, on the gallery's diagrams and on randomly assembled ones
(``tests/diagram_catalogue.py``), at seeded random states.

The suite runs with glibc's malloc perturbation on (``tests/conftest.py``):
freed memory is overwritten at once, so a compiled read of freed memory
sees that pattern (or whatever reused the memory), never the old values.
With the generator's former layout (a local input buffer, freed after its
last direct use) these tests fail on the gallery's EKF comparison and on
random diagram 1; whether a diagram shows it depends on its allocations,
hence the many diagrams.  With numba's allocation statistics on, each diagram is also checked
to free everything it allocates.
"""

from __future__ import annotations

import ast
import gc
import platform
import re

import numpy as np
import pytest
from diagram_catalogue import CATALOGUE, SLOW_CATALOGUE, Case, random_diagram

import fjctl
from fjctl.fused import (
    FUSED_RTOL,
    FusedComparison,
    FusedSystem,
    FusionError,
    _check_borrowing_invariant,
    _generate_source,
    _relative_error,
    fuse,
)

#: Random evaluation points per diagram.
POINTS = 12


def _random_points(case: Case, fused: FusedSystem, seed: int) -> list[tuple[float, np.ndarray]]:
    """Seeded ``(t, x)``: the initial state perturbed by 10 % of each state's scale.

    Times cover the first 0.6 s (reference, noise) and the disturbance
    window of 5.5-6.5 s.
    """
    rng = np.random.default_rng(seed)
    scale = np.concatenate([np.asarray(blk.state_scale, dtype=float) for blk in fused.blocks])
    size = np.maximum(np.abs(case.x0), scale)
    points = [(0.0, case.x0.copy())]
    for k in range(POINTS - 1):
        t = float(rng.uniform(0.0, 0.6) if k % 3 else rng.uniform(5.5, 6.5))
        points.append((t, case.x0 + 0.1 * size * rng.standard_normal(case.x0.size)))
    return points


def _check_diagram(case: Case, seed: int) -> float:
    """Largest relative difference over the random points (asserts each one)."""
    fused = fuse(case.diagram)
    worst = 0.0
    for t, x in _random_points(case, fused, seed):
        comparison = fused.compare(t, x, case.params)
        assert comparison.mismatch() is None, comparison.mismatch()
        assert np.all(np.isfinite(comparison.rhs)), f"non-finite derivative at t = {t}"
        worst = max(worst, comparison.max_error)
    return worst


@pytest.mark.parametrize("name", [
    pytest.param(name, marks=pytest.mark.slow) if name in SLOW_CATALOGUE else name
    for name in sorted(CATALOGUE)])
def test_fused_equals_interpreted_on_every_diagram_the_package_builds(name):
    case = CATALOGUE[name]()
    assert _check_diagram(case, seed=len(name)) <= FUSED_RTOL


@pytest.mark.parametrize("seed", range(4))
def test_fused_equals_interpreted_on_random_diagrams(seed):
    assert _check_diagram(random_diagram(seed), seed) <= FUSED_RTOL


def test_fused_equals_interpreted_on_a_random_sampled_diagram():
    assert _check_diagram(random_diagram(1, dt=1e-4), 1) <= FUSED_RTOL


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 2, 3, 4, 5])
def test_fused_equals_interpreted_on_more_random_sampled_diagrams(seed):
    assert _check_diagram(random_diagram(seed, dt=1e-4), seed) <= FUSED_RTOL


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4, 24))
def test_fused_equals_interpreted_on_more_random_diagrams(seed):
    assert _check_diagram(random_diagram(seed), seed) <= FUSED_RTOL


def test_a_fused_evaluation_frees_what_it_allocates():
    from numba.core.runtime import rtsys

    case = CATALOGUE["twin_ekf"]()
    fused = fuse(case.diagram)
    fused._update_params({})
    fused._evaluate(0.0, case.x0, np.zeros(0))  # compiled before counting
    gc.collect()
    before = rtsys.get_allocation_stats()
    for _ in range(50):
        fused._evaluate(0.1, case.x0, np.zeros(0))
        fused.jacobian(0.1, case.x0)
    gc.collect()
    after = rtsys.get_allocation_stats()
    allocated = after.alloc - before.alloc
    assert allocated > 0  # the counters are live
    assert after.free - before.free == allocated
    assert after.mi_free - before.mi_free == after.mi_alloc - before.mi_alloc


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="malloc perturbation is glibc's")
def test_malloc_perturbation_is_on_for_the_suite():
    # conftest turns it on; without it, a read of freed memory may still see
    # the old values and the differential tests above could pass by luck.
    import conftest

    assert conftest.MALLOC_PERTURBED, "glibc malloc perturbation could not be enabled"


# -- the invariant the generator states and checks ----------------------------------

_LOCAL_BUFFER = """
def fused_eval(t, x, U, TH):
    ubuf = np.zeros(4)
    u0 = _borrow(ubuf, 0, (2,))
    y0 = out0(t, x, u0, TH)
    return np.zeros(0), y0
"""

_RETURNS_A_VIEW = """
def fused_eval(t, x, U, TH):
    u0 = _borrow(TH, 0, (2,))
    return np.zeros(0), u0
"""

_REBINDS_ITS_ARGUMENT = """
def fused_eval(t, x, U, TH):
    TH = np.zeros(2)
    u0 = _borrow(TH, 0, (2,))
    return np.zeros(0), np.zeros(1)
"""


@pytest.mark.parametrize(
    "source, message",
    [
        (_LOCAL_BUFFER, "not an argument"),  # the layout that read freed memory
        (_RETURNS_A_VIEW, "not a fresh array"),
        (_REBINDS_ITS_ARGUMENT, "not an argument"),
    ],
)
def test_the_borrowing_invariant_rejects_views_that_could_outlive_their_memory(source, message):
    with pytest.raises(AssertionError, match=message):
        _check_borrowing_invariant(source)


def test_generated_sources_take_views_only_of_arguments():
    case = CATALOGUE["twin_ekf"]()
    fused = fuse(case.diagram)
    tree = ast.parse(fused.source)
    functions = {fn.name: fn for fn in tree.body if isinstance(fn, ast.FunctionDef)}
    assert list(functions) == ["fused_eval"]
    args = [a.arg for a in functions["fused_eval"].args.args]
    assert args == ["t", "x", "U", "TH"]
    bases = {
        ast.unparse(node.args[0]).split("[", 1)[0]
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and getattr(node.func, "id", "") == "_borrow"
    }
    # the block inputs live in the scratch tail of TH, an argument
    assert bases == {"TH", "x"}
    # the same holds when no block is evaluated in one pass
    blocks = fused.blocks
    _check_borrowing_invariant(_generate_source(case.diagram, blocks, [False] * len(blocks)))


# -- the runtime self-check of simulate ---------------------------------------------


def test_simulate_refuses_a_fused_system_that_disagrees_with_its_diagram(monkeypatch):
    # the numba path (simulate runs a fused system's diagram in C where it can)
    monkeypatch.setattr("fjctl.closedloop.compiled.c_obstacle", lambda sys: "a test")
    case = CATALOGUE["closed_loop_smc_rbf"]()
    fused = fuse(case.diagram)
    good = fused._eval_fn

    def off_by_a_bit(t, x, U, TH):
        dx, y = good(t, x, U, TH)
        y = y.copy()
        y[np.argmax(np.abs(y))] *= 1 + 1e-9
        return dx, y

    fused._eval_fn = off_by_a_bit
    x0 = fjctl.closed_loop_x0(case.diagram)
    fused._update_params({})
    label = fused.output_labels[int(np.argmax(np.abs(good(0.0, x0, np.zeros(0),
                                                          fused._thetas)[1])))]
    expected = rf"differ at t = 0 s: output {re.escape(repr(label))}"
    try:
        with pytest.raises(FusionError, match=expected):
            fjctl.simulate(fused, 0.01)
    finally:
        fused._eval_fn = good
    resp = fjctl.simulate(fused, 0.01)
    assert resp.fused


def test_a_comparison_reports_the_worst_entry_with_its_label():
    # two blocks' derivatives: the second block's entry "b[0]" is off by 1e-9
    # of its block's largest magnitude (2.0), the first block's by 1e-14
    fused = np.array([1.0 + 1e-14, 2.0, 2.0 - 2e-9])
    reference = np.array([1.0, 2.0, 2.0])
    error = _relative_error(fused, reference, np.array([0, 1, 1]))
    np.testing.assert_allclose(error, [1e-14, 0.0, 1e-9], rtol=1e-3)
    comparison = FusedComparison(
        t=0.25, rhs=fused, rhs_interpreted=reference, rhs_error=error,
        outputs=np.zeros(0), outputs_interpreted=np.zeros(0), output_error=np.zeros(0),
        state_labels=["a[0]", "b[0]", "b[1]"], output_labels=[],
    )
    assert comparison.max_error == pytest.approx(1e-9, rel=1e-3)
    message = comparison.mismatch(FUSED_RTOL)
    assert message is not None and "t = 0.25 s" in message and "'b[1]'" in message
    assert comparison.mismatch(1e-8) is None
    # NaN against NaN agrees, NaN against a number does not
    both = _relative_error(np.array([np.nan, np.nan]), np.array([np.nan, 1.0]), np.array([0, 0]))
    assert both[0] == 0.0 and both[1] == np.inf


def test_compare_checks_the_state_shape():
    case = CATALOGUE["closed_loop_smc_rbf"]()
    fused = fuse(case.diagram)
    with pytest.raises(ValueError, match="x must have shape"):
        fused.compare(0.0, case.x0[:-1])


@pytest.mark.slow
def test_fused_diagrams_index_in_bounds():
    """The EKF diagrams again, compiled with numba's bounds checking on.

    An index past an array's end in a kernel or in the generated wiring
    raises IndexError instead of reading a neighbour's memory.  A separate
    process: bounds checking is fixed when numba compiles.
    """
    import os
    import subprocess
    import sys
    from pathlib import Path

    here = Path(__file__).parent
    env = dict(os.environ, NUMBA_BOUNDSCHECK="1")
    selection = "twin_ekf or gallery_ekf or three_link or random_diagrams"
    result = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-m", "not slow",
         "-k", selection, str(here / "test_fused_differential.py")],
        cwd=here.parent, env=env, capture_output=True, text=True, timeout=3000,
    )
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert " passed" in result.stdout and "failed" not in result.stdout


def _run_assignments(lines: list[str], size: int, sources: dict[str, np.ndarray]) -> np.ndarray:
    target = np.zeros(size)
    body = "\n".join(line[4:] for line in lines)  # the generator indents for a function body
    exec(compile(body, "<wiring>", "exec"), {}, {"t": target, **sources})
    return target


@pytest.mark.parametrize("seed", range(20))
def test_wiring_assignments_compute_every_row_as_its_terms_say(seed):
    # An independent evaluation of the rows against the generated lines, on
    # random rows mixing runs (with and without a common gain), gaps,
    # several terms and rows left unwired.
    from fjctl.fused import _MIN_RUN, _assignments

    rng = np.random.default_rng(seed)
    sources = {"a": rng.normal(size=40), "b": rng.normal(size=40)}
    rows: list[tuple[int, list[tuple[float, str, int]]]] = []
    r = 0
    while r < 30:
        kind = rng.integers(4)
        if kind == 0:  # a run of copies from one source with one gain
            length, gain = int(rng.integers(1, 9)), float(rng.choice([1.0, -2.5]))
            src, k = str(rng.choice(["a", "b"])), int(rng.integers(0, 30))
            rows += [(r + i, [(gain, src, k + i)]) for i in range(length)]
            r += length
        elif kind == 1:  # a sum of terms
            rows.append((r, [(float(rng.normal()), "a", int(rng.integers(40))),
                             (float(rng.normal()), "b", int(rng.integers(40)))]))
            r += 1
        elif kind == 2:  # an unwired row
            rows.append((r, []))
            r += 1
        else:  # a gap in the rows
            r += int(rng.integers(1, 3))
    lines = _assignments("t", rows)
    got = _run_assignments(lines, 40, sources)
    want = np.zeros(40)
    for row, terms in rows:
        for gain, src, k in terms:
            want[row] += gain * sources[src][k]
    np.testing.assert_array_equal(got, want)
    # every loop covers a run of at least _MIN_RUN rows
    for line in lines:
        if line.lstrip().startswith("for "):
            assert int(line.split("range(")[1].split(")")[0]) >= _MIN_RUN


def test_wiring_writes_a_long_run_of_copies_as_one_loop():
    from fjctl.fused import _assignments

    rows = [(3 + i, [(1.0, "y1", 2 + i)]) for i in range(6)]
    assert _assignments("out", rows) == ["    for i in range(6):",
                                         "        out[3 + i] = 1.0 * y1[2 + i]"]
    # a run broken by another gain, another source or a skipped index stays scalar
    short = [(0, [(1.0, "y1", 0)]), (1, [(2.0, "y1", 1)]), (2, [(1.0, "y2", 2)]),
             (3, [(1.0, "y1", 4)])]
    assert all(not line.lstrip().startswith("for") for line in _assignments("out", short))
