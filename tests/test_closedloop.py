"""Closed-loop tests: plant block, wiring, fused vs interconnected, parameters, errors.

Simulations here use the fused, compiled loop (one compile per structure and
process) and short horizons; tolerances are stated where they are used.
"""

from __future__ import annotations

import re

import control as ct
import numpy as np
import pytest

import fjctl
from fjctl.closedloop import (
    SimulationError,
    SolverSettings,
    closed_loop,
    closed_loop_x0,
    signal,
    simulate,
)
from fjctl.ekf import ekf, physical_covariances
from fjctl.fused import fuse
from fjctl.plant import plant
from fjctl.reference import paper_trajectory_74, sinusoid
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import smc_controller

ROBOT = fjctl.models.paper_two_link()
TRUE_ROBOT = ROBOT.perturbed(1.2, 1.2, 1.2)


def _error(resp):
    return signal(resp, "qd") - signal(resp, "q")


def _rms(resp, t_from):
    e = _error(resp)[:, resp.time >= t_from]
    return np.sqrt(np.mean(e**2, axis=1))


# -- plant -------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(5))
def test_plant_dynamics_equal_robot_dynamics_and_disturbances_enter_as_documented(seed):
    rng = np.random.default_rng(seed)
    sys = plant(ROBOT)
    x = rng.uniform(-1, 1, 8)
    u = rng.uniform(-20, 20, 2)
    d_link = rng.uniform(-5, 5, 2)
    d_motor = rng.uniform(-5, 5, 2)
    no_dist = sys.dynamics(0.0, x, np.concatenate([u, 0 * u, 0 * u]))
    np.testing.assert_allclose(no_dist, ROBOT.dynamics(x, u), rtol=1e-12, atol=1e-12)
    with_dist = sys.dynamics(0.0, x, np.concatenate([u, d_link, d_motor]))
    # link side: M ddq = ... + d_link; motor side: J ddtheta = ... + d_motor
    expected = ROBOT.dynamics(x, u).copy()
    expected[2:4] += np.linalg.solve(ROBOT.M(x[:2]), d_link)
    expected[6:8] += d_motor / ROBOT.J
    np.testing.assert_allclose(with_dist, expected, rtol=1e-11, atol=1e-11)
    np.testing.assert_array_equal(sys.output(0.0, x, np.zeros(6)), x)


def test_perturbed_plant_scales_the_model():
    x = np.array([0.3, -0.2, 0.1, 0.4, 0.29, -0.21, 0.0, 0.3])
    u = np.array([3.0, -1.0])
    sys = plant(TRUE_ROBOT)
    np.testing.assert_allclose(sys.dynamics(0, x, np.r_[u, 0, 0, 0, 0]),
                               TRUE_ROBOT.dynamics(x, u), rtol=1e-12)
    assert not np.allclose(TRUE_ROBOT.dynamics(x, u), ROBOT.dynamics(x, u))
    np.testing.assert_allclose(TRUE_ROBOT.M(x[:2]), 1.2 * ROBOT.M(x[:2]), rtol=1e-15)


# -- closed-loop behaviour ---------------------------------------------------------------


@pytest.fixture(scope="module")
def full_state_runs():
    """SMC and SMC + RBF, eps_s = 10, on the uncertain plant with a disturbance pulse."""
    out = {}
    for rbf in (False, True):
        loop = closed_loop(
            ROBOT,
            smc_controller(ROBOT, rbf=rbf),
            plant=TRUE_ROBOT,
            disturbance=disturbance_pulse(2, t_on=1.0, t_off=1.5),
        )
        out[rbf] = simulate(loop, 2.0)
    return out


def test_full_state_smc_tracks_with_bounded_error(full_state_runs):
    resp = full_state_runs[False]
    e = _error(resp)
    # 20 % model uncertainty, eps_s = 10: after the start-up transient the
    # error stays bounded, below 15 % of the 0.064 rad amplitude of (74)
    # and well below its initial value
    window = (resp.time >= 0.7) & (resp.time < 1.0)
    assert np.abs(e[:, window]).max() < 0.15 * 0.0637
    assert np.abs(e[:, window]).max() < 0.5 * np.abs(e[:, : window.argmax()]).max()
    assert np.all(np.isfinite(e))


def test_rbf_tracks_better_than_smc_for_the_same_switching_gain(full_state_runs):
    rms_smc = _rms(full_state_runs[False], 0.5)
    rms_rbf = _rms(full_state_runs[True], 0.5)
    # the paper's claim of Section 7.1 for eps_s = 10 (margin: 20 % per link)
    assert np.all(rms_rbf < 0.8 * rms_smc), (rms_rbf, rms_smc)


def test_simulation_records_solver_settings_and_call_count(full_state_runs):
    resp = full_state_runs[True]
    assert resp.fused is True
    assert resp.solver["method"] == SolverSettings().resolved(resp.fused)
    assert resp.rhs_calls > 100
    assert resp.wall_time > 0


# 32 stacked axes are too many for matplotlib's tight layout, which says so
@pytest.mark.filterwarnings("ignore:Tight layout not applied:UserWarning")
def test_a_response_plots_its_outputs_without_arguments(full_state_runs):
    mpl = pytest.importorskip("matplotlib")
    mpl.use("Agg")
    import matplotlib.pyplot as plt

    resp = full_state_runs[False]
    assert resp.ninputs == 0
    cplt = resp.plot()
    try:
        # one axes per output, each with the one line of that output
        assert cplt.lines.shape == (resp.noutputs, 1)
        for k in range(resp.noutputs):
            (line,) = cplt.lines[k, 0]
            np.testing.assert_array_equal(line.get_xdata(), resp.time)
            np.testing.assert_array_equal(line.get_ydata(), resp.outputs[k])
    finally:
        plt.close(cplt.figure)


def _torque_t0(resp):
    return signal(resp, "u")[:, 0]


def test_initial_state_comes_from_the_simulated_parameters():
    # The same structure as full_state_runs[False]: its compiled code is reused.
    loop = closed_loop(ROBOT, smc_controller(ROBOT, rbf=False), plant=TRUE_ROBOT,
                       disturbance=disturbance_pulse(2, t_on=1.0, t_off=1.5))
    params = {"smc.eps_s": 40.0}
    t = [0.0, 1e-4]
    implicit = simulate(loop, t, params=params)
    explicit = simulate(loop, t, closed_loop_x0(loop, params=params), params=params)
    default_start = simulate(loop, t, closed_loop_x0(loop), params=params)
    np.testing.assert_allclose(_torque_t0(implicit), _torque_t0(explicit), rtol=1e-12)
    np.testing.assert_allclose(implicit.states[:, 0], explicit.states[:, 0], rtol=1e-12)
    # The filtered dh_s/dt started at h_s(0) of other gains kicks the fast
    # law: the start-up torque is an order of magnitude larger.
    assert np.all(np.abs(_torque_t0(default_start)) > 10 * np.abs(_torque_t0(implicit)))


def test_smc_do_initial_state_comes_from_the_simulated_parameters():
    from fjctl.baselines import smc_do_controller

    loop = closed_loop(ROBOT, smc_do_controller(ROBOT), plant=TRUE_ROBOT)
    params = {"smc_do.eps_s": 40.0}
    t = [0.0, 1e-6]
    implicit = simulate(loop, t, params=params, fused=False)
    explicit = simulate(loop, t, closed_loop_x0(loop, params=params), params=params, fused=False)
    np.testing.assert_allclose(_torque_t0(implicit), _torque_t0(explicit), rtol=1e-12)
    default_x0 = closed_loop_x0(loop)
    assert not np.allclose(implicit.states[:, 0], default_x0, rtol=1e-3)
    default_start = simulate(loop, t, default_x0, params=params, fused=False)
    assert not np.allclose(_torque_t0(default_start), _torque_t0(implicit), rtol=1e-3)


def test_closed_loop_x0_rejects_unknown_params_like_simulate():
    loop = closed_loop(ROBOT, smc_controller(ROBOT))
    cases = [
        ({"eps_s": 40.0}, r"unknown key 'eps_s' \(keys are prefixed with the block name: "
                          r"'smc\.eps_s'\)"),
        ({"smc.eps_ss": 40.0}, r"unknown key 'smc\.eps_ss' \(did you mean 'smc\.eps_s'"),
    ]
    for params, match in cases:
        with pytest.raises(ValueError, match=match) as from_x0:
            closed_loop_x0(loop, params=params)
        with pytest.raises(ValueError, match=match) as from_simulate:
            simulate(loop, 0.1, params=params)
        assert str(from_x0.value) == str(from_simulate.value)
        assert "'smc.A_s'" in str(from_x0.value)  # the valid keys are listed
    with pytest.raises(TypeError, match=r"params\['smc\.eps_s'\] must be a number"):
        closed_loop_x0(loop, params={"smc.eps_s": "40"})
    with pytest.raises(TypeError, match="sys must be a diagram"):
        closed_loop_x0(smc_controller(ROBOT))


def test_closed_loop_with_ekf_stays_close_to_full_state():
    dist = {"t_on": 1.0, "t_off": 1.5}
    fs = simulate(closed_loop(ROBOT, smc_controller(ROBOT), plant=TRUE_ROBOT,
                              disturbance=disturbance_pulse(2, **dist)), 1.6)
    # Covariances in physical units (the paper's Q = R = P0 = I make the
    # continuous-time filter trust a 20 % wrong model; see physical_covariances).
    est = ekf(ROBOT, state="new", **physical_covariances(ROBOT, "new"))
    with_ekf = simulate(closed_loop(ROBOT, smc_controller(ROBOT), plant=TRUE_ROBOT,
                                    estimator=est,
                                    disturbance=disturbance_pulse(2, **dist)), 1.6)
    e_ekf = _error(with_ekf)
    late = fs.time >= 0.5
    # The EKF knows neither the model error nor the disturbance, so its link
    # estimate is biased and tracking degrades against full state.
    # Asserted: estimation error below 4 mrad, RMS error below a third of
    # the 0.064 rad amplitude, the error stays bounded.
    q_err = signal(with_ekf, "q") - signal(with_ekf, "q_hat")
    assert np.abs(q_err[:, late]).max() < 4e-3
    assert np.all(_rms(with_ekf, 0.5) < 0.0637 / 3)
    assert np.abs(e_ekf[:, late]).max() < 0.0637
    assert np.all(_rms(fs, 0.5) < _rms(with_ekf, 0.5))


# -- fused vs interconnected -------------------------------------------------------------


def test_fused_equals_interconnected_with_ekf_noise_and_disturbance():
    # The paper's Q = R = P0 = I: the trajectory tolerances below were measured
    # on this loop.  (With the physical defaults the high-gain filter makes the
    # noisy loop more sensitive, and round-off moves the two adaptive runs
    # apart by about 30 times the estimated integration error.)
    loop = closed_loop(
        ROBOT,
        smc_controller(ROBOT),
        plant=TRUE_ROBOT,
        estimator=ekf(ROBOT, state="new", covariances="paper"),
        disturbance=disturbance_pulse(2, t_on=0.05, t_off=0.1),
        noise=measurement_noise(2, duration=0.2, seed=3),
    )
    x0 = closed_loop_x0(loop)
    fused = fuse(loop)
    fused._update_params({})
    loop._update_params({})
    rng = np.random.default_rng(1)
    for t in (0.0, 0.07, 0.15):
        x = x0 + 0.01 * rng.standard_normal(x0.size)
        np.testing.assert_allclose(fused._rhs(t, x, []), loop._rhs(t, x, []),
                                   rtol=1e-10, atol=1e-8)
        np.testing.assert_allclose(fused._out(t, x, []), loop._out(t, x, []),
                                   rtol=1e-10, atol=1e-10)
    settings = SolverSettings("RK45", rtol=1e-8, atol=1e-10)  # one method for both
    a = simulate(loop, 0.15, x0, fused=True, solver=settings)
    b = simulate(loop, 0.15, x0, fused=False, solver=settings)
    assert a.fused and not b.fused
    # The right-hand sides agree to round-off (above), but round-off moves
    # the adaptive step sequence, so the trajectories agree only to the
    # integration error.  Estimate that error with a run at tolerances 100x
    # tighter and require the two paths to differ by no more than a few times
    # it (they differed by up to 1.5e-7 at values ~0.06 here), per state.
    tight_settings = SolverSettings("RK45", rtol=1e-10, atol=1e-12)
    tight = simulate(loop, 0.15, x0, fused=True, solver=tight_settings)
    error = np.max(np.abs(a.states - tight.states), axis=1)
    gap = np.max(np.abs(a.states - b.states), axis=1)
    assert np.all(gap <= 5.0 * error + 1e-12), np.max(gap / (error + 1e-12))
    assert np.max(gap / np.maximum(np.max(np.abs(tight.states), axis=1), 1e-300)) < 1e-5


@pytest.mark.parametrize("method", ["RK45", "BDF"])
def test_compiled_solver_takes_scipys_steps_on_a_fused_loop(method):
    # fjctl.integrators ports SciPy's step loops; on the fused loop both call
    # the same compiled right-hand side.  RK45 then takes the same steps;
    # BDF's Newton solves differ in round-off (LAPACK through another
    # binding), which on this loop, with its RBF adaptation bursts, flips a
    # few step decisions: its trajectories agree to the integration error,
    # estimated against a run with 100x tighter tolerances.
    loop = closed_loop(ROBOT, smc_controller(ROBOT), plant=TRUE_ROBOT,
                       disturbance=disturbance_pulse(2, t_on=0.1, t_off=0.2))
    compiled = simulate(loop, 0.3, solver=SolverSettings(method))
    plain = simulate(loop, 0.3, solver=SolverSettings(method, compiled=False))
    assert compiled.solver["compiled"] and not plain.solver["compiled"]
    assert compiled.fused and plain.fused
    gap = np.abs(signal(compiled, "q") - signal(plain, "q")).max()
    if method == "RK45":
        assert compiled.rhs_calls == plain.rhs_calls
        # round-off, amplified by the stiff loop, is all that separates them
        assert gap < 1e-9, gap
    else:
        assert compiled.jac_calls >= 1
        # the C path's Jacobians are finite differences, counted apart here
        steps = compiled.rhs_calls - compiled.solver.get("jacobian_rhs_calls", 0)
        assert abs(steps - plain.rhs_calls) <= 0.1 * plain.rhs_calls
        tight = simulate(loop, 0.3, solver=SolverSettings("RK45", rtol=1e-8, atol=1e-10))
        error = np.abs(signal(plain, "q") - signal(tight, "q")).max()
        assert gap <= 5 * error, (gap, error)


def test_a_fused_system_passed_to_simulate_takes_the_compiled_path():
    # simulate(fuse(loop)) must run exactly what simulate(loop) runs (the
    # compiled BDF on the same fused system), and fused=False must simulate
    # the diagram the fused system came from
    loop = closed_loop(ROBOT, smc_controller(ROBOT), plant=TRUE_ROBOT)
    fused = fuse(loop)
    from_diagram = simulate(loop, 0.2)
    from_fused = simulate(fused, 0.2)
    assert from_fused.fused and from_fused.solver["compiled"]
    assert from_fused.solver["method"] == from_diagram.solver["method"] == "BDF"
    assert from_fused.rhs_calls == from_diagram.rhs_calls
    np.testing.assert_array_equal(from_fused.states, from_diagram.states)
    interconnected = simulate(fused, 0.2, fused=False)
    assert not interconnected.fused and interconnected.solver["method"] == "RK45"
    assert list(interconnected.output_labels) == list(from_fused.output_labels)
    # two methods, each within its tolerance of the true trajectory
    gap = np.abs(signal(interconnected, "q") - signal(from_fused, "q")).max()
    assert gap < 1e-5, gap


def test_the_jacobian_pattern_of_a_loop_holds_every_dense_entry_along_a_trajectory():
    # the pattern (NaN probes plus sampled non-zeros) must hold every entry
    # the dense finite differences see along a trajectory, including the
    # fast network's, whose Gaussians underflow at the initial state
    from fjctl.ccore.run import jacobian_pattern

    loop = closed_loop(ROBOT, smc_controller(ROBOT), plant=TRUE_ROBOT)
    fused = fuse(loop)
    fused._update_params({})
    x0 = closed_loop_x0(loop)
    col_ptr, rows, group = jacobian_pattern(fused.compiled, 0.0, x0, fused._theta)
    assert group.max() + 1 < x0.size  # fewer evaluations than columns
    pattern = np.zeros((x0.size, x0.size), dtype=bool)
    for j in range(x0.size):
        pattern[rows[col_ptr[j]:col_ptr[j + 1]], j] = True
    resp = simulate(loop, 0.2, solver=SolverSettings("RK45"))
    for k in (0, 50, 120, 200):
        t, x = resp.time[k], np.ascontiguousarray(resp.states[:, k])
        dense = fused.jacobian(t, x) != 0
        assert not np.any(dense & ~pattern), np.argwhere(dense & ~pattern)


def test_compiled_bdf_is_accurate_on_the_loop_with_ekf():
    # the sparse Jacobian (grouped finite differences) serves only Newton's
    # iteration matrix: the solution is as accurate as a tight reference says
    loop = closed_loop(ROBOT, smc_controller(ROBOT), plant=TRUE_ROBOT,
                       estimator=ekf(ROBOT, state="new", **physical_covariances(ROBOT, "new")))
    got = simulate(loop, 0.2, solver=SolverSettings("BDF"))
    tight = simulate(loop, 0.2, solver=SolverSettings("RK45", rtol=1e-10, atol=1e-12))
    assert got.solver == {**got.solver, "method": "BDF", "compiled": True}
    error = np.abs(signal(got, "q") - signal(tight, "q")).max()
    assert error < 1e-5, error


# -- parameters --------------------------------------------------------------------------


def test_parameter_names_are_prefixed_and_never_collide():
    loop = closed_loop(ROBOT, smc_controller(ROBOT), estimator=ekf(ROBOT))
    keys = list(loop.params)
    assert "smc.eps_s" in keys and "ekf.Q" in keys and "plant.K" in keys
    assert "ekf.K" in keys and "smc.K" in keys  # same key name, different blocks
    assert len(keys) == len(set(keys))


def test_params_overridden_through_simulate_take_effect():
    loop = closed_loop(ROBOT, smc_controller(ROBOT, rbf=False), plant=TRUE_ROBOT)
    # RK45 as in the direct input_output_response call below (same arithmetic)
    rk45 = SolverSettings("RK45")
    base = simulate(loop, 0.5, solver=rk45)
    override = simulate(loop, 0.5, params={"smc.eps_s": [40.0, 40.0]}, solver=rk45)
    built = simulate(closed_loop(ROBOT, smc_controller(ROBOT, rbf=False, eps_s=40.0),
                                 plant=TRUE_ROBOT), 0.5, solver=rk45)
    np.testing.assert_allclose(override.states, built.states, rtol=1e-9, atol=1e-12)
    assert not np.allclose(override.states, base.states, rtol=1e-6)
    # and through control.input_output_response on the fused system directly
    fused = fuse(loop)
    params = {"smc.eps_s": [40.0, 40.0]}
    resp = ct.input_output_response(
        fused, override.time, 0, closed_loop_x0(loop, params), params=params,
        solve_ivp_method="RK45", solve_ivp_kwargs={"rtol": 1e-6, "atol": 1e-8},
    )
    np.testing.assert_allclose(resp.states, override.states, rtol=1e-9, atol=1e-12)


def test_bad_parameter_override_names_the_key():
    loop = closed_loop(ROBOT, smc_controller(ROBOT))
    with pytest.raises(ValueError, match=r"smc\.eps_s.*shape"):
        simulate(loop, 0.1, params={"smc.eps_s": [1.0, 2.0, 3.0]})
    with pytest.raises(ValueError, match=r"smc\.eps_s.*finite"):
        simulate(loop, 0.1, params={"smc.eps_s": [np.nan, 1.0]})


# -- user blocks -------------------------------------------------------------------------


def _user_pd(n=2, name="user_pd", gain=1.0):
    """A user's own block: motor-side PD with gravity compensation at q_d.

    ``gain=0`` gives the same block with zero torque, the baseline that
    shows the controller does something.  Gains 4000 N m/rad and 400 N m s/rad:
    with a tenth of them the first link lags the 0.5 Hz reference by a third
    of its amplitude.
    """
    def out(t, x, u, params):
        qd, dqd, th, dth = u[:n], u[n:2 * n], u[2 * n:3 * n], u[3 * n:]
        return gain * (4000.0 * (qd - th) + 400.0 * (dqd - dth) + ROBOT.G(qd))

    inputs = ([f"qd[{i}]" for i in range(n)] + [f"dqd[{i}]" for i in range(n)]
              + [f"theta[{i}]" for i in range(n)] + [f"dtheta[{i}]" for i in range(n)])
    return ct.nlsys(None, out, inputs=inputs, outputs=[f"u[{i}]" for i in range(n)],
                    name=name)


def test_a_user_block_replaces_the_controller():
    from fjctl.closedloop import PerformanceWarning, _outcome

    loop = closed_loop(ROBOT, _user_pd(), reference=sinusoid([0.05, 0.05], frequency_hz=0.5))
    # the user's block runs in Python inside the compiled loop, and says so once
    _outcome._WARNED.discard((loop.name, "user_pd"))
    with pytest.warns(PerformanceWarning, match="'user_pd'"):
        resp = simulate(loop, 0.3)
    assert resp.fused and resp.solver["fusion"]["python"] == ["user_pd"]
    e = _error(resp)
    assert np.all(np.isfinite(e))
    # Without torque the arm stays at rest (G(0) = 0) and the error is q_d
    # itself: the user's controller must track far better than that.
    idle = closed_loop(ROBOT, _user_pd(gain=0.0),
                       reference=sinusoid([0.05, 0.05], frequency_hz=0.5))
    e_idle = _error(simulate(idle, 0.3))
    assert np.abs(e_idle).max() > 0.03

    def rms(err):
        return np.sqrt(np.mean(err**2, axis=1))

    # per link, at most a quarter of the idle RMS error
    assert np.all(rms(e) < 0.25 * rms(e_idle))


# -- errors ------------------------------------------------------------------------------


def test_wrong_signal_name_is_reported():
    bad = ct.nlsys(None, lambda t, x, u, p: u[:2], inputs=["qd[0]", "qd[1]", "foo[0]", "foo[1]"],
                   outputs=["u[0]", "u[1]"], name="bad")
    with pytest.raises(ValueError, match="controller input 'foo'"):
        closed_loop(ROBOT, bad)


def test_wrong_signal_size_is_reported():
    three = fjctl.models.three_link_arm()
    with pytest.raises(ValueError, match="in .smc. u has 3 signals, expected 2"):
        closed_loop(ROBOT, smc_controller(three))


def test_duplicate_block_names_are_rejected():
    # (noise without an estimator is a noisy full-state measurement: see
    # tests/test_sampled_loop.py)
    with pytest.raises(ValueError, match="unique"):
        closed_loop(ROBOT, smc_controller(ROBOT, name="plant"))


def test_non_finite_derivative_raises_simulation_error_naming_the_time():
    # dx/dt = 1 until t = 0.02 s, then NaN: no step past 0.02 s is accepted
    # (the error estimate is NaN), the step collapses there and the failure
    # names the time reached and the state (x = t, 0.02 there)
    def deriv(t, x, u, params):
        return np.array([np.nan if t >= 0.02 else 1.0])

    nan_block = ct.nlsys(deriv, None, states=1, inputs=0, outputs=1, name="nan_block")
    for method in ("RK45", "Radau"):
        with pytest.raises(SimulationError) as info:
            simulate(nan_block, 0.05, [0.0], solver=SolverSettings(method))
        message = str(info.value)
        assert "algebraic loop" not in message
        match = re.search(r"at t = (\S+) s; largest state against its scale: "
                          r"nan_block\.x\[0\] = (\S+),", message)
        assert match, message
        assert float(match[1]) == pytest.approx(0.02, rel=1e-4)
        assert float(match[2]) == pytest.approx(0.02, rel=1e-4)


def test_non_finite_output_raises_simulation_error_naming_the_time():
    # a finite state whose output turns NaN at t = 0.02 s: the solver
    # succeeds, and the check of the response names the first bad sample
    def out(t, x, u, params):
        return x if t < 0.0195 else x * np.nan

    nan_out = ct.nlsys(lambda t, x, u, p: -x, out, states=1, inputs=0, outputs=1,
                       name="nan_out")
    with pytest.raises(SimulationError, match=r"non-finite state or output from "
                                              r"t = 0\.02 s \(y\[0\]\)"):
        simulate(nan_out, 0.05, [1.0])


def test_simulate_validates_its_arguments():
    loop = closed_loop(ROBOT, _user_pd(), reference=paper_trajectory_74())
    with pytest.raises(ValueError, match="T must"):
        simulate(loop, -1.0)
    with pytest.raises(ValueError, match="x0 must"):
        simulate(loop, 0.1, np.zeros(3))


def test_auto_method_picks_bdf_only_for_smooth_fused_loops():
    auto = SolverSettings()
    assert auto.method == "auto"
    assert auto.resolved(fused=True) == "BDF"
    assert auto.resolved(fused=False) == "RK45"
    assert auto.resolved(fused=True, kinks_per_second=1000.0) == "RK45"
    assert SolverSettings("Radau").resolved(fused=False, kinks_per_second=1e3) == "Radau"
    # the sampled noise block declares its kinks; simulate reads them
    from fjctl.closedloop import kinks_per_second

    noisy = closed_loop(ROBOT, smc_controller(ROBOT), estimator=ekf(ROBOT),
                        noise=measurement_noise(2, duration=0.1, rate=500.0))
    assert kinks_per_second(noisy) == 500.0
    assert kinks_per_second(closed_loop(ROBOT, smc_controller(ROBOT))) == 0.0
