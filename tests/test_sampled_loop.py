"""Sampled-data loops: fused discrete diagrams, simulate's discrete branch, one timebase.

The reference for every fused discrete run is python-control's own
discrete-time simulation (:func:`control.input_output_response`) of the
same interconnected diagram.  The blocks here are small hand-written
discrete kernel blocks with Python kernels, so the wiring is tested apart
from fjctl's digital controllers, estimators and plant (tested in their own
files and in the diagram catalogue); the C stepping loop calls them back
into Python at every sample.
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

import fjctl
from fjctl.blocks import KernelBlock, KernelSystem
from fjctl.closedloop import SimulationError, check_timebases, interconnect
from fjctl.closedloop.sampled import sample_times
from fjctl.fused import fuse
from fjctl.reference import paper_trajectory_74, reference_system
from fjctl.signals import disturbance_pulse, measurement_noise

TS = 0.01

# The blocks have no C on purpose (see above): simulate's warning that they
# run in Python says what the tests assert through resp.solver["fusion"].
pytestmark = pytest.mark.filterwarnings("ignore::fjctl.closedloop.PerformanceWarning")


def _plant_update(t, x, u, theta):
    # a sampled double integrator with a time-varying gain: x[k+1] = A x + b(t) u
    a = theta[0][0]
    out = np.empty(2)
    out[0] = x[0] + a * x[1]
    out[1] = 0.9 * x[1] + a * (1.0 + 0.5 * np.sin(t)) * u[0]
    return out


def _plant_output(t, x, u, theta):
    return x.copy()


def _law_output(t, x, u, theta):
    # the torque from this sample's measurement only (not from its own u input)
    out = np.empty(1)
    out[0] = -theta[0][0] * u[0] - 0.5 * u[1] + x[0]
    return out


def _law_update(t, x, u, theta):
    # its state advances with the torque actually applied (input u_applied)
    out = np.empty(1)
    out[0] = 0.5 * x[0] + 0.1 * u[2] - 0.05 * u[0]
    return out


def _blocks(gain: float = 2.0) -> list[KernelSystem]:
    plant = KernelSystem(KernelBlock(
        name="p", states=["x[0]", "x[1]"], inputs=["u[0]"], outputs=["y[0]", "y[1]"],
        update=_plant_update, output=_plant_output, params={"a": [TS]},
        feedthrough=False, dt=TS, state_bound=np.array([50.0, 50.0])))
    law = KernelSystem(KernelBlock(
        name="c", states=["m[0]"], inputs=["y[0]", "y[1]", "u_applied[0]"], outputs=["u[0]"],
        update=_law_update, output=_law_output, params={"k": [gain]},
        feedthrough=True, dt=TS, direct_inputs=["y[0]", "y[1]"]))
    return [plant, law]


def _loop(gain: float = 2.0) -> ct.InterconnectedSystem:
    return ct.interconnect(
        _blocks(gain),
        connections=[["p.u[0]", "c.u[0]"], ["c.y[0]", "p.y[0]"], ["c.y[1]", "p.y[1]"],
                     ["c.u_applied[0]", "c.u[0]"]],
        inplist=[], outlist=["p.y[0]", "p.y[1]", "c.u[0]"], outputs=["y[0]", "y[1]", "u[0]"],
        name="dloop")


@pytest.fixture(scope="module")
def loop() -> ct.InterconnectedSystem:
    return _loop()


X0 = np.array([1.0, -0.5, 0.2])


def test_fused_steps_equal_python_controls_discrete_simulation(loop):
    resp = fjctl.simulate(loop, 1.0, X0)
    assert resp.fused and resp.solver["method"] == "discrete" and resp.solver["dt"] == TS
    assert resp.solver["fusion"]["python"] == ["p", "c"]
    assert_allclose(resp.time, np.arange(101) * TS, rtol=0, atol=1e-15)
    ref = ct.input_output_response(loop, resp.time, 0, X0, return_x=True)
    assert_allclose(resp.states, ref.states, rtol=1e-13, atol=1e-15)
    assert_allclose(resp.outputs, ref.outputs, rtol=1e-13, atol=1e-15)
    # and simulate's own interpreted branch is python-control's run
    interpreted = fjctl.simulate(loop, 1.0, X0, fused=False)
    assert not interpreted.fused
    assert_allclose(interpreted.states, ref.states, rtol=0, atol=0)


def test_parameter_overrides_reach_the_fused_steps(loop):
    resp = fjctl.simulate(loop, 0.5, X0, params={"c.k": 0.5})
    ref = ct.input_output_response(loop, resp.time, 0, X0, params={"c.k": 0.5})
    assert_allclose(resp.states, ref.states, rtol=1e-13, atol=1e-15)
    default = fjctl.simulate(loop, 0.5, X0)
    assert np.max(np.abs(default.states - resp.states)) > 1e-3


def test_a_partly_direct_block_is_ordered_by_its_direct_inputs_only():
    # Without direct_inputs the law's own u feeds back into it: an algebraic loop.
    blocks = _blocks()
    law = blocks[1].block
    import dataclasses

    looped = KernelSystem(dataclasses.replace(law, direct_inputs=None))
    diagram = ct.interconnect(
        [blocks[0], looped],
        connections=[["p.u[0]", "c.u[0]"], ["c.y[0]", "p.y[0]"], ["c.y[1]", "p.y[1]"],
                     ["c.u_applied[0]", "c.u[0]"]],
        inplist=[], outlist=["p.y[0]"], name="looped")
    with pytest.raises(ValueError, match="algebraic loop between feedthrough blocks: c"):
        fuse(diagram)


def test_direct_inputs_must_be_inputs_of_a_feedthrough_block():
    with pytest.raises(ValueError, match="not inputs: \\['z'\\]"):
        KernelBlock(name="b", states=[], inputs=["a"], outputs=["y"], output=_plant_output,
                    direct_inputs=["z"])
    with pytest.raises(ValueError, match="needs feedthrough=True"):
        KernelBlock(name="b", states=[], inputs=["a"], outputs=["y"], output=_plant_output,
                    feedthrough=False, direct_inputs=["a"])


def test_recording_rate_keeps_every_kth_sample(loop):
    full = fjctl.simulate(loop, 1.0, X0)
    sparse = fjctl.simulate(loop, 1.0, X0, rate=25.0)  # every 4th sample of 100 Hz
    assert sparse.solver["stride"] == 4
    assert_allclose(sparse.time, full.time[::4], rtol=0, atol=0)
    assert_allclose(sparse.states, full.states[:, ::4], rtol=0, atol=0)
    with pytest.raises(ValueError, match="rate must divide the sampling rate"):
        fjctl.simulate(loop, 1.0, X0, rate=30.0)


def test_sample_times_validation():
    times, stride = sample_times(0.1, 0.01, None)
    assert times.size == 11 and stride == 1
    assert sample_times(0.1 - 1e-15, 0.01, None)[0].size == 11  # a rounding error short
    assert sample_times(0.105, 0.01, None)[0][-1] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="spaced by the loop's dt"):
        sample_times([0.0, 0.01, 0.03], 0.01, None)
    with pytest.raises(ValueError, match="at least one sampling period"):
        sample_times(0.005, 0.01, None)
    with pytest.raises(ValueError, match="positive final time"):
        sample_times(-1.0, 0.01, None)
    with pytest.raises(ValueError, match="positive, finite sample rate"):
        sample_times(1.0, 0.01, 0.0)


def test_divergence_is_detected_at_the_first_sample_beyond_a_bound():
    # With a large gain the sampled loop is unstable; the plant's bounds are 50.
    unstable = _loop(gain=2000.0)
    for fused in (True, False):
        with pytest.raises(SimulationError, match=r"diverging: state 'x\[\d\]' of block 'p'"):
            fjctl.simulate(unstable, 5.0, X0, fused=fused)


def test_non_finite_states_stop_a_run():
    with pytest.raises(SimulationError, match="non-finite"):
        fjctl.simulate(_loop(gain=2000.0), 100.0, X0, bounds=False)


def test_unspecified_period_is_refused():
    ref = reference_system(paper_trajectory_74(), dt=True)
    hold = ct.nlsys(lambda t, x, u, p: u, lambda t, x, u, p: x, inputs=["qd[0]"], states=["z"],
                    outputs=["z"], dt=True, name="hold")
    loop = ct.interconnect([ref, hold], inplist=[], outlist=["hold.z"], check_unused=False)
    with pytest.raises(ValueError, match="unspecified sampling period"):
        fjctl.simulate(loop, 1.0, [0.0])


def test_mixed_timebases_are_named():
    robot = fjctl.models.paper_two_link()
    continuous = fjctl.plant(robot)
    sampled_ref = reference_system(paper_trajectory_74(), dt=1e-3)
    with pytest.raises(ValueError, match=r"'reference' dt=0.001 s, 'plant' dt=0 \(continuous\)"):
        check_timebases([sampled_ref, continuous])
    with pytest.raises(ValueError, match="incompatible timebases"):
        interconnect([sampled_ref, continuous], inplist=[], outlist=["plant.q[0]"])
    with pytest.raises(ValueError, match=r"closed_loop 'closed_loop'.*'reference' dt=0.001 s"):
        fjctl.closed_loop(robot, plant=continuous, reference=sampled_ref)
    with pytest.raises(ValueError, match=r"\(dt=0.0001 s was asked for\)"):
        fjctl.closed_loop(robot, reference=sampled_ref, dt=1e-4)
    # static blocks of unspecified timebase fit any loop
    assert check_timebases([reference_system(paper_trajectory_74(), dt=None), continuous]) == 0
    with pytest.raises(ValueError, match="dt must be 0 \\(continuous time\\) or a positive"):
        fjctl.closed_loop(robot, dt=-1e-3)


def test_signal_factories_take_a_timebase():
    assert disturbance_pulse(2, dt=1e-3).dt == 1e-3
    assert measurement_noise(2, duration=1.0, dt=1e-3).dt == 1e-3
    with pytest.raises(ValueError, match="dt must be 0, a positive sampling period"):
        disturbance_pulse(2, dt=float("nan"))


def test_a_kernel_block_and_its_system_share_a_timebase():
    block = _blocks()[0].block
    assert KernelSystem(block).dt == TS
    with pytest.raises(ValueError, match="is discrete with dt = 0.01"):
        KernelSystem(block, dt=0.02)
    with pytest.raises(ValueError, match="dt of block 'b' must be 0"):
        KernelBlock(name="b", states=[], inputs=[], outputs=["y"], output=_plant_output, dt=-1.0)


def test_noise_without_an_estimator_is_added_to_the_controllers_feedback():
    robot = fjctl.models.paper_two_link()
    loop = fjctl.closed_loop(robot, noise=measurement_noise(2, duration=1.0))
    names = [s.name for s in loop.syslist]
    ctrl, plant, noise = (loop.syslist[names.index(k)] for k in ("smc", "plant", "noise"))
    offsets_in = np.cumsum([0] + [s.ninputs for s in loop.syslist])
    offsets_out = np.cumsum([0] + [s.noutputs for s in loop.syslist])

    def column(sys, label):
        return offsets_out[loop.syslist.index(sys)] + sys.output_labels.index(label)

    for i in range(2):
        row = offsets_in[loop.syslist.index(ctrl)] + ctrl.input_labels.index(f"theta[{i}]")
        wired = np.nonzero(loop.connect_map[row])[0]
        expected = [column(plant, f"theta[{i}]"), column(noise, f"n_theta[{i}]")]
        assert sorted(wired) == sorted(expected)
        row_q = offsets_in[loop.syslist.index(ctrl)] + ctrl.input_labels.index(f"q[{i}]")
        assert list(np.nonzero(loop.connect_map[row_q])[0]) == [column(plant, f"q[{i}]")]


def test_the_sampled_loop_converges_to_the_continuous_loop_at_first_order():
    # The torque is held over each period (a zero-order hold), an O(Ts)
    # perturbation of the continuous law: the error of the sampled loop at a
    # fixed time should fall as Ts.
    robot = fjctl.models.paper_two_link()
    horizon = 0.02
    continuous = fjctl.closed_loop(robot, fjctl.smc_controller(robot, rbf=False))
    tight = fjctl.SolverSettings("RK45", rtol=1e-11, atol=1e-13)
    exact = fjctl.simulate(continuous, [0.0, horizon], solver=tight, fused=False)
    q_exact = fjctl.signal(exact, "q")[:, -1]
    errors = []
    periods = [1e-4, 5e-5, 2.5e-5]
    for Ts in periods:
        loop = fjctl.closed_loop(robot, fjctl.smc_controller(robot, rbf=False, dt=Ts), dt=Ts)
        resp = fjctl.simulate(loop, horizon, fused=False)
        assert resp.time[-1] == pytest.approx(horizon)
        errors.append(float(np.max(np.abs(fjctl.signal(resp, "q")[:, -1] - q_exact))))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((orders > 0.85) & (orders < 1.15)), (errors, orders)
    assert errors[-1] < 1e-5  # rad, at 0.025 ms


def test_a_sampled_run_holds_its_record_once():
    # control.TimeResponseData copies what it is given; the response holds the
    # stepping's arrays instead, so simulating keeps one record in memory, and
    # the temporaries of the EKF's consistency test (under half a record on the
    # Section 7 EKF loop: 122 signals a sample) rather than a second copy
    import tracemalloc

    from fjctl.scenario import TrackingScenario

    ekf_loop, x0, _ = TrackingScenario(controller="smc_rbf_ekf", Ts=1e-4, horizon=0.3).build()
    fjctl.simulate(ekf_loop, 0.001, x0)  # compiled before measuring
    tracemalloc.start()
    try:
        resp = fjctl.simulate(ekf_loop, 0.2, x0)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    record = resp.states.nbytes + resp.outputs.nbytes
    assert resp.states.shape == (ekf_loop.nstates, resp.time.size)
    assert resp.outputs.shape == (ekf_loop.noutputs, resp.time.size)
    assert resp.inputs.shape == (0, resp.time.size)
    assert peak < 1.8 * record
