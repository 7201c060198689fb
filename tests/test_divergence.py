"""Diverging and runaway simulations stop with SimulationError; simulate's arguments are checked.

Each divergence case of the paper's loop (plant mass x100, joint stiffness
1e-2, a 1e7 N m disturbance, eps_s = B_s = 1e6) must raise within 60 s of
wall time, naming the time, the block and the state.  The loops are fused
once per structure by a module fixture, so the timed calls measure the
simulation, not the C compilation.  Horizons are short: the divergences
happen early.
"""

from __future__ import annotations

import re
import time

import control as ct
import numpy as np
import pytest

import fjctl
from fjctl.closedloop import (
    SimulationError,
    SolverSettings,
    closed_loop,
    closed_loop_x0,
    simulate,
)
from fjctl.fused import fuse
from fjctl.plant import MIN_SPEED_BOUND
from fjctl.signals import disturbance_pulse

ROBOT = fjctl.models.paper_two_link()
TURN = 2 * np.pi  # the plant's documented angle bound: one revolution
HANG_GUARD = 60.0  # s of wall time within which every divergence must raise

_BOUND_MESSAGE = re.compile(
    r"state '(?P<label>[^']+)' of block '(?P<block>[^']+)' = (?P<value>\S+) exceeds its bound "
    r"(?P<bound>\S+) at t = (?P<t>\S+) s"
)


@pytest.fixture(scope="module")
def loops():
    """The divergence loops, fused (and so compiled) before any timing."""
    heavy = ROBOT.perturbed(1.2, 1.2, 1.2)
    out = {
        "mass": closed_loop(ROBOT, plant=ROBOT.perturbed(100, 100, 100)),
        "stiffness": closed_loop(fjctl.models.paper_two_link(K=1e-2)),
        "nominal": closed_loop(ROBOT),
        "disturbance": closed_loop(
            ROBOT, plant=heavy,
            disturbance=disturbance_pulse(2, link=1e7, motor=1e7, t_on=0.1, t_off=0.2),
        ),
    }
    for loop in out.values():
        fuse(loop)
    # and the C integrators (compiled on first use)
    for method in ("BDF", "RK45"):
        simulate(out["nominal"], 0.002, solver=SolverSettings(method))
    return out


def _raises_in_time(loop, T, **kwargs):
    start = time.perf_counter()
    with pytest.raises(SimulationError) as info:
        simulate(loop, T, **kwargs)
    elapsed = time.perf_counter() - start
    assert elapsed < HANG_GUARD, elapsed
    return str(info.value)


def _bound_trip(message):
    match = _BOUND_MESSAGE.search(message)
    assert match, message
    return (match["block"], match["label"], float(match["value"]), float(match["bound"]),
            float(match["t"]))


# -- divergence: state bounds -----------------------------------------------------------


def test_plant_mass_times_100_raises_when_a_motor_angle_passes_one_revolution(loops):
    message = _raises_in_time(loops["mass"], 2.0)
    block, label, value, bound, t = _bound_trip(message)
    assert block == "plant" and re.fullmatch(r"(q|theta)\[[01]\]", label), message
    assert bound == pytest.approx(TURN, rel=1e-5)  # printed to 6 digits
    assert abs(value) > bound and 0 < t < 2.0
    # the same run without bounds: the state crosses the bound at the reported
    # time (within one output sample of 1 ms) and the loop is far off its
    # 0.064 rad reference there
    free = simulate(loops["mass"], np.ceil(t * 1000) / 1000 + 0.002, bounds=False)
    row = np.abs(free.states[list(free.state_labels).index(f"plant_{label}")])
    first = free.time[np.argmax(row > TURN)]
    assert row.max() > TURN and abs(first - t) <= 1.5e-3, (first, t)


def test_stiffness_1e_2_raises_on_a_motor_speed(loops):
    message = _raises_in_time(loops["stiffness"], 1.0)
    block, label, value, bound, t = _bound_trip(message)
    assert block == "plant" and label.startswith(("dtheta", "theta", "dq", "q"))
    # 2 pi sqrt(K/J) is only 2 rad/s with this robot's K = 1e-2, J = 0.1: the
    # speed bound is the floor then, and an angle or a speed beyond it trips
    assert TURN * np.sqrt(1e-2 / 0.1) < MIN_SPEED_BOUND
    if label.startswith("d"):
        assert bound == pytest.approx(MIN_SPEED_BOUND, rel=1e-5)
    else:
        assert bound == pytest.approx(TURN, rel=1e-5)
    assert abs(value) > bound and t < 1.0


def test_a_1e7_newton_metre_disturbance_raises_after_it_starts(loops):
    message = _raises_in_time(loops["disturbance"], 0.5)
    block, label, value, bound, t = _bound_trip(message)
    assert block == "plant"
    # the 20 % heavier loop is well inside its bounds until the pulse at 0.1 s
    assert 0.1 <= t < 0.25, message


def test_huge_sliding_gains_raise_on_the_bounds_and_without_them_on_the_budget(loops):
    params = {"smc.eps_s": 1e6, "smc.B_s": 1e6}
    block, label, value, bound, t = _bound_trip(_raises_in_time(loops["nominal"], 0.2,
                                                                params=params))
    assert block == "plant" and abs(value) > bound and t < 0.01
    # bounds off: the steps collapse and the evaluation budget stops the run
    budget = SolverSettings(max_rhs_calls=20_000)
    message = _raises_in_time(loops["nominal"], 0.2, params=params, bounds=False, solver=budget)
    match = re.search(r"right-hand-side calls exhausted: (\d+) evaluations.*"
                      r"max_rhs_calls = 20000\) by t = (\S+) s of 0\.2 s.*"
                      r"largest state against its scale: (\S+) = ", message)
    assert match, message
    # the compiled loop stops at the first step attempt past the budget: one
    # step's evaluations (at most a Jacobian's and four Newton iterations) over
    assert 20_000 <= int(match[1]) < 20_000 + 200
    assert float(match[2]) < 0.2


def test_the_evaluation_budget_of_a_solver_in_python_is_exact(loops):
    # SciPy's RK45 on the fused system: every call goes through simulate's
    # counter, which refuses the call after the budget
    params = {"smc.eps_s": 1e6, "smc.B_s": 1e6}
    settings = SolverSettings("RK45", compiled=False, max_rhs_calls=3000)
    message = _raises_in_time(loops["nominal"], 0.2, params=params, bounds=False,
                              solver=settings)
    assert re.search(r"exhausted: 3000 evaluations .*max_rhs_calls = 3000\) by t = ", message)


def test_the_wall_time_budget_stops_a_runaway_run(loops):
    params = {"smc.eps_s": 1e6, "smc.B_s": 1e6}
    # the evaluation budget out of the way: the compiled loop is fast enough
    # to spend the default one before half a second
    settings = SolverSettings(max_wall_time=0.5, max_rhs_calls=10**12)
    start = time.perf_counter()
    with pytest.raises(SimulationError, match=r"wall-time budget exhausted: (\S+) s "
                                              r"\(SolverSettings.max_wall_time = 0.5 s\)"):
        simulate(loops["nominal"], 0.2, params=params, bounds=False, solver=settings)
    # checked each time the compiled loop returns (256 steps or 20,000 calls)
    assert time.perf_counter() - start < 10.0


@pytest.mark.parametrize("path", ["scipy", "interpreted"])
def test_bounds_stop_the_run_at_the_same_step_on_every_path(loops, path):
    # RK45 everywhere: the compiled port (checking in its loop) takes SciPy's
    # steps (checked after each step, on the fused system or the diagram), so
    # the first state out of bounds is found at the same time to round-off
    params = {"smc.eps_s": 1e6, "smc.B_s": 1e6}
    ref = _bound_trip(_raises_in_time(loops["nominal"], 0.01, params=params,
                                      solver=SolverSettings("RK45")))
    kwargs = {"scipy": dict(solver=SolverSettings("RK45", compiled=False)),
              "interpreted": dict(solver=SolverSettings("RK45"), fused=False)}[path]
    got = _bound_trip(_raises_in_time(loops["nominal"], 0.01, params=params, **kwargs))
    assert got[:2] == ref[:2] == ("plant", got[1])
    np.testing.assert_allclose(got[2:], ref[2:], rtol=1e-5)  # 6 printed digits


def test_bounds_can_be_widened_by_block_base_or_label(loops):
    params = {"smc.eps_s": 1e6, "smc.B_s": 1e6}
    wide = {"plant.dtheta": 1e9, "plant.dq": 1e9, "plant.theta[0]": 0.5}
    block, label, value, bound, t = _bound_trip(
        _raises_in_time(loops["nominal"], 0.01, params=params, bounds=wide))
    assert (label, bound) in (("theta[0]", 0.5), ("theta[1]", TURN), ("q[0]", TURN),
                              ("q[1]", TURN))
    resp = simulate(loops["nominal"], 0.01, bounds={"plant": 50.0})
    assert set(resp.solver["state_bounds"].values()) == {50.0}
    with pytest.raises(ValueError, match=r"bounds: no block or state 'plnt'.*'plant'"):
        simulate(loops["nominal"], 0.01, bounds={"plnt": 1.0})
    with pytest.raises(ValueError, match=r"bounds\['plant.q'\] must be positive"):
        simulate(loops["nominal"], 0.01, bounds={"plant.q": -1.0})
    with pytest.raises(TypeError, match=r"bounds\['plant'\] must be a real number"):
        simulate(loops["nominal"], 0.01, bounds={"plant": "big"})
    with pytest.raises(ValueError, match=r"x0: state plant.q\[0\] = 7 is outside its bound"):
        x0 = closed_loop_x0(loops["nominal"])
        x0[list(loops["nominal"].state_labels).index("plant_q[0]")] = 7.0
        simulate(loops["nominal"], 0.01, x0)


def test_a_normal_paper_loop_stays_well_inside_bounds_and_budgets(loops):
    resp = simulate(loops["nominal"], 0.3)
    record = resp.solver
    bounds = record["state_bounds"]
    speed = TURN * np.sqrt(ROBOT.K / ROBOT.J)  # 1987 rad/s
    for i in range(2):
        assert bounds[f"plant.q[{i}]"] == bounds[f"plant.theta[{i}]"] == pytest.approx(TURN)
        assert bounds[f"plant.dq[{i}]"] == bounds[f"plant.dtheta[{i}]"] == pytest.approx(speed[i])
    labels = list(resp.state_labels)
    for name, bound in bounds.items():
        row = resp.states[labels.index(name.replace(".", "_", 1))]
        assert np.abs(row).max() < 0.05 * bound, name  # margin of 20 at least
    assert record["max_rhs_calls"] == 200_000 + 500_000 * 0.3
    assert record["max_wall_time"] == pytest.approx(600 + 120 * 0.3)
    assert resp.rhs_calls < 0.05 * record["max_rhs_calls"]


@pytest.mark.slow
def test_the_disturbance_case_as_reported_raises_within_the_hang_guard(loops):
    # the pulse in its default window 5.5-6.5 s, on the nominal plant
    loop = closed_loop(ROBOT, disturbance=disturbance_pulse(2, link=1e7, motor=1e7))
    fuse(loop)
    block, label, value, bound, t = _bound_trip(_raises_in_time(loop, 10.0))
    assert block == "plant" and 5.5 <= t < 6.5


# -- solver failures ----------------------------------------------------------------------


@pytest.mark.parametrize("method", ["RK45", "BDF"])
def test_a_solver_failure_names_the_time_and_the_largest_state(method):
    # x0' = x0^2 from x0(0) = 1 is x0 = 1 / (1 - t): the step collapses before
    # t = 1; x1' = -x1 stays below 1
    blow_up = ct.nlsys(lambda t, x, u, p: np.array([x[0] ** 2, -x[1]]), None, states=2,
                       inputs=0, outputs=2, name="blow_up")
    with pytest.raises(SimulationError, match="step size") as info:
        simulate(blow_up, 2.0, [1.0, 1.0], solver=SolverSettings(method))
    match = re.search(r"at t = (\S+) s; largest state against its scale: blow_up.x\[0\] = (\S+),",
                      str(info.value))
    assert match, info.value
    t, x = float(match[1]), float(match[2])
    assert 0.999 < t <= 1.0 and x > 1e6


# -- arguments of simulate ----------------------------------------------------------------


def test_the_time_vector_is_validated():
    loop = closed_loop(ROBOT)
    with pytest.raises(ValueError, match=r"T must be finite: T\[1\] = nan"):
        simulate(loop, [0.0, np.nan, 0.2])
    with pytest.raises(ValueError, match=r"T must be finite: T\[2\] = inf"):
        simulate(loop, [0.0, 0.1, np.inf])
    for bad in (np.nan, np.inf, 0.0, -1.0):
        with pytest.raises(ValueError, match="T must be a positive final time"):
            simulate(loop, bad)
    with pytest.raises(TypeError, match="T must be a real number, got str"):
        simulate(loop, "1")
    with pytest.raises(TypeError, match="T must be real numbers"):
        simulate(loop, ["0", "1"])
    with pytest.raises(ValueError, match="T must be strictly increasing"):
        simulate(loop, [0.0, 0.2, 0.1])
    with pytest.raises(ValueError, match="at least two output times"):
        simulate(loop, 1e-4)


def test_rate_is_validated():
    loop = closed_loop(ROBOT)
    for bad in (0, -5.0, np.nan, np.inf):
        with pytest.raises(ValueError, match="rate must be a positive, finite sample rate"):
            simulate(loop, 0.1, rate=bad)
    for bad in ("x", True):
        with pytest.raises(TypeError, match="rate must be a real number"):
            simulate(loop, 0.1, rate=bad)
    # None is the default: 1000 Hz for a continuous loop, every sample of a discrete one
    assert simulate(loop, 0.01, rate=None).time.size == 11


def test_x0_and_solver_are_validated():
    loop = closed_loop(ROBOT)
    with pytest.raises(TypeError, match="x0 must be real numbers"):
        simulate(loop, 0.1, ["a"] * loop.nstates)
    with pytest.raises(ValueError, match=r"x0 must be finite with shape \(30,\)"):
        simulate(loop, 0.1, np.full(loop.nstates, np.nan))
    with pytest.raises(TypeError, match="solver must be a SolverSettings or None, got str"):
        simulate(loop, 0.1, solver="BDF")


@pytest.mark.parametrize(
    ("kwargs", "error", "pattern"),
    [
        ({"rtol": "a"}, TypeError, r"SolverSettings.rtol must be a real number, got str"),
        ({"rtol": -1e-6}, ValueError, r"SolverSettings.rtol must be finite and positive"),
        ({"rtol": np.nan}, ValueError, r"SolverSettings.rtol must be finite and positive"),
        ({"atol": -1.0}, ValueError, r"SolverSettings.atol must be finite and non-negative"),
        ({"atol": "1e-8"}, TypeError, r"SolverSettings.atol must be a real number"),
        ({"max_step": 0.0}, ValueError, r"SolverSettings.max_step must be positive"),
        ({"max_step": -1.0}, ValueError, r"SolverSettings.max_step must be positive"),
        ({"max_step": np.nan}, ValueError, r"SolverSettings.max_step must be positive"),
        ({"method": "Euler"}, ValueError, r"SolverSettings.method must be one of"),
        ({"method": 45}, ValueError, r"SolverSettings.method must be one of"),
        ({"compiled": "yes"}, TypeError, r"SolverSettings.compiled must be a bool"),
        ({"max_rhs_calls": 0}, ValueError, r"SolverSettings.max_rhs_calls must be positive"),
        ({"max_rhs_calls": 1.5}, TypeError, r"SolverSettings.max_rhs_calls must be an int"),
        ({"max_wall_time": 0.0}, ValueError, r"SolverSettings.max_wall_time must be positive"),
    ],
)
def test_solver_settings_are_validated(kwargs, error, pattern):
    with pytest.raises(error, match=pattern):
        SolverSettings(**kwargs)


def test_unknown_or_unprefixed_params_are_rejected_with_the_valid_keys():
    loop = closed_loop(ROBOT)
    with pytest.raises(ValueError, match=r"unknown key 'eps_s' \(keys are prefixed with the "
                                         r"block name: 'smc.eps_s'\).*'plant.K'"):
        simulate(loop, 0.1, params={"eps_s": 1})
    with pytest.raises(ValueError, match=r"'smc.esp_s' \(did you mean 'smc.eps_s'"):
        simulate(loop, 0.1, params={"smc.esp_s": 1})
    with pytest.raises(ValueError, match=r"unknown key 'nothing_like_it'; the parameters"):
        simulate(loop, 0.1, params={"nothing_like_it": 1})
    with pytest.raises(TypeError, match=r"params\['smc.eps_s'\] must be a number"):
        simulate(loop, 0.1, params={"smc.eps_s": "10"})
    with pytest.raises(TypeError, match="params must be a dict"):
        simulate(loop, 0.1, params=[("smc.eps_s", 10.0)])


def test_the_recorded_rtol_is_the_one_used():
    decay = ct.nlsys(lambda t, x, u, p: -x, None, states=1, inputs=0, outputs=1, name="decay")
    floor = 100 * np.finfo(float).eps  # SciPy's validate_tol raises smaller rtol to this
    with pytest.warns(UserWarning, match="rtol"):
        resp = simulate(decay, 0.01, [1.0], solver=SolverSettings("RK45", rtol=1e-20))
    assert resp.solver["rtol"] == floor
    assert simulate(decay, 0.01, [1.0]).solver["rtol"] == 1e-6
