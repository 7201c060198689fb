"""python-control blocks of a user's inside fused diagrams (fjctl.foreign).

The differential harness (test_fused_differential.py) compares the fused
and interpreted evaluations of the catalogue's foreign diagrams at random
states; these tests cover the rest: how blocks are classified, the linear
kernels against the state-space formula, what simulate records and warns,
trajectories, parameters of a Python block, and errors raised inside the
compiled loop.
"""

from __future__ import annotations

import warnings

import control as ct
import numpy as np
import pytest
from diagram_catalogue import ekf_loop_with_user_pd, foreign_blocks_mixed, user_pd_controller

import fjctl
from fjctl.ccore.registry import classify
from fjctl.closedloop import PerformanceWarning, SolverSettings, simulate
from fjctl.foreign import linear_block
from fjctl.fused import fuse
from fjctl.plant import plant
from fjctl.reference import paper_trajectory_74, reference_system


def test_blocks_are_classified_by_how_they_can_run():
    robot = fjctl.models.paper_two_link()
    assert classify(plant(robot)) == "fjctl"
    assert classify(ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]])) == "linear"
    assert classify(ct.tf([1.0], [1.0, 1.0])) == "linear"  # an LTI system is state-space
    assert classify(user_pd_controller(2)) == "python"
    discrete = ct.nlsys(lambda t, x, u, p: x, None, states=1, inputs=1, outputs=1, dt=0.01,
                        name="zoh")
    assert classify(discrete) == "python"  # its update is the next state: called as it is
    assert classify(ct.ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], dt=0.01)) == "linear"
    with pytest.raises(TypeError, match="not a python-control input/output system"):
        classify(object())


def test_linear_kernels_equal_the_state_space_formula():
    rng = np.random.default_rng(3)
    A, B = rng.standard_normal((3, 3)), rng.standard_normal((3, 2))
    C, D = rng.standard_normal((2, 3)), rng.standard_normal((2, 2))
    block = linear_block(ct.ss(A, B, C, D, name="lin"))
    update, output = block.update, block.output
    theta = block.pack({})
    for _ in range(5):
        x, u = rng.standard_normal(3), rng.standard_normal(2)
        np.testing.assert_allclose(update(0.0, x, u, theta), A @ x + B @ u, rtol=1e-14,
                                   atol=1e-14)
        np.testing.assert_allclose(output(0.0, x, u, theta), C @ x + D @ u, rtol=1e-14,
                                   atol=1e-14)
    assert block.feedthrough
    # a static gain: no states, D only
    gain = linear_block(ct.ss([], [], [], [[2.0, -1.0]], name="gain"))
    assert gain.states == [] and gain.feedthrough
    out = gain.output
    np.testing.assert_allclose(out(0.0, np.zeros(0), np.array([3.0, 1.0]), gain.pack({})), [5.0])
    # no feedthrough without D
    assert not linear_block(ct.ss(A, B, C, np.zeros((2, 2)), name="strict")).feedthrough


@pytest.fixture(scope="module")
def mixed():
    return foreign_blocks_mixed()


def test_simulate_fuses_foreign_blocks_records_them_and_warns_once(mixed):
    from fjctl.closedloop import _outcome

    _outcome._WARNED.discard((mixed.diagram.name, "speed"))
    settings = SolverSettings("RK45", rtol=1e-9, atol=1e-9)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        fused = simulate(mixed.diagram, 0.3, mixed.x0, solver=settings)
        simulate(mixed.diagram, 0.01, mixed.x0, solver=settings)
    performance = [w for w in caught if issubclass(w.category, PerformanceWarning)]
    assert len(performance) == 1
    assert "'speed'" in str(performance[0].message)
    assert fused.fused and fused.solver["compiled"]
    fusion = fused.solver["fusion"]
    assert fusion["python"] == ["speed"] and fusion["linear"] == ["gains"]
    assert set(fusion["compiled"]) == {"reference", "disturbance", "plant"}
    assert fusion["python_states"] == 2
    interpreted = simulate(mixed.diagram, 0.3, mixed.x0, solver=settings, fused=False)
    assert interpreted.solver["fusion"]["reason"] == "fused=False"
    # the same right-hand side, so trajectories agree to the integration error
    assert fused.rhs_calls == interpreted.rhs_calls
    np.testing.assert_allclose(fused.states, interpreted.states, rtol=0, atol=1e-9)


def test_parameters_of_a_python_block_reach_it_in_the_compiled_loop(mixed):
    fused = fuse(mixed.diagram)
    rng = np.random.default_rng(5)
    x = mixed.x0 + 0.05 * rng.standard_normal(mixed.x0.size)
    base = fused.compare(0.2, x)
    slow = fused.compare(0.2, x, params={"tau": 0.05})
    assert slow.max_error <= 1e-12 and base.max_error <= 1e-12
    # the speed filter's derivative scales with 1 / tau
    speed = [i for i, lab in enumerate(fused.state_labels) if lab.startswith("speed_v") or
             lab.startswith("v[")]
    assert speed
    np.testing.assert_allclose(slow.rhs[speed] * 0.05, base.rhs[speed] * 5e-3, rtol=1e-12)


def test_an_error_inside_a_python_block_surfaces_from_the_compiled_loop():
    robot = fjctl.models.paper_two_link()

    def wrong_length(t, x, u, params):
        return np.zeros(3)  # the block declares 2 outputs

    bad = ct.nlsys(None, wrong_length, inputs=[f"q[{i}]" for i in range(2)],
                   outputs=[f"u[{i}]" for i in range(2)], name="bad")
    loop = ct.interconnect(
        [reference_system(paper_trajectory_74()), plant(robot), bad],
        connections=[["bad.q[0]", "plant.q[0]"], ["bad.q[1]", "plant.q[1]"],
                     ["plant.u[0]", "bad.u[0]"], ["plant.u[1]", "bad.u[1]"]],
        check_unused=False,
    )
    fused = fuse(loop)
    fused._update_params({})
    with pytest.raises(ValueError, match="block 'bad': its output has 3 entries, expected 2"):
        fused._rhs(0.0, np.zeros(loop.nstates), np.zeros(0))

    def failing(t, x, u, params):
        if t > 0.01:
            raise ZeroDivisionError("user code failed")
        return -u

    fails = ct.nlsys(None, failing, inputs=[f"q[{i}]" for i in range(2)],
                     outputs=[f"u[{i}]" for i in range(2)], name="fails")
    loop = ct.interconnect(
        [plant(robot), fails],
        connections=[["fails.q[0]", "plant.q[0]"], ["fails.q[1]", "plant.q[1]"],
                     ["plant.u[0]", "fails.u[0]"], ["plant.u[1]", "fails.u[1]"]],
        check_unused=False,
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PerformanceWarning)
        with pytest.raises(ZeroDivisionError, match="user code failed"):
            simulate(loop, 0.05, np.zeros(loop.nstates), solver=SolverSettings("RK45"))


def test_a_discrete_diagram_of_foreign_blocks_fuses_and_steps_as_python_control_does():
    # x[k+1] = x[k] + 0.1 u (Python), a discrete linear filter, in a loop
    integrator = ct.nlsys(lambda t, x, u, p: x + 0.1 * u, None, states=1, inputs=1, outputs=1,
                          dt=0.01, name="zoh")
    lowpass = ct.ss([[0.8]], [[0.2]], [[-1.0]], [[0.0]], dt=0.01, name="other")
    diagram = ct.interconnect([integrator, lowpass], connections=[["zoh.u[0]", "other.y[0]"],
                                                                  ["other.u[0]", "zoh.y[0]"]],
                              inplist=[], outlist=["zoh.y[0]"], name="foreign_discrete")
    fused = fuse(diagram)
    assert fused.dt == 0.01 and fused.kinds == ["python", "linear"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", PerformanceWarning)
        resp = simulate(fused, 1.0, [1.0, 0.0])
    ref = ct.input_output_response(diagram, np.arange(101) * 0.01, 0, [1.0, 0.0])
    np.testing.assert_allclose(resp.states, ref.states, rtol=1e-14, atol=1e-15)


def test_user_pd_loop_runs_compiled_with_the_pd_in_python():
    diagram = ekf_loop_with_user_pd()
    fused = fuse(diagram)
    report = fused.fusion_report()
    assert report["python"] == ["pd"] and "ekf" in report["compiled"]
    x0 = fjctl.closed_loop_x0(diagram)
    rng = np.random.default_rng(11)
    for _ in range(3):
        x = x0 + 0.01 * rng.standard_normal(x0.size)
        assert fused.compare(float(rng.uniform(0, 1)), x, {"kp": 50.0}).max_error <= 1e-12
