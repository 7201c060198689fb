"""Tests of the continuous-time EKFs (42)-(44) with the conventional (38) and new (45) states."""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

import fjctl
from fjctl.ekf import (
    covariance_matrix,
    covariance_states,
    covariances,
    ekf,
    ekf_signal_labels,
    initial_estimate,
)
from fjctl.plant import plant

N = 2
M4 = 4 * N
NP = M4 * (M4 + 1) // 2  # covariance states: the upper triangle of P
VARIANTS = [("conventional", "exact"), ("new", "exact"), ("new", "paper")]


@pytest.fixture(scope="module")
def robot():
    return fjctl.models.paper_two_link()


def _spd(rng, m, scale=1.0):
    A = rng.normal(size=(m, m))
    return scale * (A @ A.T / m + 0.5 * np.eye(m))


def _random_state(robot, rng, state):
    """A seeded conventional state away from equilibrium, in the coordinates of ``state``."""
    x = np.concatenate([
        rng.uniform(-1.0, 1.0, N),       # q
        rng.uniform(-2.0, 2.0, N),       # dq
        np.zeros(N), rng.uniform(-2.0, 2.0, N),
    ])
    x[2 * N : 3 * N] = x[:N] + rng.uniform(-0.01, 0.01, N)  # small spring deflection
    return x if state == "conventional" else robot.conventional_to_new(x)


def _reference_rhs(robot, state, form, x, P, y, u, Q, R):
    """(42)-(44) written out with explicit H, an explicit R^-1 and the robot's numpy API."""
    H = np.zeros((2 * N, M4))
    H[:, 2 * N :] = np.eye(2 * N)
    f = robot.dynamics(x, u, state=state)
    F = robot.jacobian(x, u, state=state, form=form)
    L = P @ H.T @ np.linalg.inv(R)  # (44)
    dx = f + L @ (y - H @ x)  # (42)
    dP = F @ P + P @ F.T + Q - L @ H @ P  # (43)
    return dx, dP


# -- structure -------------------------------------------------------------------------


@pytest.mark.parametrize("state", ["conventional", "new"])
def test_signals_params_and_initial_state(robot, state):
    est = ekf(robot, state, name="obs")
    labels = ekf_signal_labels(N, state)
    assert est.input_labels == ["theta_m[0]", "theta_m[1]", "dtheta_m[0]", "dtheta_m[1]",
                                "u[0]", "u[1]"]
    assert est.state_labels[:M4] == [f"xhat[{i}]" for i in range(M4)]
    assert est.state_labels[M4] == "P[0,0]" and est.state_labels[M4 + 1] == "P[0,1]"
    assert est.state_labels[M4 + M4] == "P[1,1]" and est.state_labels[-1] == f"P[{M4 - 1},{M4 - 1}]"
    assert est.nstates == M4 + NP
    assert est.output_labels == labels["outputs"]
    expected_out = 4 * N if state == "conventional" else 6 * N
    assert est.noutputs == expected_out
    assert "q_hat[1]" in est.output_labels and "dq_hat[0]" in est.output_labels
    assert set(est.params) == {f"obs.{k}" for k in ("p", "K", "J", "scale", "Q", "R")}
    # the defaults: the covariances of the physics (fjctl.ekf.covariances)
    cov = covariances(robot, state)
    assert_allclose(est.params["obs.Q"], cov["Q"], rtol=1e-15, atol=0)
    assert_allclose(est.params["obs.R"], cov["R"], rtol=1e-15, atol=0)
    assert_allclose(covariance_matrix(est.x0[M4:], M4), cov["P0"], rtol=1e-15, atol=0)
    assert_array_equal(est.x0[:M4], np.zeros(M4))
    assert est.block.feedthrough is False
    # the paper's preset: Q = R = P(0) = I (Section 7.2)
    paper = ekf(robot, state, covariances="paper", name="obs")
    assert_array_equal(paper.params["obs.Q"], np.eye(M4))
    assert_array_equal(paper.params["obs.R"], np.eye(2 * N))
    assert_array_equal(covariance_matrix(paper.x0[M4:], M4), np.eye(M4))


def test_covariance_shorthands(robot):
    est = ekf(robot, Q=2.0, R=np.arange(1.0, 5.0), P0=np.full(M4, 3.0))
    assert_array_equal(est.params["ekf.Q"], 2.0 * np.eye(M4))
    assert_array_equal(est.params["ekf.R"], np.diag(np.arange(1.0, 5.0)))
    assert_array_equal(covariance_matrix(est.x0[M4:], M4), 3.0 * np.eye(M4))


def test_covariance_states_round_trip():
    rng = np.random.default_rng(11)
    P = np.stack([_spd(rng, M4) for _ in range(3)])
    states = covariance_states(P)
    assert states.shape == (3, NP)
    labels = ekf_signal_labels(N)["states"][M4:]
    for k, label in enumerate(labels):  # state P[i,j] holds P[i, j], i <= j
        i, j = (int(v) for v in label[2:-1].split(","))
        assert i <= j
        assert_array_equal(states[:, k], P[:, i, j])
    assert_array_equal(covariance_matrix(states, M4), P)
    with pytest.raises(ValueError, match="P must have shape"):
        covariance_states(np.ones((3, 4)))
    with pytest.raises(ValueError, match="states must have 36 entries"):
        covariance_matrix(np.ones(35), M4)


def test_initial_estimate(robot):
    rng = np.random.default_rng(7)
    q, dq, th, dth = (rng.normal(size=N) for _ in range(4))
    conv = initial_estimate(robot, "conventional", q, dq, th, dth)
    assert_array_equal(conv, np.concatenate([q, dq, th, dth]))
    new = initial_estimate(robot, "new", q, dq, th, dth)
    assert_allclose(new[:N], robot.K * (q - th), rtol=1e-15)  # (3)
    assert_allclose(new[N : 2 * N], robot.K * (dq - dth), rtol=1e-15)
    assert_allclose(robot.new_to_conventional(new), conv, rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="dq must be finite with shape"):
        initial_estimate(robot, "new", q, dq[:1], th, dth)
    with pytest.raises(ValueError, match="state must be"):
        initial_estimate(robot, "links", q, dq, th, dth)


# -- the kernels against (42)-(44) -----------------------------------------------------


@pytest.mark.parametrize(("state", "form"), VARIANTS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_update_matches_equations(robot, state, form, seed):
    from fjctl.ekf import ekf_kernels

    rng = np.random.default_rng(seed)
    Q, R, P = _spd(rng, M4), _spd(rng, 2 * N, 0.1), _spd(rng, M4, 10.0)
    x = _random_state(robot, rng, state)
    y = x[2 * N :] + rng.normal(scale=0.01, size=2 * N)  # noisy [theta, dtheta]
    u = rng.normal(scale=5.0, size=N)
    est = ekf(robot, state, form, Q=Q, R=R)
    theta = est.block.pack(est.params)
    form_used = "exact" if state == "conventional" else form
    update, _ = ekf_kernels(robot.kernels(), state, form_used)
    rhs = update(0.0, np.concatenate([x, covariance_states(P)]), np.concatenate([y, u]), theta)
    dx, dP = _reference_rhs(robot, state, form, x, P, y, u, Q, R)
    # Round-off only: different summation orders and products with H written out.
    assert rhs.shape == (M4 + NP,)
    assert_allclose(rhs[:M4], dx, rtol=1e-12, atol=1e-12 * np.abs(dx).max())
    assert_allclose(covariance_matrix(rhs[M4:], M4), dP, rtol=1e-12,
                    atol=1e-12 * np.abs(dP).max())


def test_conventional_paper_is_exact(robot):
    """(40) as printed is the exact derivative of (39): both forms give one filter."""
    rng = np.random.default_rng(4)
    a, b = ekf(robot, "conventional", "exact"), ekf(robot, "conventional", "paper")
    X = np.concatenate([_random_state(robot, rng, "conventional"),
                        covariance_states(_spd(rng, M4))])
    u = rng.normal(size=3 * N)
    theta = a.block.pack(a.params)
    assert_array_equal(a.block.update(0.0, X, u, theta), b.block.update(0.0, X, u, theta))
    assert b.block.info["jacobian"] == "paper"


def test_new_state_outputs(robot):
    rng = np.random.default_rng(5)
    est = ekf(robot, "new")
    x_conv = _random_state(robot, rng, "conventional")
    X = np.concatenate([robot.conventional_to_new(x_conv), covariance_states(np.eye(M4))])
    out = est.block.output(0.0, X, np.zeros(3 * N), est.block.pack(est.params))
    assert_allclose(out[:M4], X[:M4], rtol=0, atol=0)
    # (3): q_hat = theta_hat + Z_hat/K, dq_hat = dtheta_hat + dZ_hat/K
    assert_allclose(out[M4:], x_conv[: 2 * N], rtol=1e-12, atol=1e-14)


def test_params_override_takes_effect(robot):
    rng = np.random.default_rng(8)
    est = ekf(robot, "new", "paper", covariances="paper")  # built with Q = I
    X = np.concatenate([_random_state(robot, rng, "new"), covariance_states(np.eye(M4))])
    u = rng.normal(size=3 * N)
    base = est.updfcn(0.0, X, u, {})
    scaled = est.updfcn(0.0, X, u, {"ekf.Q": 3.0 * np.eye(M4)})
    # Q enters (43) additively: the covariance rate moves by exactly 2 I.
    assert_allclose(covariance_matrix((scaled - base)[M4:], M4), 2.0 * np.eye(M4), atol=1e-9)
    assert_array_equal(scaled[:M4], base[:M4])
    # R enters through the gain (44): halving R doubles the innovation term of (42).
    f = robot.dynamics(X[:M4], u[2 * N :], state="new")
    base_inj = base[:M4] - f
    half_r = est.updfcn(0.0, X, u, {"ekf.R": 0.5 * np.eye(2 * N)})
    assert_allclose(half_r[:M4] - f, 2.0 * base_inj, rtol=1e-9, atol=1e-9)


def test_params_override_in_simulation(robot):
    """``input_output_response(params=...)`` reaches the kernel's theta."""
    T = np.linspace(0.0, 1e-3, 3)
    U = np.zeros((3 * N, T.size))
    U[: 2 * N] = 0.01  # a constant innovation
    kw = {"solve_ivp_method": "LSODA", "solve_ivp_kwargs": {"rtol": 1e-9, "atol": 1e-12}}
    built = ekf(robot, "new", "paper", Q=4.0)
    overridden = ekf(robot, "new", "paper")
    a = ct.input_output_response(built, T, U, built.x0, return_x=True, **kw)
    b = ct.input_output_response(overridden, T, U, overridden.x0, return_x=True,
                                 params={"ekf.Q": 4.0 * np.eye(M4)}, **kw)
    c = ct.input_output_response(overridden, T, U, overridden.x0, return_x=True, **kw)
    assert_allclose(b.states, a.states, rtol=1e-12, atol=1e-12)
    assert not np.allclose(c.states[M4:], a.states[M4:], rtol=1e-6, atol=1e-9)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"state": "links"}, "state must be 'conventional' or 'new'"),
        ({"jacobian": "approx"}, "jacobian must be 'exact' or 'paper'"),
        ({"Q": np.ones((3, 3))}, "Q must be a scalar, a vector of length 8"),
        ({"Q": np.triu(np.ones((M4, M4)))}, "Q must be symmetric"),
        ({"Q": -np.eye(M4)}, "Q must be positive definite"),
        ({"Q": np.full(M4, np.nan)}, "Q must be finite"),
        ({"R": np.diag([1.0, 1.0, 0.0, 1.0])}, "R must be positive definite"),
        ({"R": np.eye(M4)}, "R must be a scalar, a vector of length 4"),
        ({"P0": np.diag(np.r_[np.ones(M4 - 1), -1.0])}, "P0 must be positive definite"),
        ({"xhat0": np.zeros(3)}, r"xhat0 must be finite with shape \(8,\)"),
        ({"xhat0": np.full(M4, np.inf)}, "xhat0 must be finite"),
    ],
)
def test_bad_arguments(robot, kwargs, match):
    with pytest.raises(ValueError, match=match):
        ekf(robot, **kwargs)


def test_bad_robot():
    with pytest.raises(TypeError, match="robot must be a FlexibleJointRobot"):
        ekf("paper_two_link")  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("params", "match"),
    [
        ({"obs.Q": -np.eye(M4)}, "parameter 'obs.Q' must be positive definite"),
        ({"obs.Q": np.triu(np.ones((M4, M4)))}, "parameter 'obs.Q' must be symmetric"),
        ({"obs.R": np.zeros((2 * N, 2 * N))}, "parameter 'obs.R' must be positive definite"),
        ({"obs.R": np.eye(3)}, r"parameter 'obs.R' must have shape \(4, 4\)"),
        ({"obs.K": -np.ones(N)}, "parameter 'obs.K' must be positive"),
    ],
)
def test_bad_params_override(robot, params, match):
    est = ekf(robot, name="obs")
    with pytest.raises(ValueError, match=match):
        est.block.pack(params)


# -- convergence on the full plant (1)-(3) ---------------------------------------------

Q0 = np.array([0.2, -0.1])  # link configuration the plant starts at rest in
HORIZON = 0.1
# Process noise as torque noise on the link and motor accelerations (variances in the
# conventional coordinates (38)); measurement noise of the motor encoders.
Q_CONV = np.diag([1e-6] * N + [1.0] * N + [1e-6] * N + [100.0] * N)
R_MEAS = np.diag([1e-6] * N + [1e-4] * N)


def _new_from_conventional(robot):
    """The linear map T of (3), x_new = T x_conv."""
    Kd, Id, Zr = np.diag(robot.K), np.eye(N), np.zeros((N, N))
    return np.block([[Kd, Zr, -Kd, Zr], [Zr, Kd, Zr, -Kd], [Zr, Zr, Id, Zr], [Zr, Zr, Zr, Id]])


@pytest.fixture(scope="module")
def runs(robot):
    """Plant + EKF through control.interconnect, each variant from the same wrong estimate.

    The new-state filters get the noise covariances of the conventional one carried through
    T (Q_new = T Q T^T, P0_new = T P0 T^T): a linear change of coordinates maps the exact
    EKF onto itself, so the conventional and the exact new-state estimates must coincide.
    """
    G0 = robot.G(Q0)
    th0 = Q0 + G0 / robot.K  # static equilibrium: Z = K (q - theta) = -G(q)
    x_plant = np.concatenate([Q0, np.zeros(N), th0, np.zeros(N)])
    T = np.linspace(0.0, HORIZON, 201)
    # Known open-loop torque: gravity compensation at Q0 plus a small sinusoid.
    U = G0[:, None] + np.array([[2.0], [1.0]]) * np.sin(2 * np.pi * 1.5 * T)
    Tm = _new_from_conventional(robot)
    P_sys = plant(robot, x0=x_plant)
    out = {}
    for state, form in VARIANTS:
        xh0 = initial_estimate(robot, state, Q0 + [0.05, -0.05], [0.1, -0.1], th0, np.zeros(N))
        if state == "conventional":
            Q, P0, scale = Q_CONV, np.eye(M4), np.ones(M4)
        else:
            Q, P0, scale = Tm @ Q_CONV @ Tm.T, Tm @ Tm.T, np.r_[robot.K, robot.K, np.ones(2 * N)]
        est = ekf(robot, state, form, Q=Q, R=R_MEAS, P0=P0, xhat0=xh0)
        loop = ct.interconnect(
            [P_sys, est],
            connections=[[f"ekf.theta_m[{i}]", f"plant.theta[{i}]"] for i in range(N)]
            + [[f"ekf.dtheta_m[{i}]", f"plant.dtheta[{i}]"] for i in range(N)],
            inplist=[[f"plant.u[{i}]", f"ekf.u[{i}]"] for i in range(N)],
            inputs=[f"tau[{i}]" for i in range(N)],
            outlist=[f"plant.q[{i}]" for i in range(N)] + [f"plant.dq[{i}]" for i in range(N)]
            + [f"ekf.q_hat[{i}]" for i in range(N)] + [f"ekf.dq_hat[{i}]" for i in range(N)],
            check_unused=False,
        )
        # Absolute tolerances in each state's own units (Z = K (q - theta) is 1e4 times
        # an angle), so both coordinates ask the solver for the same accuracy.
        atol = 1e-9 * np.concatenate([np.ones(M4), scale,
                                      covariance_states(np.outer(scale, scale))])
        res = ct.input_output_response(
            loop, T, U, np.concatenate([P_sys.x0, est.x0]), return_x=True,
            solve_ivp_method="LSODA", solve_ivp_kwargs={"rtol": 1e-7, "atol": atol},
        )
        y = res.outputs
        out[state, form] = {
            "t": T,
            "e_q": np.linalg.norm(y[: N] - y[2 * N : 3 * N], axis=0),
            "e_dq": np.linalg.norm(y[N : 2 * N] - y[3 * N :], axis=0),
            "q_hat": y[2 * N : 3 * N],
            "dq_hat": y[3 * N :],
            "P": covariance_matrix(res.states[M4 + M4 :].T, M4),
        }
    return out


@pytest.mark.parametrize(("state", "form"), VARIANTS)
def test_converges_from_wrong_estimate(runs, state, form):
    r = runs[state, form]
    t, e_q, e_dq = r["t"], r["e_q"], r["e_dq"]
    assert_allclose(e_q[0], np.hypot(0.05, 0.05), rtol=1e-12)
    after = t >= 0.05
    # Measured: ||e_q|| <= 4.9e-6 rad and ||e_dq|| <= 1.6e-4 rad/s from t = 0.05 s on, and
    # 2.1e-6 rad / 5.1e-6 rad/s at t = 0.1 s, for all three filters.
    assert e_q[after].max() < 1e-5
    assert e_dq[after].max() < 5e-4
    assert e_q[-1] < 4e-6 and e_q[-1] < 1e-4 * e_q[0]
    assert e_dq[-1] < 2e-5 and e_dq[-1] < 1e-3 * e_dq[0]


@pytest.mark.parametrize(("state", "form"), VARIANTS)
def test_covariance_stays_spd(runs, state, form):
    # P is symmetric by construction (its upper triangle is the state); the
    # Riccati flow (43) must keep it positive definite along the run.
    P = runs[state, form]["P"]
    assert np.linalg.eigvalsh(P).min() > 0.0


def test_conventional_and_new_exact_coincide(runs):
    """Equivalent covariances: the two exact filters differ by integration error only."""
    a, b = runs["conventional", "exact"], runs["new", "exact"]
    # Measured 2.9e-10 rad and 1.4e-7 rad/s over the whole run.
    assert_allclose(b["q_hat"], a["q_hat"], rtol=0, atol=2e-9)
    assert_allclose(b["dq_hat"], a["dq_hat"], rtol=0, atol=1e-6)


def test_paper_jacobian_close_to_exact(runs):
    """(47) drops the q-dependence of M^-1, C, G; after convergence the estimates stay close."""
    a, b = runs["new", "exact"], runs["new", "paper"]
    after = a["t"] >= 0.05
    dq_diff = np.abs(b["q_hat"] - a["q_hat"])[:, after].max()
    ddq_diff = np.abs(b["dq_hat"] - a["dq_hat"])[:, after].max()
    # Measured 3.4e-7 rad and 9.1e-7 rad/s: far below either filter's error at t = 0.05 s.
    assert dq_diff < 1e-6
    assert ddq_diff < 3e-6
    # Neither form is uniformly better here: (47) ends 8 % below the exact form.
    assert b["e_q"][-1] < 1.2 * a["e_q"][-1]


# -- the covariance along a noisy closed loop, and its steady state ---------------------------


@pytest.fixture(scope="module")
def noisy_loop(robot):
    """SMC with the new-state EKF (its default covariances) on the 20 %-heavier plant, 0.3 s.

    Position noise of 1 mrad and velocity noise of 10 mrad/s on the
    measurements, a disturbance pulse at 0.1-0.2 s; the default (fused) path.
    """
    from fjctl.closedloop import closed_loop, simulate
    from fjctl.signals import disturbance_pulse, measurement_noise
    from fjctl.smc import smc_controller

    loop = closed_loop(
        robot, smc_controller(robot), plant=robot.perturbed(1.2, 1.2, 1.2),
        estimator=ekf(robot, state="new"),
        disturbance=disturbance_pulse(N, t_on=0.1, t_off=0.2),
        noise=measurement_noise(N, 1e-3, duration=0.3, seed=11, velocity_amplitude=1e-2),
    )
    resp = simulate(loop, 0.3)
    names = [s.name for s in loop.syslist]
    offset = loop.state_offset[names.index("ekf")]
    states = np.asarray(resp.states)
    return resp, states[offset : offset + M4], states[offset + M4 : offset + M4 + NP]


def test_covariance_stays_spd_along_a_noisy_closed_loop(robot, noisy_loop):
    resp, xhat, p_states = noisy_loop
    assert resp.time.size >= 300 and resp.time[-1] == pytest.approx(0.3)
    # the loop is not at rest: the estimate moves and the measurements are noisy
    assert np.abs(xhat[2 * N : 3 * N]).max() > 1e-2
    P = covariance_matrix(p_states.T, M4)  # (samples, 8, 8)
    # Only the upper triangle is a state, so P is symmetric by construction;
    # what the Riccati flow (43) must preserve is definiteness.  Z and dZ are
    # K times angles: P is compared in the units of angles, D^-1 P D^-1.
    scale = np.r_[robot.K, robot.K, np.ones(2 * N)]
    Ps = P / np.outer(scale, scale)
    eig = np.linalg.eigvalsh(Ps)
    # at every output sample: positive, and far above the round-off level of
    # the largest eigenvalue (measured smallest / largest: 5.6e-12)
    assert np.all(np.isfinite(eig))
    assert np.all(eig[:, 0] > 1e3 * np.finfo(float).eps * eig[:, -1])


def _rest_jacobian(robot, state):
    """F = df/dx of the filter's model at rest (x = 0, u = 0), by central differences."""
    dynamics = (robot.kernels().dynamics_conventional if state == "conventional"
                else robot.kernels().dynamics_new)
    args = (robot.parameters, robot.K, robot.J, robot.scale)
    scale = np.r_[robot.K, robot.K, np.ones(2 * N)] if state == "new" else np.ones(M4)
    F = np.empty((M4, M4))
    for i in range(M4):
        h = np.zeros(M4)
        h[i] = 1e-6 * scale[i]
        F[:, i] = (dynamics(h, np.zeros(N), *args) - dynamics(-h, np.zeros(N), *args)) / (2 * h[i])
    return F


@pytest.mark.parametrize("state", ["conventional", "new"])
def test_steady_covariance_at_rest_solves_the_riccati_equation(robot, state):
    """At rest the EKF's Jacobians are constant, and (43) is the Riccati ODE

    dP/dt = F P + P F^T + Q - P H^T R^-1 H P,

    whose limit is the stabilising solution of the continuous algebraic
    Riccati equation of (F^T, H^T, Q, R).  The filter block alone, fed the
    rest measurement and zero torque, stays at xhat = 0 (G(0) = 0), so its
    covariance follows exactly that ODE.
    """
    from scipy.integrate import solve_ivp
    from scipy.linalg import solve_continuous_are

    from fjctl.ekf import physical_covariances

    cov = physical_covariances(robot, state)
    est = ekf(robot, state, "exact", Q=cov["Q"], R=cov["R"], P0=cov["P0"])
    theta = est.block.pack(est.params)
    u = np.zeros(3 * N)
    H = np.zeros((2 * N, M4))
    H[:, 2 * N :] = np.eye(2 * N)
    F = _rest_jacobian(robot, state)
    X = solve_continuous_are(F.T, H.T, cov["Q"], cov["R"])
    # closed-loop filter dynamics F - X H^T R^-1 H decay at 10 /s (measured), so
    # 4 s take the initial P0 - X below e^-80 of itself
    rate = -np.linalg.eigvals(F - X @ H.T @ np.linalg.solve(cov["R"], H)).real.max()
    assert rate > 5.0
    sol = solve_ivp(lambda t, x: est.block.update(t, x, u, theta), (0.0, 4.0), est.x0,
                    method="BDF", rtol=1e-10, atol=1e-12)
    assert sol.success
    assert np.all(sol.y[:M4] == 0.0)  # the state stays frozen at rest
    P = covariance_matrix(sol.y[M4:, -1], M4)
    # measured 3e-14 (conventional) and 1e-11 (new state) relative
    assert np.linalg.norm(P - X) <= 1e-8 * np.linalg.norm(X)
    assert np.linalg.norm(P - cov["P0"]) > 1e-2 * np.linalg.norm(X)  # it did move
