"""The fused (C) path against the interpreted one, evaluation by evaluation.

A fused diagram (:func:`fjctl.fused.fuse`, the diagram compiled to C) must
compute what the
interpreted :class:`control.InterconnectedSystem` computes: the same state
derivative and the same outputs, to :data:`fjctl.fused.FUSED_RTOL`, at any
state, time and parameters.  This is checked on every diagram the package
builds, on the gallery's diagrams and on randomly assembled ones
(``tests/diagram_catalogue.py``), at seeded random states.

The suite runs with glibc's malloc perturbation on (``tests/conftest.py``):
freed memory is overwritten at once, so a compiled read of freed memory
sees that pattern (or whatever reused the memory), never the old values;
whether a diagram would show such a read depends on its allocations, hence
the many diagrams.  The sanitizer run (``tests/test_c_sanitizers.py``)
checks the same catalogue's C for memory errors.
"""

from __future__ import annotations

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


@pytest.mark.skipif(platform.libc_ver()[0] != "glibc", reason="malloc perturbation is glibc's")
def test_malloc_perturbation_is_on_for_the_suite():
    # conftest turns it on; without it, a read of freed memory may still see
    # the old values and the differential tests above could pass by luck.
    import conftest

    assert conftest.MALLOC_PERTURBED, "glibc malloc perturbation could not be enabled"


def test_simulate_refuses_a_fused_system_that_disagrees_with_its_diagram(monkeypatch):
    # SciPy's solver over the fused system: simulate verifies it first
    case = CATALOGUE["closed_loop_smc_rbf"]()
    fused = fuse(case.diagram)
    good = fused._evaluate

    def off_by_a_bit(t, x, u):
        dx, y = good(t, x, u)
        y = y.copy()
        y[np.argmax(np.abs(y))] *= 1 + 1e-9
        return dx, y

    x0 = fjctl.closed_loop_x0(case.diagram)
    fused._update_params({})
    label = fused.output_labels[int(np.argmax(np.abs(good(0.0, x0, np.zeros(0))[1])))]
    expected = rf"differ at t = 0 s: output {re.escape(repr(label))}"
    scipy_solver = fjctl.SolverSettings(compiled=False)
    monkeypatch.setattr(fused, "_evaluate", off_by_a_bit)
    with pytest.raises(FusionError, match=expected):
        fjctl.simulate(fused, 0.01, solver=scipy_solver)
    monkeypatch.undo()
    resp = fjctl.simulate(fused, 0.01, solver=scipy_solver)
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
