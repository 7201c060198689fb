"""Copy, deep copy, pickle and python-control's copy() of blocks, robots and loops.

A round trip must give a system with the same signals and parameters that
evaluates (and simulates) exactly like the original: blocks are rebuilt by
the factory call that made them (fjctl.contract.block_factory).
"""

from __future__ import annotations

import copy
import pickle
import subprocess
import sys
import textwrap

import numpy as np
import pytest

import fjctl
from fjctl.baselines import smc_do_controller, spc_ffc_controller
from fjctl.ekf import ekf
from fjctl.plant import plant
from fjctl.rbf import RBFConfig, RobustAdaptation
from fjctl.reference import paper_trajectory_74, reference_system, trajectory_of
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import fast_smc, slow_smc, smc_controller

ROBOT = fjctl.models.paper_two_link()
ROBUST = RobustAdaptation(sigma=0.1, sigma_e=0.01, weight_bound=5.0)

ROUND_TRIPS = {
    "copy": copy.copy,
    "deepcopy": copy.deepcopy,
    "pickle": lambda s: pickle.loads(pickle.dumps(s)),
    "control_copy": lambda s: s.copy(),
}

BLOCKS = {
    "plant": lambda: plant(ROBOT.perturbed(1.2, 1.2, 1.2), x0=np.full(8, 0.01)),
    "reference": lambda: reference_system(paper_trajectory_74()),
    "slow_smc": lambda: slow_smc(ROBOT, A_s=5.0, B_s=2.0, eps_s=10.0,
                                 rbf=RBFConfig.paper_slow(), adaptation=ROBUST),
    "fast_smc": lambda: fast_smc(ROBOT, A_f=5.0, B_f=1.0, eps_prime=1.0, K_p=0.1, K_d=0.06,
                                 rbf=RBFConfig.paper_fast(), deta="filtered"),
    "smc": lambda: smc_controller(ROBOT, eps_s=12.0),
    "smc_plain": lambda: smc_controller(ROBOT, rbf=False, deta="dZ"),
    "ekf": lambda: ekf(ROBOT, "new", "paper", Q=2.0, xhat0=np.full(8, 0.1)),
    "smc_do": lambda: smc_do_controller(ROBOT, observer_gain=40.0),
    "spc_ffc": lambda: spc_ffc_controller(ROBOT, K_P=300.0),
    "disturbance": lambda: disturbance_pulse(2, 10.0, 3.0, 1.0, 2.0),
    "noise": lambda: measurement_noise(2, 1e-3, duration=0.5, seed=7),
}


def _assert_same_block(a, b):
    assert b is not a
    assert b.name == a.name
    assert b.input_labels == a.input_labels
    assert b.output_labels == a.output_labels
    assert b.state_labels == a.state_labels
    assert list(b.params) == list(a.params)
    for key, value in a.params.items():
        np.testing.assert_array_equal(b.params[key], value, err_msg=key)
    np.testing.assert_array_equal(b.x0, a.x0)
    # Same kernels: the same numbers at a random point (independent of the
    # block's own parameters, which are compared above).
    rng = np.random.default_rng(3)
    x = a.x0 + 0.01 * rng.normal(size=a.nstates)
    u = 0.3 * rng.normal(size=a.ninputs)
    ta, tb = a.block.pack(a.params), b.block.pack(b.params)
    np.testing.assert_array_equal(b.block.output(0.7, x, u, tb), a.block.output(0.7, x, u, ta))
    if a.block.update is not None:
        np.testing.assert_array_equal(b.block.update(0.7, x, u, tb),
                                      a.block.update(0.7, x, u, ta))


@pytest.mark.parametrize("trip", list(ROUND_TRIPS))
@pytest.mark.parametrize("kind", list(BLOCKS))
def test_block_round_trip(kind, trip):
    block = BLOCKS[kind]()
    # A parameter changed after building must survive the trip.
    key = next(k for k in block.params if not k.endswith((".p", ".samples")))
    block.params[key] = block.params[key] * 1.5
    other = ROUND_TRIPS[trip](block)
    if trip == "control_copy":
        assert other.name != block.name  # python-control renames a copy
        other.name = block.name
    _assert_same_block(block, other)
    # The copy's parameters are its own.
    other.params[key] = other.params[key] * 2.0
    assert not np.array_equal(other.params[key], block.params[key])


def test_reference_round_trip_keeps_its_trajectory():
    ref = reference_system(paper_trajectory_74(), name="ref")
    other = pickle.loads(pickle.dumps(ref))
    t = np.linspace(0.0, 1.0, 7)
    for ti in t:
        for a, b in zip(trajectory_of(ref).evaluate(ti), trajectory_of(other).evaluate(ti),
                        strict=True):
            np.testing.assert_array_equal(a, b)


def test_a_renamed_block_keeps_its_name_and_parameter_keys():
    block = plant(ROBOT, name="arm")
    block.name = "renamed"
    other = copy.deepcopy(block)
    assert other.name == "renamed"
    assert list(other.params) == list(block.params) == ["arm.p", "arm.K", "arm.J", "arm.scale"]


def test_arguments_are_recorded_as_copies():
    x0 = np.zeros(8)
    block = plant(ROBOT, x0=x0)
    x0[0] = 1.0  # a later change to the caller's array
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(block)).x0, np.zeros(8))


def test_robot_round_trip():
    perturbed = ROBOT.perturbed(1.2, 1.1, 0.9).with_joints(K=[9e3, 1.1e4])
    other = pickle.loads(pickle.dumps(perturbed))
    assert other.module is perturbed.module
    assert other.name == perturbed.name
    for attr in ("K", "J", "parameters", "scale"):
        np.testing.assert_array_equal(getattr(other, attr), getattr(perturbed, attr))
    q = np.array([0.3, -0.2])
    np.testing.assert_array_equal(other.M(q), perturbed.M(q))
    np.testing.assert_array_equal(copy.deepcopy(perturbed).G(q), perturbed.G(q))


def test_derived_robot_pickles_to_a_fresh_process(tmp_path):
    import sympy as sp

    q, dq, m = sp.Symbol("q0"), sp.Symbol("dq0"), sp.Symbol("m")
    robot = fjctl.models.custom_robot(
        sp.Matrix([[m]]), sp.Matrix([m * 9.81 * sp.cos(q)]), [q], [dq], K=100.0, J=0.01,
        parameters={m: 2.0}, name="pickled_pendulum",
    )
    arm = plant(robot, name="arm")
    x, u = np.array([0.3, -0.1, 0.25, 0.2]), np.array([1.5, 0.2, -0.1])
    expected = arm.block.update(0.0, x, u, arm.block.pack(arm.params))
    (tmp_path / "arm.pkl").write_bytes(pickle.dumps(arm))
    script = textwrap.dedent(f"""
        import pickle, sys, numpy as np
        arm = pickle.loads(open({str(tmp_path / "arm.pkl")!r}, "rb").read())
        assert arm.block.info["robot"].module.__name__ in sys.modules
        dx = arm.block.update(0.0, np.array({x.tolist()!r}), np.array({u.tolist()!r}),
                              arm.block.pack(arm.params))
        np.save({str(tmp_path / "dx.npy")!r}, dx)
    """)
    subprocess.run([sys.executable, "-c", script], check=True, timeout=300)
    np.testing.assert_array_equal(np.load(tmp_path / "dx.npy"), expected)


def test_robot_of_a_missing_derived_module_fails_clearly():
    state = ROBOT.__reduce__()
    restore, args = state[0], state[1]
    with pytest.raises(ValueError, match="fjctl_cache_gone.*does not exist"):
        restore("fjctl_cache_gone", "/nonexistent/gone.py", *args[2:])


# -- closed loop ------------------------------------------------------------------------

T_END = 0.05


def _loop():
    return fjctl.closed_loop(
        ROBOT, smc_controller(ROBOT), plant=ROBOT.perturbed(1.2, 1.2, 1.2),
        estimator=ekf(ROBOT, "new", "paper"),
        disturbance=disturbance_pulse(2, 15.0, 5.0, 0.01, 0.03),
    )


def _simulate(loop):
    resp = fjctl.simulate(loop, T_END, fjctl.closed_loop_x0(loop), fused=False)
    return resp.time, resp.states, resp.outputs


@pytest.fixture(scope="module")
def loop_and_result():
    loop = _loop()
    return loop, _simulate(loop)


def _assert_same_result(a, b):
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("trip", list(ROUND_TRIPS))
def test_closed_loop_round_trip_simulates_identically(loop_and_result, trip):
    loop, result = loop_and_result
    other = ROUND_TRIPS[trip](loop)
    assert other.state_labels == loop.state_labels
    assert other.output_labels == loop.output_labels
    assert [s.name for s in other.syslist] == [s.name for s in loop.syslist]
    assert all(a is not b for a, b in zip(other.syslist, loop.syslist, strict=True)) or (
        trip == "copy"  # a shallow copy shares its subsystems
    )
    assert list(other.params) == list(loop.params)
    for key, value in loop.params.items():
        np.testing.assert_array_equal(other.params[key], value, err_msg=key)
    _assert_same_result(_simulate(other), result)


def test_closed_loop_pickle_simulates_identically_in_a_fresh_process(loop_and_result, tmp_path):
    loop, result = loop_and_result
    (tmp_path / "loop.pkl").write_bytes(pickle.dumps(loop))
    script = textwrap.dedent(f"""
        import pickle, numpy as np, fjctl
        loop = pickle.loads(open({str(tmp_path / "loop.pkl")!r}, "rb").read())
        resp = fjctl.simulate(loop, {T_END!r}, fjctl.closed_loop_x0(loop), fused=False)
        np.savez({str(tmp_path / "out.npz")!r}, t=resp.time, x=resp.states, y=resp.outputs)
    """)
    subprocess.run([sys.executable, "-c", script], check=True, timeout=300)
    out = np.load(tmp_path / "out.npz")
    _assert_same_result((out["t"], out["x"], out["y"]), result)


def test_a_block_without_a_recipe_keeps_the_default_reduction():
    from fjctl.blocks import KernelBlock, KernelSystem

    def output(t, x, u, theta):
        return u * theta[0]

    sys_ = KernelSystem(KernelBlock(name="gain", states=[], inputs=["a"], outputs=["b"],
                                    output=output, params={"k": 2.0}))
    other = copy.copy(sys_)  # the default shallow copy: same block
    assert other.block is sys_.block
    with pytest.raises((AttributeError, pickle.PicklingError), match="local object"):
        pickle.dumps(sys_)


def test_interconnect_copies_a_block_listed_twice():
    # python-control copies (deep-copies) a system that appears twice in a
    # diagram's list; that copy used to fail on the kernels' closures.
    import control as ct

    arm = plant(ROBOT, name="arm")
    with pytest.warns(UserWarning, match=r"created copy: arm\$copy"):
        diagram = ct.interconnect([arm, arm], inputs=[], outputs=[], check_unused=False)
    assert diagram.nstates == 16


def test_a_fused_system_pickles_by_fusing_its_diagram_again():
    from fjctl.fused import FusedSystem, fuse

    robot = fjctl.models.paper_two_link()
    fused = fuse(fjctl.closed_loop(robot, spc_ffc_controller(robot)), name="fused_spc")
    fused.params = {**fused.params, "plant.scale": np.array([1.1, 1.1, 1.1])}
    again = pickle.loads(pickle.dumps(fused))
    assert isinstance(again, FusedSystem) and again.name == "fused_spc"
    assert again.params.keys() == fused.params.keys()
    np.testing.assert_array_equal(again.params["plant.scale"], [1.1, 1.1, 1.1])
    x0 = fjctl.closed_loop_x0(fused.diagram)
    fused._update_params({})
    again._update_params({})
    no_inputs = np.zeros(0)
    np.testing.assert_array_equal(again._rhs(0.3, x0, no_inputs), fused._rhs(0.3, x0, no_inputs))
