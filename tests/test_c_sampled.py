"""The sampled-data (discrete-time) blocks and loops compiled to C (fjctl.ccore).

Twin tests: each discrete block type alone, the sampled catalogue diagrams
and random sampled diagrams are evaluated in C (``CDiagram.evaluate``: the
next state and the outputs) and by python-control (``diagram.dynamics`` /
``diagram.output`` over the blocks' interpreted kernels) at seeded states;
they agree to 1e-12 relative to the magnitude of each vector.
"""

from __future__ import annotations

import numpy as np
import pytest
from diagram_catalogue import CATALOGUE, TS, Case, random_diagram

import fjctl
from fjctl.baselines import smc_do_controller, spc_ffc_controller
from fjctl.ccore.build import build_library
from fjctl.ccore.diagram import compile_diagram, diagram_source
from fjctl.digital.ekf import discrete_ekf
from fjctl.digital.plant import sampled_plant
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import smc_controller

RTOL = 1e-12
WARNINGS = ("-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wno-unused-function")


@pytest.fixture(scope="module")
def robot():
    return fjctl.models.paper_two_link()


def _worst(sys, points) -> float:
    compiled = compile_diagram(sys, check=bool(sys.nstates))
    worst = 0.0
    for t, x, u in points:
        dx, y = compiled.evaluate(t, x, u)
        assert np.all(np.isfinite(dx)) and np.all(np.isfinite(y)), f"non-finite at t = {t}"
        if sys.nstates:
            worst = max(worst, compiled.compare(t, x, u))
        else:  # a stateless block has no update to call
            ref = np.asarray(sys.output(t, x, u), float).reshape(-1)
            worst = max(worst, float(np.max(np.abs(y - ref))) / max(np.max(np.abs(ref)), 1e-300))
    return worst


def _block_points(sys, seed: int, times, x_scale: float, u_scale: float):
    rng = np.random.default_rng(seed)
    x0 = np.asarray(sys.block.x0, float)
    scale = np.maximum(np.abs(x0), np.asarray(sys.block.state_scale, float)) \
        if sys.block.state_scale is not None else np.maximum(np.abs(x0), 1.0)
    for t in times:
        yield (float(t), x0 + x_scale * scale * rng.standard_normal(x0.size),
               u_scale * rng.standard_normal(sys.ninputs))


# -- the ZOH plant -----------------------------------------------------------------------


@pytest.mark.parametrize("Ts, intersample, window", [
    (1e-4, None, None),
    (1e-4, 3, (0.00012, 0.00025)),      # both edges inside one period or the next
    (2e-3, None, (0.0011, 0.0017)),     # a long period with both edges inside
    (2e-3, 4, (0.0005, 0.0015)),        # edges on intersample instants
])
def test_zoh_plant_next_state_equals_the_interpreted_one(robot, Ts, intersample, window):
    dist = None if window is None else disturbance_pulse(robot.n, t_on=window[0],
                                                        t_off=window[1])
    plant = sampled_plant(robot.perturbed(1.2, 0.9, 1.1), Ts, intersample=intersample,
                          disturbance=dist)
    times = [0.0, 0.9 * Ts, Ts, 1e-4, 5e-4, 1e-3, 1.5e-3]
    assert _worst(plant, _block_points(plant, 3, times, 0.1, 5.0)) <= RTOL


def test_zoh_plant_tolerance_and_step_cap_are_followed(robot):
    # a loose tolerance takes other steps; a cap of a few steps fails the period (NaN)
    loose = sampled_plant(robot, 1e-3, tolerance=1e-4)
    assert _worst(loose, _block_points(loose, 4, [0.0, 0.3], 0.1, 5.0)) <= RTOL
    capped = sampled_plant(robot, 1e-3, max_steps=2)
    compiled = compile_diagram(capped, check=False)
    x, u = 0.1 * np.ones(capped.nstates), np.ones(capped.ninputs)
    dx, _ = compiled.evaluate(0.0, x, u)
    ref = np.asarray(capped.dynamics(0.0, x, u), float)
    assert np.all(np.isnan(ref)) and np.all(np.isnan(dx))


# -- discrete controllers ----------------------------------------------------------------


@pytest.mark.parametrize("options", [
    {"rbf": False},
    {"rbf": True},
    {"rbf": True, "delay": True},
    {"rbf": True, "delay": 3, "quantisation": 2 * np.pi / 2**12},
    {"rbf": False, "quantisation": 2 * np.pi / 2**10, "deta": "filtered"},
])
def test_discrete_smc_equals_the_interpreted_one(robot, options):
    ctrl = smc_controller(robot, dt=TS, **options)
    points = _block_points(ctrl, 5, np.linspace(0.0, 0.6, 6), 0.1, 0.5)
    assert _worst(ctrl, points) <= RTOL


@pytest.mark.parametrize("make", [
    lambda robot: smc_do_controller(robot, deta="filtered", dt=TS),
    lambda robot: smc_do_controller(robot, dt=1e-3, delay=True),
    lambda robot: spc_ffc_controller(robot, dt=TS),
    lambda robot: spc_ffc_controller(robot, dt=TS, delay=2, quantisation=1e-4),
])
def test_discrete_baselines_equal_the_interpreted_ones(robot, make):
    ctrl = make(robot)
    points = _block_points(ctrl, 6, np.linspace(0.0, 0.6, 6), 0.1, 0.5)
    assert _worst(ctrl, points) <= RTOL


# -- the discrete EKF --------------------------------------------------------------------


@pytest.mark.parametrize("state, jacobian", [("new", "exact"), ("new", "paper"),
                                             ("conventional", "exact")])
@pytest.mark.parametrize("Ts, substeps", [(1e-4, 0), (1e-3, 0), (1e-4, 2)])
def test_discrete_ekf_equals_the_interpreted_one(robot, state, jacobian, Ts, substeps):
    # Ts = 1 ms takes expm through its squarings (||F Ts|| of order 100)
    est = discrete_ekf(robot, state, jacobian, dt=Ts, substeps=substeps)
    points = list(_block_points(est, 7, [0.0, 0.1, 0.2, 0.3], 0.05, 0.2))
    assert _worst(est, points) <= RTOL
    # the estimate's own rows, apart from the covariance's larger scale
    compiled = compile_diagram(est)
    for t, x, u in points:
        dx, y = compiled.evaluate(t, x, u)
        ref_dx = np.asarray(est.dynamics(t, x, u), float)
        ref_y = np.asarray(est.output(t, x, u), float)
        m = 4 * robot.n
        assert np.max(np.abs(dx[:m] - ref_dx[:m])) <= RTOL * np.max(np.abs(ref_dx[:m]))
        assert np.max(np.abs(y - ref_y)) <= RTOL * np.max(np.abs(ref_y))


# -- discrete signals: the continuous kernels ---------------------------------------------


def test_discrete_signals_keep_the_continuous_kernels(robot):
    for make in (lambda dt: disturbance_pulse(robot.n, dt=dt),
                 lambda dt: measurement_noise(robot.n, duration=1.0, dt=dt)):
        assert make(TS).block.kernel_key == make(0).block.kernel_key
        sys = make(TS)
        points = [(t, np.zeros(0), np.zeros(0)) for t in (0.0, 0.25, 0.71234, 5.6, 7.0)]
        assert _worst(sys, points) <= RTOL


# -- diagrams ---------------------------------------------------------------------------


def _points(case: Case, seed: int, count: int = 8):
    rng = np.random.default_rng(seed)
    scale = np.concatenate([np.asarray(s.block.state_scale, float)
                            if s.block.state_scale is not None else np.ones(s.nstates)
                            for s in case.diagram.syslist])
    size = np.maximum(np.abs(case.x0), scale)
    yield 0.0, case.x0.copy()
    for k in range(count - 1):
        # whole samples, the disturbance window's edges among them
        t = TS * float(rng.integers(0, 6000) if k % 3 else rng.integers(54990, 65010))
        yield t, case.x0 + 0.05 * size * rng.standard_normal(case.x0.size)


def _check(case: Case, seed: int) -> float:
    compiled = compile_diagram(case.diagram)
    worst = 0.0
    for t, x in _points(case, seed):
        dx, y = compiled.evaluate(t, x, (), compiled.pack(case.params))
        assert np.all(np.isfinite(dx)) and np.all(np.isfinite(y)), f"non-finite at t = {t}"
        worst = max(worst, compiled.compare(t, x, (), case.params))
    return worst


SAMPLED = sorted(name for name in CATALOGUE if name.startswith("sampled_"))


# Each sampled loop compiles to C in a second or so, so all of them run by default.
@pytest.mark.parametrize("name", SAMPLED)
def test_sampled_catalogue_diagrams(name):
    assert _check(CATALOGUE[name](), seed=len(name)) <= RTOL


@pytest.mark.parametrize("seed", range(6))
def test_random_sampled_diagrams(seed):
    case = random_diagram(seed, dt=TS)
    assert _check(case, seed) <= RTOL


def test_generated_c_compiles_without_warnings(robot):
    # every discrete block type and option in one loop
    loop = fjctl.closed_loop(
        robot, smc_controller(robot, dt=TS, delay=True, quantisation=1e-4),
        plant=sampled_plant(robot.perturbed(1.2, 1.2, 1.2), TS, intersample=2,
                            disturbance=disturbance_pulse(robot.n)),
        estimator=discrete_ekf(robot, "new", "exact", dt=TS),
        noise=measurement_noise(robot.n, duration=1.0, dt=TS), dt=TS)
    source, _ = diagram_source(loop)
    build_library(source, "size_t fjctl_params_size(void);", name="sampled-warnings",
                  extra_flags=WARNINGS)


# -- simulate: the sampled loop stepped in C -------------------------------------------------


def _trajectory_gap(c_resp, plain) -> float:
    """Largest state difference, relative to each state's largest magnitude (floor 1e-9)."""
    size = np.maximum(np.max(np.abs(plain.states), axis=1, keepdims=True), 1e-9)
    return float(np.max(np.abs(c_resp.states - plain.states) / size))


@pytest.mark.parametrize("name", SAMPLED)
def test_simulate_steps_the_sampled_catalogue_in_c(name):
    # the same evaluations in the same order as python-control's interpreted
    # stepping: the trajectories differ by round-off alone
    case = CATALOGUE[name]()
    horizon = 0.02
    c_resp = fjctl.simulate(case.diagram, horizon, x0=case.x0, params=case.params)
    plain = fjctl.simulate(case.diagram, horizon, x0=case.x0, params=case.params, fused=False)
    assert c_resp.solver["backend"] == "c" and c_resp.solver["method"] == "discrete"
    assert c_resp.fused and not plain.fused
    assert c_resp.rhs_calls == plain.rhs_calls == round(horizon / TS) + 1
    np.testing.assert_array_equal(c_resp.time, plain.time)
    assert _trajectory_gap(c_resp, plain) <= 1e-9
    np.testing.assert_allclose(c_resp.outputs, plain.outputs, rtol=1e-9,
                               atol=1e-9 * np.max(np.abs(plain.outputs)))


@pytest.mark.parametrize("seed", range(2))
def test_simulate_steps_random_sampled_diagrams_in_c(seed):
    case = random_diagram(seed, dt=TS)
    c_resp = fjctl.simulate(case.diagram, 0.01, x0=case.x0, params=case.params)
    plain = fjctl.simulate(case.diagram, 0.01, x0=case.x0, params=case.params, fused=False)
    assert c_resp.solver["backend"] == "c"
    assert _trajectory_gap(c_resp, plain) <= 1e-9


def test_sampled_c_loop_stops_where_the_interpreted_one_does():
    # a bound that the transient crosses: the same sample, state and last state
    case = CATALOGUE["sampled_smc_rbf_disturbed"]()
    bound = {"plant.dtheta": 0.5}
    errors = []
    for fused in (None, False):
        with pytest.raises(fjctl.SimulationError) as info:
            fjctl.simulate(case.diagram, 0.05, x0=case.x0, bounds=bound, fused=fused)
        errors.append(info.value)
    c_err, plain_err = errors
    assert c_err.reason == plain_err.reason == "bound"
    assert c_err.t == plain_err.t and c_err.state == plain_err.state
    assert c_err.value == pytest.approx(plain_err.value, rel=1e-9)


def test_sampled_c_loop_counts_samples_against_the_budget():
    case = CATALOGUE["sampled_smc_rbf_disturbed"]()
    with pytest.raises(fjctl.SimulationError) as info:
        fjctl.simulate(case.diagram, 1.0, x0=case.x0,
                       solver=fjctl.SolverSettings(max_rhs_calls=3000))
    assert info.value.reason == "rhs_calls"
    # checked between chunks of samples: stopped within one chunk past the budget
    assert 3000 * TS <= info.value.t <= (3000 + 1024) * TS
