"""Diagrams compiled to C (fjctl.ccore.diagram) against the interpreted evaluation.

Every catalogue diagram (``tests/diagram_catalogue.py``) whose blocks all
have a C emitter, and randomly assembled ones, are evaluated in C and by
python-control (``diagram.dynamics`` / ``diagram.output`` over the blocks'
numpy kernels) at seeded states: derivative and outputs agree to 1e-12
relative to the magnitude of each vector.
"""

from __future__ import annotations

import re

import control as ct
import numpy as np
import pytest
from diagram_catalogue import CATALOGUE, Case, random_diagram

import fjctl
from fjctl.ccore.diagram import compile_diagram, diagram_source
from fjctl.ccore.emitters import NotCompilable
from fjctl.ccore.registry import block_of, emitter_for

RTOL = 1e-12
POINTS = 12


def _blocks(case: Case):
    return [block_of(s) for s in case.diagram.syslist]


def _compilable(case: Case) -> bool:
    try:
        return all(emitter_for(b) is not None for b in _blocks(case))
    except NotCompilable:  # a user's nonlinear python-control block
        return False


def _points(case: Case, seed: int):
    """The initial state and states perturbed by 10 % of each state's scale.

    Times cover the first 0.6 s (reference, noise) and the disturbance
    window of 5.5-6.5 s.
    """
    rng = np.random.default_rng(seed)
    scale = np.concatenate([np.asarray(b.state_scale, float) for b in _blocks(case)])
    size = np.maximum(np.abs(case.x0), scale)
    yield 0.0, case.x0.copy()
    for k in range(POINTS - 1):
        t = float(rng.uniform(0.0, 0.6) if k % 3 else rng.uniform(5.5, 6.5))
        yield t, case.x0 + 0.1 * size * rng.standard_normal(case.x0.size)


def _check(case: Case, seed: int) -> float:
    compiled = compile_diagram(case.diagram)
    worst = 0.0
    for t, x in _points(case, seed):
        dx, y = compiled.evaluate(t, x, (), compiled.pack(case.params))
        assert np.all(np.isfinite(dx)) and np.all(np.isfinite(y)), f"non-finite at t = {t}"
        worst = max(worst, compiled.compare(t, x, (), case.params))
    return worst


COMPILABLE = sorted(name for name, make in CATALOGUE.items() if _compilable(make()))


def test_the_paper_loops_are_covered():
    # The continuous SMC and SMC+RBF loops of Section 7 compile to C.
    assert {"closed_loop_smc_rbf", "closed_loop_smc_disturbed", "closed_loop_smc_do",
            "closed_loop_spc_ffc", "reproduction_smc_rbf_ekf", "foreign_ekf_with_lowpass",
            "reproduction_ekf_comparison", "twin_ekf"} <= set(COMPILABLE)
    # and so do the sampled-data loops (fjctl.digital)
    assert {name for name in CATALOGUE if name.startswith("sampled_")} <= set(COMPILABLE)


@pytest.mark.parametrize("name", COMPILABLE)
def test_c_equals_interpreted_on_the_package_diagrams(name):
    assert _check(CATALOGUE[name](), seed=len(name)) <= RTOL


@pytest.mark.parametrize("seed", range(6))
def test_c_equals_interpreted_on_random_diagrams(seed):
    case = random_diagram(seed)
    if not _compilable(case):
        pytest.fail(f"random diagram {seed} has a block without C: "
                    f"{[b.name for b in _blocks(case) if emitter_for(b) is None]}")
    assert _check(case, seed) <= RTOL


def test_parameter_overrides_reach_the_c_struct():
    case = CATALOGUE["closed_loop_smc_rbf"]()
    compiled = compile_diagram(case.diagram)
    x = case.x0 + 0.01
    params = {"smc.eps_s": [7.0, 3.0], "smc.K_p": [0.5, 0.25], "plant.scale": [1.3, 1.1, 0.9]}
    assert compiled.compare(0.3, x, (), params) <= RTOL
    base, _ = compiled.evaluate(0.3, x)
    moved, _ = compiled.evaluate(0.3, x, (), compiled.pack(params))
    assert np.max(np.abs(base - moved)) > 1e-3 * np.max(np.abs(base))


def test_bad_parameter_override_is_refused_by_name():
    compiled = compile_diagram(CATALOGUE["closed_loop_smc_rbf"]().diagram)
    with pytest.raises(ValueError, match=r"smc\.eps_s"):
        compiled.pack({"smc.eps_s": [1.0, 2.0, 3.0]})


def test_a_block_without_c_is_named():
    case = CATALOGUE["foreign_mixed"]()
    with pytest.raises(NotCompilable, match="subsystem"):
        diagram_source(case.diagram)


def test_one_definition_per_distinct_block_source():
    robot = fjctl.models.paper_two_link()
    loop = fjctl.closed_loop(robot, plant=robot.perturbed(1.2, 1.2, 1.2))
    source, _ = diagram_source(loop)
    # plant and its perturbed twin differ in parameters only: one law each type
    assert len(re.findall(r"static void fjb_\w+_eval\(", source)) == len(loop.syslist)
    twin = fjctl.closed_loop(robot)
    assert diagram_source(twin)[0] == source


# -- blocks without C, called back into Python ----------------------------------------------

FOREIGN = sorted(name for name, make in CATALOGUE.items() if not _compilable(make()))


def _check_with_python_blocks(case: Case, seed: int) -> float:
    compiled = compile_diagram(case.diagram, python_blocks=True)
    assert compiled.python_blocks  # the case has at least one
    rng = np.random.default_rng(seed)
    scale = np.concatenate([np.asarray(b.state_scale, float) for b in compiled.layout.blocks])
    size = np.maximum(np.abs(case.x0), scale)
    worst = compiled.compare(0.0, case.x0, (), case.params)
    for k in range(POINTS - 1):
        t = float(rng.uniform(0.0, 0.6) if k % 3 else rng.uniform(5.5, 6.5))
        x = case.x0 + 0.1 * size * rng.standard_normal(case.x0.size)
        worst = max(worst, compiled.compare(t, x, (), case.params))
    return worst


def test_every_catalogue_diagram_compiles_with_its_python_blocks():
    assert "foreign_mixed" in FOREIGN


@pytest.mark.parametrize("name", FOREIGN)
def test_c_with_python_blocks_equals_interpreted(name):
    # the Python blocks are evaluated by the same Python functions; the rest in C
    assert _check_with_python_blocks(CATALOGUE[name](), seed=len(name)) <= RTOL




def test_a_python_block_that_raises_stops_the_c_run_with_its_own_error():
    calls = []

    def update(t, x, u, params):
        calls.append(t)
        if t > 0.01:
            raise ZeroDivisionError("the user's law divided by zero")
        return -50.0 * u[:2] - 5.0 * u[2:]

    loop = _user_loop(update)
    with pytest.raises(ZeroDivisionError, match="divided by zero"):
        fjctl.simulate(loop, 0.05)
    assert calls and max(calls) > 0.01


def test_a_python_block_of_the_wrong_size_is_named():
    loop = _user_loop(lambda t, x, u, params: np.zeros(3))
    with pytest.raises(ValueError, match=r"block 'pd'.*3 entries, expected 2"):
        fjctl.simulate(loop, 0.01)


def _user_loop(law):
    """The paper's arm under a user's law in a control.nlsys (no C), full-state feedback."""
    robot = fjctl.models.paper_two_link()
    n = robot.n
    inputs = [f"{sig}[{i}]" for sig in ("qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta")
              for i in range(n)]

    def output(t, x, u, params):
        e = np.concatenate([u[5 * n: 6 * n] - u[:n], u[6 * n:] - u[n: 2 * n]])
        return law(t, x, e, params)

    pd = ct.nlsys(None, output, inputs=inputs, outputs=[f"u[{i}]" for i in range(n)],
                  name="pd")
    return fjctl.closed_loop(robot, pd, name="user_law")
