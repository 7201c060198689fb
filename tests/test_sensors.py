"""Tests of the measurement models and the disturbance state of the EKFs (fjctl.sensors).

The measurement matrices against the SymPy derivation and central
differences of the measurements computed from the conventional state; the
model augmented with the disturbance torque against the plant's ``d_link``,
central differences and the SymPy derivation; the filters' kernels against
(42)-(44) and a textbook Kalman filter written out with the same ``H``; the
joint-torque sensor and the extra noise columns; the bad inputs.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
import scipy.linalg as sla
import sympy as sp
from numpy.testing import assert_allclose, assert_array_equal

import fjctl
from fjctl.digital.ekf import discrete_ekf, discrete_ekf_kernels
from fjctl.ekf import (
    DISTURBANCE_RATE_DENSITY,
    SENSOR_NOISE_AMPLITUDE,
    TORQUE_SENSOR_NOISE_AMPLITUDE,
    covariance_matrix,
    covariance_states,
    covariances,
    ekf,
    ekf_kernels,
    ekf_signal_labels,
)
from fjctl.plant import plant as make_plant
from fjctl.sensors import (
    SENSORS,
    augmented_model,
    joint_torque_sensor,
    measurement_matrix,
)
from fjctl.signals import measurement_noise
from fjctl.symbolic import BUILTIN_ARMS, flexible_joint_model

N = 2
STATES = ["conventional", "new"]
FORMS = [("conventional", "exact"), ("new", "exact"), ("new", "paper")]


@pytest.fixture(scope="module")
def robot():
    # distinct stiffnesses and motor inertias, so a swapped K_i or J_i shows
    return fjctl.models.paper_two_link(K=[1.0e4, 0.8e4], J=[0.1, 0.13])


def _random_conventional(robot, rng):
    """A conventional state (38) with deflections up to 1e-2 rad (Z up to ~100 N m)."""
    q = rng.uniform(-np.pi, np.pi, N)
    dq = rng.uniform(-2.0, 2.0, N)
    return np.concatenate([q, dq, q - rng.uniform(-1e-2, 1e-2, N),
                           dq - rng.uniform(-0.1, 0.1, N)])


def _measure(robot, x, sensors, state, disturbance):
    """The readings from the physics, independently of H: theta, dtheta, then
    tau_J = K (theta - q) or q, from the conventional state."""
    m4 = 4 * N
    xc = x[:m4] if state == "conventional" else robot.new_to_conventional(x[:m4])
    q, theta = xc[:N], xc[2 * N : 3 * N]
    y = [theta, xc[3 * N :]]
    if sensors == "motor+torque":
        y.append(robot.K * (theta - q))
    elif sensors == "motor+link":
        y.append(q)
    return np.concatenate(y)


def _central_difference(f, x, steps):
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.column_stack(cols)


def _steps(robot, state, disturbance):
    ones = np.ones(N)
    base = (np.concatenate([robot.K, robot.K, ones, ones]) if state == "new"
            else np.ones(4 * N))
    if disturbance:
        base = np.concatenate([base, 1e3 * ones])  # a torque: 1e-4 * 1e3 = 0.1 N m
    return 1e-4 * base


# -- the measurement models ----------------------------------------------------------


@functools.cache
def _model():
    return flexible_joint_model(BUILTIN_ARMS["paper_two_link"](), "diagonal")


@pytest.mark.parametrize("sensors", SENSORS)
@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("disturbance", [False, True])
def test_measurement_matrix_equals_the_sympy_derivation(robot, sensors, state, disturbance):
    model = _model()
    H_sym = model.measurement_jacobian(sensors, state, disturbance)
    H_num = sp.lambdify([list(model.k)], H_sym, modules="numpy")
    expected = np.array(H_num(robot.K), dtype=float)
    got = measurement_matrix(robot.K, sensors, state, disturbance)
    ny = 2 * N if sensors == "motor" else 3 * N
    assert got.shape == (ny, (5 if disturbance else 4) * N)
    assert_allclose(got, expected, rtol=1e-15, atol=0)
    if sensors == "motor":  # H of (41), the same in both states
        assert_array_equal(got[:, : 4 * N], np.hstack([np.zeros((2 * N, 2 * N)), np.eye(2 * N)]))


@pytest.mark.parametrize("sensors", SENSORS)
@pytest.mark.parametrize("state", STATES)
@pytest.mark.parametrize("disturbance", [False, True])
def test_measurement_matrix_against_central_differences(robot, sensors, state, disturbance):
    """H against central differences of the readings computed from the physics.

    The readings are linear in the state, so a central difference is exact up
    to round-off: ~eps |y| / h, with |y| <= ~1e2 N m and h = 1e-4 (x K in the
    new state), ~1e-10 relative.  A wrong or missing term is O(1) relative.
    """
    rng = np.random.default_rng(5)
    H = measurement_matrix(robot.K, sensors, state, disturbance)
    for _ in range(5):
        x = _random_conventional(robot, rng)
        if state == "new":
            x = robot.conventional_to_new(x)
        if disturbance:
            x = np.concatenate([x, rng.uniform(-15.0, 15.0, N)])
        y = _measure(robot, x, sensors, state, disturbance)
        assert_allclose(H @ x, y, rtol=1e-12, atol=1e-12 * np.abs(y).max())
        approx = _central_difference(
            lambda z: _measure(robot, z, sensors, state, disturbance), x,
            _steps(robot, state, disturbance))
        assert_allclose(approx, H, rtol=1e-8, atol=1e-8 * np.abs(H).max())


# -- the disturbance state -----------------------------------------------------------


def _augmented_state(robot, rng, state):
    x = _random_conventional(robot, rng)
    if state == "new":
        x = robot.conventional_to_new(x)
    return np.concatenate([x, rng.uniform(-15.0, 15.0, N)]), rng.uniform(-20.0, 20.0, N)


@pytest.mark.parametrize(("state", "form"), FORMS)
def test_augmented_dynamics_is_the_plant_with_its_link_disturbance(robot, state, form):
    """f of the augmented state is the plant (1)-(3) driven by d_link = d, and dd/dt = 0."""
    rk = robot.kernels()
    dynamics, _ = augmented_model(rk, state, form)
    pl = make_plant(robot)
    theta = pl.block.pack(pl.params)
    rng = np.random.default_rng(2)
    for _ in range(10):
        x, u = _augmented_state(robot, rng, state)
        d = x[4 * N :]
        f = dynamics(x, u, rk_p := theta[0], robot.K, robot.J, theta[3])
        del rk_p
        xc = x[: 4 * N] if state == "conventional" else robot.new_to_conventional(x[: 4 * N])
        dxc = pl.block.update(0.0, xc, np.concatenate([u, d, np.zeros(N)]), theta)
        expected = dxc if state == "conventional" else robot.conventional_to_new(dxc)
        assert_allclose(f[: 4 * N], expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())
        assert_array_equal(f[4 * N :], np.zeros(N))
        # d = 0: the model of (39)/(46)
        x0 = x.copy()
        x0[4 * N :] = 0.0
        assert_allclose(dynamics(x0, u, theta[0], robot.K, robot.J, theta[3])[: 4 * N],
                        robot.dynamics(x0[: 4 * N], u, state), rtol=1e-12,
                        atol=1e-12 * np.abs(expected).max())


@pytest.mark.parametrize("state", STATES)
def test_augmented_exact_jacobian_against_central_differences(robot, state):
    """The exact augmented Jacobian against central differences of the augmented model.

    The error budget of tests/test_robot.py (truncation ~h^2, round-off ~eps
    |f| / h with |f| to ~1e6 in the ddZ rows): worst column ~1e-7; bound 1e-6
    relative to each column's norm.  The d column alone has norm |M^-1| (x K
    in the new state), so a missing or mis-signed d column is O(1).
    """
    rk = robot.kernels()
    dynamics, jacobian = augmented_model(rk, state, "exact")
    p, scale = make_plant(robot).params["plant.p"], np.ones(3)
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(15):
        x, u = _augmented_state(robot, rng, state)
        F = jacobian(x, u, p, robot.K, robot.J, scale)
        approx = _central_difference(lambda z, u=u: dynamics(z, u, p, robot.K, robot.J, scale),
                                     x, _steps(robot, state, True))
        norms = np.linalg.norm(F, axis=0)
        nonzero = norms > 0  # the d columns of theta-rows etc. are zero
        err = np.linalg.norm(approx - F, axis=0)
        assert np.all(err[~nonzero] <= 1e-9)
        worst = max(worst, float(np.max(err[nonzero] / norms[nonzero])))
    assert worst <= 1e-6, worst


@functools.cache
def _symbolic_augmented():
    model = _model()
    conv = [list(model.x_conventional(True)), list(model.u), list(model.k), list(model.j)]
    new = [list(model.x_new(True)), list(model.u), list(model.k), list(model.j)]
    lam = functools.partial(sp.lambdify, modules="numpy")
    return {
        "conventional-exact": (lam(conv, model.f_conventional(True)),
                               lam(conv, model.jacobian_conventional(True))),
        "new-exact": (lam(new, model.f_new(True)), lam(new, model.jacobian_new_exact(True))),
        "new-paper": (lam(new, model.f_new(True)), lam(new, model.jacobian_new_paper(True))),
    }


@pytest.mark.parametrize(("state", "form"), FORMS)
def test_augmented_model_equals_the_sympy_derivation(robot, state, form):
    """Dynamics and Jacobians (exact; (47) with its d column) against SymPy's, 1e-9 relative."""
    f_sym, F_sym = _symbolic_augmented()[f"{state}-{form}"]
    rk = robot.kernels()
    dynamics, jacobian = augmented_model(rk, state, form)
    p, scale = make_plant(robot).params["plant.p"], np.ones(3)
    rng = np.random.default_rng(9)
    for _ in range(10):
        x, u = _augmented_state(robot, rng, state)
        f_ref = np.array(f_sym(x, u, robot.K, robot.J), dtype=float).ravel()
        F_ref = np.array(F_sym(x, u, robot.K, robot.J), dtype=float)
        f = dynamics(x, u, p, robot.K, robot.J, scale)
        assert_allclose(f, f_ref, rtol=1e-9, atol=1e-9 * np.abs(f_ref).max())
        F = jacobian(x, u, p, robot.K, robot.J, scale)
        assert_allclose(F, F_ref, rtol=1e-9, atol=1e-9 * np.abs(F_ref).max())
    if form == "paper":  # the d column of (47): K M^-1 in the ddZ rows
        x, u = _augmented_state(robot, rng, state)
        q = x[2 * N : 3 * N] + x[:N] / robot.K
        F = jacobian(x, u, p, robot.K, robot.J, scale)
        assert_allclose(F[N : 2 * N, 4 * N :], robot.K[:, None] * np.linalg.inv(robot.M(q)),
                        rtol=1e-12)


# -- the filters with the new models against their equations -------------------------


def _spd(rng, m, scale=1.0):
    A = rng.normal(size=(m, m))
    return scale * (A @ A.T / m + 0.5 * np.eye(m))


VARIANTS = [(s, d) for s in SENSORS for d in (False, True) if (s, d) != ("motor", False)]


@pytest.mark.parametrize(("sensors", "disturbance"), VARIANTS)
@pytest.mark.parametrize(("state", "form"), FORMS)
def test_continuous_update_matches_equations_42_44(robot, sensors, disturbance, state, form):
    """(42)-(44) written out with the H of the physics (central differences of the
    readings) and an explicit R^-1, the model by central differences' twin:
    the augmented model's own dynamics and Jacobian are tested above."""
    rng = np.random.default_rng(11)
    m = (5 if disturbance else 4) * N
    ny = 2 * N if sensors == "motor" else 3 * N
    Q, R, P = _spd(rng, m), _spd(rng, ny, 0.1), _spd(rng, m, 10.0)
    x, u = _augmented_state(robot, rng, state)
    x = x if disturbance else x[: 4 * N]
    y = _measure(robot, x, sensors, state, disturbance) + rng.normal(scale=0.01, size=ny)
    est = ekf(robot, state, form, Q=Q, R=R, sensors=sensors, disturbance=disturbance)
    theta = est.block.pack(est.params)
    form_used = "exact" if state == "conventional" else form
    update, output = ekf_kernels(robot.kernels(), state, form_used, sensors, disturbance)
    rhs = update(0.0, np.concatenate([x, covariance_states(P)]), np.concatenate([y, u]), theta)
    H = _central_difference(lambda z: _measure(robot, z, sensors, state, disturbance), x,
                            _steps(robot, state, disturbance))
    dynamics, jacobian = augmented_model(robot.kernels(), state, form_used)
    xa = x if disturbance else np.concatenate([x, np.zeros(N)])
    p, scale = theta[0], theta[3]
    f = dynamics(xa, u, p, robot.K, robot.J, scale)[:m]
    F = jacobian(xa, u, p, robot.K, robot.J, scale)[:m, :m]
    L = P @ H.T @ np.linalg.inv(R)  # (44)
    dx = f + L @ (y - H @ x)  # (42)
    dP = F @ P + P @ F.T + Q - L @ H @ P  # (43)
    assert_allclose(rhs[:m], dx, rtol=1e-7, atol=1e-7 * np.abs(dx).max())
    assert_allclose(covariance_matrix(rhs[m:], m), dP, rtol=1e-7, atol=1e-7 * np.abs(dP).max())
    out = output(0.0, np.concatenate([x, covariance_states(P)]), np.concatenate([y, u]), theta)
    assert est.output_labels == ekf_signal_labels(N, state, sensors, disturbance)["outputs"]
    xc = x[: 4 * N] if state == "conventional" else robot.new_to_conventional(x[: 4 * N])
    labels = est.output_labels
    assert_allclose(out[[labels.index(f"q_hat[{i}]") for i in range(N)]], xc[:N], rtol=1e-12)
    if disturbance:
        assert_array_equal(out[[labels.index(f"d_hat[{i}]") for i in range(N)]], x[4 * N :])


def test_motor_model_through_the_general_kernels_is_the_paper_filter(robot):
    """The general kernels with H of (41) and no d give the specialised filter's numbers."""
    from fjctl.ekf import _general_kernels

    rng = np.random.default_rng(3)
    for state, form in FORMS:
        est = ekf(robot, state, form, Q=_spd(rng, 4 * N), R=_spd(rng, 2 * N, 0.1))
        theta = est.block.pack(est.params)
        x = _random_conventional(robot, rng)
        x = x if state == "conventional" else robot.conventional_to_new(x)
        xs = np.concatenate([x, covariance_states(_spd(rng, 4 * N, 10.0))])
        u = rng.normal(size=3 * N)
        general = _general_kernels(robot.kernels(), state, est.block.kernel_key[3],
                                   "motor", False)
        for a, b in zip(general, (est.block.update, est.block.output), strict=True):
            ref = b(0.0, xs, u, theta)
            assert_allclose(a(0.0, xs, u, theta), ref, rtol=1e-12,
                            atol=1e-12 * np.abs(ref).max())


# -- the discrete filter against a textbook Kalman filter ----------------------------


@pytest.fixture(scope="module")
def linear():
    """A flexible-joint robot with constant M, C = 0 and linear G: a linear plant.

    The augmented model is then linear too: the column of d is M^-1.
    """
    q, dq = sp.symbols("q0:2"), sp.symbols("dq0:2")
    Msym = sp.Matrix([[2, sp.Rational(3, 10)], [sp.Rational(3, 10), 1]])
    rob = fjctl.models.custom_robot(Msym, sp.Matrix([3 * q[0], q[1]]), q, dq,
                                    K=[50.0, 80.0], J=[0.1, 0.2], name="linear_two_link")
    M, G0 = np.array([[2.0, 0.3], [0.3, 1.0]]), np.diag([3.0, 1.0])
    K, J = np.diag([50.0, 80.0]), np.diag([0.1, 0.2])
    Mi, Ji, eye, zero = np.linalg.inv(M), np.linalg.inv(J), np.eye(N), np.zeros((N, N))
    A = np.block([[zero, eye, zero, zero, zero],
                  [-Mi @ (G0 + K), zero, Mi @ K, zero, Mi],
                  [zero, zero, zero, eye, zero],
                  [Ji @ K, zero, -Ji @ K, zero, zero],
                  [zero, zero, zero, zero, zero]])
    B = np.vstack([zero, zero, zero, Ji, zero])
    T = np.eye(5 * N)
    T[:N, :N], T[:N, 2 * N : 3 * N] = K, -K
    T[N : 2 * N, N : 2 * N], T[N : 2 * N, 3 * N : 4 * N] = K, -K
    return rob, A, B, T


@pytest.mark.parametrize(("sensors", "disturbance"), VARIANTS)
@pytest.mark.parametrize("state", STATES)
def test_discrete_filter_equals_textbook_kalman_filter(linear, sensors, disturbance, state):
    """On a linear robot the discrete EKF with any sensors and the disturbance state is
    the Kalman filter of the ZOH model with the same H, to 1e-9."""
    rob, A, B, T = linear
    m = (5 if disturbance else 4) * N
    ny = 2 * N if sensors == "motor" else 3 * N
    if state == "new":
        A, B = T @ A @ np.linalg.inv(T), T @ B
    A, B = A[:m, :m], B[:m]
    Ts, steps = 0.01, 12
    aug = np.zeros((m + N, m + N))
    aug[:m, :m], aug[:m, m:] = A, B
    E = sla.expm(aug * Ts)
    Ad, Bd = E[:m, :m], E[:m, m:]
    H = measurement_matrix(rob.K, sensors, state, disturbance)
    rng = np.random.default_rng(8)
    Qd, Rd, P0 = _spd(rng, m, 1e-2), _spd(rng, ny, 1e-3), _spd(rng, m)
    x0 = rng.normal(size=m)
    Y, U = rng.normal(size=(steps, ny)), rng.normal(size=(steps, N))
    est = discrete_ekf(rob, state, "exact", dt=Ts, Q=Qd, R=Rd, P0=P0, xhat0=x0, rtol=1e-13,
                       atol=1e-13, sensors=sensors, disturbance=disturbance)
    theta = est.block.pack(est.params)
    x, P = x0.copy(), P0.copy()
    xs = est.x0
    for k in range(steps):
        assert_allclose(xs[:m], x, rtol=1e-9, atol=1e-9 * np.abs(x).max())
        assert_allclose(covariance_matrix(xs[m:], m), P, rtol=1e-9, atol=1e-9 * np.abs(P).max())
        S = H @ P @ H.T + Rd
        L = P @ H.T @ np.linalg.inv(S)
        x = x + L @ (Y[k] - H @ x)
        P = (np.eye(m) - L @ H) @ P
        u = np.concatenate([Y[k], U[k]])
        out = est.block.output(k * Ts, xs, u, theta)
        assert_allclose(out[:m] if state == "conventional" or not disturbance
                        else np.concatenate([out[: 4 * N], out[6 * N :]]), x,
                        rtol=1e-9, atol=1e-9 * np.abs(x).max())
        xs = est.block.update(k * Ts, xs, u, theta)
        x = Ad @ x + Bd @ U[k]
        P = Ad @ P @ Ad.T + Qd


def test_discrete_motor_model_through_the_general_kernels_is_the_paper_filter(robot):
    from fjctl.digital.ekf import _general_kernels

    rng = np.random.default_rng(4)
    Ts = 1e-3
    for state, form in FORMS:
        est = discrete_ekf(robot, state, form, dt=Ts, Q=_spd(rng, 4 * N, 1e-4),
                           R=_spd(rng, 2 * N, 1e-6), substeps=4)
        theta = est.block.pack(est.params)
        x = _random_conventional(robot, rng)
        x = x if state == "conventional" else robot.conventional_to_new(x)
        rows, cols = np.triu_indices(4 * N)
        xs = np.concatenate([x, _spd(rng, 4 * N, 1e-3)[rows, cols]])
        u = np.concatenate([x[2 * N :] + rng.normal(scale=1e-3, size=2 * N),
                            rng.normal(size=N)])
        general = _general_kernels(robot.kernels(), state, est.block.kernel_key[3],
                                   "motor", False)
        for a, b in zip(general, (est.block.update, est.block.output), strict=True):
            ref = b(0.0, xs, u, theta)
            assert_allclose(a(0.0, xs, u, theta), ref, rtol=1e-10,
                            atol=1e-10 * np.abs(ref).max())
    assert discrete_ekf_kernels  # the public kernels take the options too
    upd, _ = discrete_ekf_kernels(robot.kernels(), "new", "exact", "motor+link", True)
    assert callable(upd)


# -- signals, defaults, the sensor block ---------------------------------------------


def test_signals_and_default_covariances(robot):
    est = ekf(robot, "new", sensors="motor+torque", disturbance=True, name="obs")
    m, ny = 5 * N, 3 * N
    assert est.input_labels == (["theta_m[0]", "theta_m[1]", "dtheta_m[0]", "dtheta_m[1]",
                                 "tau_J_m[0]", "tau_J_m[1]", "u[0]", "u[1]"])
    assert est.output_labels[-2:] == ["d_hat[0]", "d_hat[1]"]
    assert est.nstates == m + m * (m + 1) // 2
    cov = covariances(robot, "new", sensors="motor+torque", disturbance=True)
    assert cov["Q"].shape == (m, m) and cov["R"].shape == (ny, ny)
    assert_allclose(est.params["obs.Q"], cov["Q"], rtol=1e-15)
    # R: the motor encoders' as before, then the torque readings' variance
    # (uniform, amplitude 0.1 N m), a density like the rest (times the period)
    base = covariances(robot, "new")
    assert_allclose(cov["R"][: 2 * N, : 2 * N], base["R"], rtol=1e-15)
    position_var = (SENSOR_NOISE_AMPLITUDE / np.sqrt(3.0)) ** 2
    assert_allclose(np.diag(cov["R"])[2 * N :] / cov["R"][0, 0],
                    TORQUE_SENSOR_NOISE_AMPLITUDE ** 2 / 3.0 / position_var, rtol=1e-12)
    # Q, P0: d a random walk of density DISTURBANCE_RATE_DENSITY, apart from x
    assert_allclose(cov["Q"][4 * N :, 4 * N :], DISTURBANCE_RATE_DENSITY * np.eye(N),
                    rtol=1e-15)
    assert_array_equal(cov["Q"][: 4 * N, 4 * N :], np.zeros((4 * N, N)))
    assert np.all(np.linalg.eigvalsh(cov["Q"]) > 0) and np.all(np.linalg.eigvalsh(cov["P0"]) > 0)
    link = ekf(robot, "conventional", sensors="motor+link", dt=1e-3)
    assert link.input_labels[4:6] == ["q_m[0]", "q_m[1]"]
    assert link.params["ekf.R"].shape == (ny, ny)
    assert link.block.direct_inputs == link.input_labels[:ny]


def test_joint_torque_sensor_reads_through_the_true_stiffness():
    robot = fjctl.models.paper_two_link()
    stiff = robot.with_joints(K=1.3 * robot.K)
    sensor = joint_torque_sensor(stiff)
    theta = sensor.block.pack(sensor.params)
    q, th = np.array([0.3, -0.2]), np.array([0.301, -0.2005])
    got = sensor.block.output(0.0, np.zeros(0), np.concatenate([q, th]), theta)
    assert_allclose(got, 1.3 * robot.K * (th - q), rtol=1e-14)
    assert sensor.input_labels == ["q[0]", "q[1]", "theta[0]", "theta[1]"]
    assert sensor.output_labels == ["tau_J[0]", "tau_J[1]"]


def test_extra_noise_columns_leave_the_motor_noise_unchanged():
    base = measurement_noise(N, 1e-3, duration=0.1, seed=4)
    more = measurement_noise(N, 1e-3, duration=0.1, seed=4, link_amplitude=2e-3,
                             torque_amplitude=0.1)
    assert more.output_labels == (base.output_labels + ["n_q[0]", "n_q[1]", "n_tau_J[0]",
                                                        "n_tau_J[1]"])
    s0, s1 = base.params["noise.samples"], more.params["noise.samples"]
    assert_array_equal(s1[:, : 2 * N], s0)
    assert np.abs(s1[:, 2 * N : 3 * N]).max() <= 2e-3
    assert np.abs(s1[:, 3 * N :]).max() <= 0.1
    assert np.abs(s1[:, 3 * N :]).max() > 0.09  # drawn, not zero (U(-0.1, 0.1), ~100 samples)


# -- bad input -----------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"sensors": "torque"}, r"sensors must be one of \['motor', 'motor\+torque', 'motor\+link'\]"),
    ({"sensors": None}, "sensors must be one of"),
    ({"disturbance": "yes"}, "disturbance must be True or False"),
    ({"disturbance": 1}, "disturbance must be True or False"),
    ({"sensors": "motor+torque", "R": np.eye(4)}, r"R must .*\(6, 6\)"),
    ({"disturbance": True, "Q": np.eye(8)}, r"Q must .*\(10, 10\)"),
    ({"disturbance": True, "xhat0": np.zeros(8)}, r"xhat0 must be finite with shape \(10,\)"),
])
@pytest.mark.parametrize("dt", [0.0, 1e-3])
def test_bad_options_are_named(robot, kwargs, match, dt):
    with pytest.raises(ValueError, match=match):
        ekf(robot, "new", dt=dt, **kwargs)


def test_bad_measurement_matrix_and_covariance_arguments(robot):
    with pytest.raises(ValueError, match="sensors must be one of"):
        measurement_matrix(robot.K, "link")
    with pytest.raises(ValueError, match="state must be 'conventional' or 'new'"):
        measurement_matrix(robot.K, "motor", "links")
    with pytest.raises(ValueError, match="torque_sensor"):
        covariances(robot, sensors="motor+torque", torque_sensor=-1.0)
    with pytest.raises(ValueError, match="disturbance_rate"):
        covariances(robot, disturbance=True, disturbance_rate=0.0)
    with pytest.raises(ValueError, match="link_amplitude"):
        measurement_noise(N, 1e-3, duration=0.1, link_amplitude=-1.0)
    with pytest.raises(ValueError, match="torque_amplitude"):
        measurement_noise(N, 1e-3, duration=0.1, torque_amplitude=float("nan"))
    with pytest.raises(TypeError, match="robot must be a FlexibleJointRobot"):
        joint_torque_sensor("paper")


def test_a_torque_sensing_filter_needs_the_true_stiffness(robot):
    """closed_loop refuses a torque-sensing estimator on a plant that gives neither
    tau_J nor the robot its sensor would be built from."""
    import control as ct

    def upd(t, x, u, params):
        return np.zeros(4 * N)

    foreign = ct.nlsys(upd, lambda t, x, u, params: x, inputs=[f"u[{i}]" for i in range(N)],
                       outputs=[f"{b}[{i}]" for b in ("q", "dq", "theta", "dtheta")
                                for i in range(N)], states=4 * N, name="plant")
    est = ekf(robot, "new", sensors="motor+torque")
    with pytest.raises(ValueError, match=r"measures the joint torques \(tau_J_m\)"):
        fjctl.closed_loop(robot, plant=foreign, estimator=est)


# -- the disturbance feed-forward ----------------------------------------------------


def _controller_inputs(robot, rng, d_hat=None):
    n = robot.n
    x = _random_conventional(robot, rng)
    qd = x[:n] + rng.uniform(-0.05, 0.05, n)
    u = np.concatenate([qd, rng.uniform(-1, 1, n), rng.uniform(-5, 5, n), x])
    return u if d_hat is None else np.concatenate([u, d_hat])


@pytest.mark.parametrize("deta", ["dZ", "filtered"])
def test_feedforward_cancels_the_estimate_and_moves_the_slow_manifold(robot, deta):
    """u_s = u_s(22) - d_hat, eta = Z - h_s - d_hat: the outputs of the paper's law
    shifted exactly by d_hat, and equal to them at d_hat = 0."""
    from fjctl.smc import smc_controller

    plain = smc_controller(robot, deta=deta)
    ff = smc_controller(robot, deta=deta, disturbance_feedforward=True)
    assert ff.input_labels == plain.input_labels + ["d_hat[0]", "d_hat[1]"]
    theta = plain.block.pack(plain.params)
    assert_array_equal(ff.block.pack(ff.params)[0], theta[0])
    rng = np.random.default_rng(6)
    labels = plain.output_labels
    pick = {b: [labels.index(f"{b}[{i}]") for i in range(N)] for b in ("u", "u_s", "u_f", "eta")}
    for _ in range(5):
        x = plain.x0 + rng.normal(scale=0.1, size=plain.nstates)
        u = _controller_inputs(robot, rng)
        d = rng.uniform(-15.0, 15.0, N)
        y0 = plain.block.output(0.0, x, u, theta)
        assert_array_equal(ff.block.output(0.0, x, np.concatenate([u, np.zeros(N)]), theta), y0)
        y = ff.block.output(0.0, x, np.concatenate([u, d]), theta)
        assert_allclose(y[pick["u_s"]], y0[pick["u_s"]] - d, rtol=1e-14, atol=1e-12)
        assert_allclose(y[pick["eta"]], y0[pick["eta"]] - d, rtol=1e-14, atol=1e-12)
        assert_allclose(y[pick["u"]], y[pick["u_s"]] + y[pick["u_f"]], rtol=1e-14, atol=1e-12)
        if deta == "filtered":  # the filter follows the moved h_s: rate (h_s + d - w) / tau_f
            dx0 = plain.block.update(0.0, x, u, theta)
            dx = ff.block.update(0.0, x, np.concatenate([u, d]), theta)
            tau = plain.params["smc.tau_f"]
            assert_allclose(dx[-N:], dx0[-N:] + d / tau, rtol=1e-12, atol=1e-9)


def test_feedforward_manifold_solves_the_slow_subsystem_under_a_link_torque(robot):
    """h_s(u_s(22)) + d is the Z of the slow manifold of (1)-(2) with M ddq + C dq + G +
    Z = d and the torque u_s(22) - d: ddq = ddtheta, solved here with numpy."""
    rk = robot.kernels()
    rng = np.random.default_rng(12)
    p, scale = make_plant(robot).params["plant.p"], np.ones(3)
    for _ in range(5):
        q, dq = rng.uniform(-np.pi, np.pi, N), rng.uniform(-2.0, 2.0, N)
        u_s, d = rng.uniform(-50.0, 50.0, N), rng.uniform(-15.0, 15.0, N)
        M, b = robot.M(q), robot.C(q, dq) @ dq + robot.G(q)
        Minv, Jinv = np.linalg.inv(M), np.diag(1.0 / robot.J)
        # M^-1 (d - b - Z) = J^-1 (u_s - d + Z)
        Z = np.linalg.solve(Minv + Jinv, Minv @ (d - b) - Jinv @ (u_s - d))
        got = rk.slow_manifold(q, dq, u_s, p, robot.J, scale) + d
        assert_allclose(got, Z, rtol=1e-10, atol=1e-10 * np.abs(Z).max())


def test_feedforward_without_a_disturbance_estimate_is_refused(robot):
    from fjctl.smc import smc_controller

    ff = smc_controller(robot, disturbance_feedforward=True)
    with pytest.raises(ValueError, match=r"disturbance feed-forward \(input d_hat\).*no "
                                         "estimator"):
        fjctl.closed_loop(robot, ff)
    with pytest.raises(ValueError, match=r"needs an estimator with the disturbance state"):
        fjctl.closed_loop(robot, ff, estimator=ekf(robot, "new"))
    with pytest.raises(TypeError, match="disturbance_feedforward"):
        smc_controller(robot, disturbance_feedforward="yes")


# -- the link-angle bias under a stiffness error, closed loop ------------------------

#: Sampling period and window of the closed-loop runs (s).
TS = 1e-4
HORIZON, SETTLE = 3.0, 1.0


@functools.cache
def _bias_run(sensors, disturbance, feedforward=False):
    """The sampled SMC+RBF+EKF loop, the paper's 1.2x plant with K_hat = 1.3 K (the
    filter's stiffness 30 % off), noise on every sensor, seeded: per joint the mean
    of |q_hat - q| and of the term a torque reading leaves, |tau_J| |1/K_hat - 1/K|,
    over [SETTLE, HORIZON]."""
    robot = fjctl.models.paper_two_link()
    plant = robot.perturbed(1.2, 1.2, 1.2).with_joints(K=robot.K / 1.3)
    noise = measurement_noise(robot.n, 1e-3, duration=HORIZON + 1e-3, rate=1.0 / TS, seed=0,
                              link_amplitude=1e-3,
                              torque_amplitude=TORQUE_SENSOR_NOISE_AMPLITUDE, dt=TS)
    from fjctl.smc import smc_controller

    loop = fjctl.closed_loop(
        robot, smc_controller(robot, dt=TS, disturbance_feedforward=feedforward), plant=plant,
        estimator=ekf(robot, "new", dt=TS, sensors=sensors, disturbance=disturbance),
        noise=noise, dt=TS)
    resp = fjctl.simulate(loop, HORIZON)
    labels = list(resp.output_labels)
    keep = np.asarray(resp.time) >= SETTLE

    def sig(base):
        return np.asarray(resp.outputs)[[labels.index(f"{base}[{i}]") for i in range(N)]][
            :, keep]

    err = np.mean(np.abs(sig("q_hat") - sig("q")), axis=1)
    tau_j = plant.K[:, None] * (sig("theta") - sig("q"))
    share = np.mean(np.abs(tau_j), axis=1) * np.abs(1.0 / robot.K - 1.0 / plant.K)
    # the filter's covariance stays symmetric positive definite along the run
    m = (5 if disturbance else 4) * N
    start = list(resp.state_labels).index("ekf_P[0,0]")
    for k in np.linspace(0, resp.time.size - 1, 7).astype(int):
        P = covariance_matrix(resp.states[start : start + m * (m + 1) // 2, k], m)
        assert np.linalg.eigvalsh(P).min() > 0, (sensors, disturbance, resp.time[k])
    return err, share


def test_motor_encoders_leave_the_link_angle_bias_of_a_stiffness_error():
    # q_hat = theta + Z_hat / K_hat: 7-13 mrad on joint 1 (measured 8.7)
    err, share = _bias_run("motor", False)
    assert 7e-3 <= err[0] <= 13e-3, err
    assert err[0] > share[0]  # more than the share a torque reading leaves


def test_a_torque_sensor_leaves_exactly_the_share_of_its_reading():
    """With the torque measured, the error left is |tau_J| |1/K_hat - 1/K| (Z is read,
    K_hat is not corrected): within 10 % + 0.2 mrad (the link-encoder-grade noise of
    the rest, measured 0.1-0.3 mrad with link encoders) on each joint; the
    disturbance state does not remove it (a torque on the link does not change
    q = theta + Z/K), with or without the feed-forward."""
    motor, _ = _bias_run("motor", False)
    for disturbance, feedforward in ((False, False), (True, False), (True, True)):
        err, share = _bias_run("motor+torque", disturbance, feedforward)
        assert np.all(np.abs(err - share) <= 0.1 * share + 2e-4), (disturbance, err, share)
        assert err[0] < 0.8 * motor[0]


def test_link_encoders_remove_the_bias():
    # q is measured: the error is the encoders' own, below 0.5 mrad (measured
    # 0.11-0.22), a tenth of the motor-only filter's at most
    motor, _ = _bias_run("motor", False)
    for disturbance in (False, True):
        err, share = _bias_run("motor+link", disturbance)
        assert np.all(err <= 5e-4), err
        assert np.all(err < share)
        assert err[0] <= 0.1 * motor[0]


@functools.cache
def _pulse_run(sensors, feedforward):
    """The sampled loop on the 1.2x plant (nominal K) with the Section 7 pulse
    (15 N m on the links, 5 N m on the motors, 5.5-6.5 s) and noise: the tracking
    RMS of q_d - q over [5.5, 7] s and the step of d_hat into the pulse."""
    from fjctl.signals import disturbance_pulse
    from fjctl.smc import smc_controller

    robot = fjctl.models.paper_two_link()
    noise = measurement_noise(robot.n, 1e-3, duration=7.001, rate=1.0 / TS, seed=0,
                              link_amplitude=1e-3,
                              torque_amplitude=TORQUE_SENSOR_NOISE_AMPLITUDE, dt=TS)
    loop = fjctl.closed_loop(
        robot, smc_controller(robot, dt=TS, disturbance_feedforward=feedforward),
        plant=robot.perturbed(1.2, 1.2, 1.2),
        estimator=ekf(robot, "new", dt=TS, sensors=sensors, disturbance=True), noise=noise,
        disturbance=disturbance_pulse(robot.n, dt=TS), dt=TS)
    resp = fjctl.simulate(loop, 7.0)
    labels, t = list(resp.output_labels), np.asarray(resp.time)

    def sig(base):
        return np.asarray(resp.outputs)[[labels.index(f"{base}[{i}]") for i in range(N)]]

    window = t >= 5.5
    rms = float(np.sqrt(np.mean((sig("qd") - sig("q"))[:, window] ** 2)))
    d_hat = sig("d_hat")
    step = d_hat[:, (t >= 6.0) & (t < 6.5)].mean(axis=1) - d_hat[:, (t >= 5.0) & (t < 5.5)].mean(
        axis=1)
    return rms, step


@pytest.mark.parametrize("sensors", ["motor+link", "motor+torque"])
def test_the_feedforward_of_the_estimated_disturbance_against_the_paper_law(sensors):
    """Over the disturbance pulse the feed-forward of d_hat tracks better than the
    paper's law with the same filter (measured: 16 % lower RMS with either sensor);
    the disturbance state sees the pulse, a step of the order of the 15 N m link
    torque on each joint (measured 8.9 and 13.6 N m: the motor pulse and the 1.2x
    model error share the estimate), the same with and without the feed-forward."""
    plain, step = _pulse_run(sensors, False)
    ff, step_ff = _pulse_run(sensors, True)
    assert ff < 0.95 * plain, (ff, plain)
    assert np.all((step > 5.0) & (step < 20.0)), step
    assert_allclose(step_ff, step, rtol=0.02)


# -- springs stiffer than the filter's -----------------------------------------------------


@pytest.mark.parametrize(("plant_k", "filter_k", "diverges"), [
    (1.3, 1.0, True),    # a spring stiffer than the filter's: the loop diverges
    (0.7, 1.0, False),   # softer: it tracks
    (1.3, 1.3, False),   # the filter at the stiff end of the band: it tracks
    (0.7, 1.3, False),   # ... on the softest plant of the band too
])
def test_a_torque_sensing_filter_must_not_be_softer_than_the_plant(plant_k, filter_k, diverges):
    """docs/sensors.rst, "Springs stiffer than the filter's": the sampled Section 7
    loop with joint-torque sensors, through the scenario's ekf_stiffness."""
    from fjctl.scenario import TrackingScenario

    scenario = TrackingScenario(controller="smc_rbf_ekf", Ts=1e-4, horizon=0.6,
                                scale_M=1.2, scale_C=1.2, scale_G=1.2, scale_K=plant_k,
                                ekf_covariances="physical", ekf_sensors="motor+torque",
                                ekf_stiffness=filter_k, t_on=0.5, disturbance_duration=0.05)
    loop, x0, _ = scenario.build()
    filter_K = np.asarray(loop.params["ekf.K"], float)
    np.testing.assert_allclose(filter_K, filter_k * robot_K(), rtol=1e-15)
    if diverges:
        with pytest.raises(fjctl.SimulationError) as err:
            fjctl.simulate(loop, 0.6, x0)
        assert err.value.t < 0.05  # within tens of milliseconds
        return
    resp = fjctl.simulate(loop, 0.6, x0)
    labels = list(loop.state_labels)
    q = resp.states[[labels.index(f"plant_q[{i}]") for i in range(N)]]
    qd, _, _ = scenario.trajectory().evaluate_many(resp.time)
    error = np.abs(qd - q)[:, resp.time >= 0.2]
    # tracking, within the bias of the band (the softest plant's transient peaks
    # near 70 mrad), far inside the 0.1 rad RMS and 0.5 rad peak of lost tracking
    assert np.sqrt(np.mean(error**2, axis=1)).max() < 0.05 and error.max() < 0.1


def robot_K():
    return np.asarray(fjctl.models.paper_two_link().K, float)
