"""Tests of the discrete EKFs (fjctl.digital.ekf) and expm (fjctl.digital.expm)."""

from __future__ import annotations

import pickle

import control as ct
import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import solve_ivp

import fjctl
from fjctl.digital.ekf import (
    DISCRETE_EKF_CONTRACT,
    continuous_covariances,
    discrete_covariances,
    discrete_ekf,
)
from fjctl.digital.expm import PADE_THETA, expm_numpy, pade_choice
from fjctl.ekf import covariance_matrix, covariance_states, ekf, ekf_signal_labels

N = 2
M4 = 4 * N
NY = 2 * N
VARIANTS = [("conventional", "exact"), ("new", "exact"), ("new", "paper")]


@pytest.fixture(scope="module")
def robot():
    return fjctl.models.paper_two_link()


def _spd(rng, m, scale=1.0):
    A = rng.normal(size=(m, m))
    return scale * (A @ A.T / m + 0.5 * np.eye(m))


def _rel(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


# -- the matrix exponential -------------------------------------------------------------

NORMS = [1e-3, 0.1, 0.5, 1.5, 4.0, 20.0, 100.0]


def _expm_40_digits(A):
    mp = pytest.importorskip("mpmath")
    with mp.workdps(40):
        return np.array(mp.expm(mp.matrix(A.tolist())).tolist(), dtype=float)


def test_expm_against_scipy():
    rng = np.random.default_rng(20261217)
    degrees = set()
    for norm in NORMS:
        for m in (2, 5, 8):
            A = rng.normal(size=(m, m))
            A *= norm / np.abs(A).sum(axis=0).max()
            degrees.add(pade_choice(A)[0])
            E = expm_numpy(A)
            # Against exp computed in 40 digits, and against SciPy's
            # implementation of the same algorithm (whose own error reaches
            # 2e-12 on one of these matrices).
            assert _rel(E, _expm_40_digits(A)) < 1e-13, (norm, m)
            assert _rel(E, sla.expm(A)) < 1e-11, (norm, m)
    # The norms cover every Pade degree, and scaling.
    assert degrees == {3, 5, 7, 9, 13}


def test_pade_choice_of_a_normal_matrix():
    # For a I, d_p = a for every p: the degree switches at Higham's theta_m
    # (ell(a I, m) is zero a little below theta_m), and the scaled norm of
    # degree 13 is the fewest squarings under theta_13.
    for theta, deg in zip(PADE_THETA[:4], (3, 5, 7, 9), strict=True):
        assert pade_choice(0.99 * theta * np.eye(3)) == (deg, 0)
        assert pade_choice(1.01 * theta * np.eye(3))[0] > deg
    for a in (5.0, 20.0, 1e4):
        m, s = pade_choice(a * np.eye(3))
        assert m == 13 and a / 2.0**s <= PADE_THETA[4] < a / 2.0 ** (s - 1)


def test_pade_choice_of_the_filter_jacobian(robot):
    # F Ts of the new-state filter at 0.1 ms has ||F Ts||_1 of order 10 but a
    # spectral radius omega Ts of a few hundredths: the norms of its powers
    # choose a low degree and no squaring (the 2005 choice, from ||F Ts||_1
    # alone, took degree 13 and two squarings).
    x = robot.conventional_to_new(np.r_[0.3, 0.2, 0.0, 0.0, 0.3, 0.2, 0.0, 0.0])
    A = robot.jacobian(x, np.zeros(N), state="new", form="exact") * 1e-4
    assert np.abs(A).sum(axis=0).max() > 10.0
    assert max(abs(np.linalg.eigvals(A))) < 0.05
    m, s = pade_choice(A)
    assert m <= 7 and s == 0
    assert _rel(expm_numpy(A), _expm_40_digits(A)) < 1e-14


@pytest.mark.parametrize("a", [1e-3, 1.0, 50.0])
def test_expm_nilpotent(a):
    # exp(a N) of the 4x4 shift N is the truncated series I + aN + (aN)^2/2 + (aN)^3/6.
    Nm = a * np.eye(4, k=1)
    exact = np.eye(4) + Nm + Nm @ Nm / 2 + Nm @ Nm @ Nm / 6
    assert_allclose(expm_numpy(Nm), exact, rtol=1e-13, atol=1e-15)


@pytest.mark.parametrize("w", [1e-2, 1.0, 30.0])
def test_expm_rotation_generators(w):
    c, s = np.cos(w), np.sin(w)
    R2 = np.array([[c, -s], [s, c]])
    assert_allclose(expm_numpy(np.array([[0.0, -w], [w, 0.0]])), R2, rtol=0, atol=1e-13)
    # Rodrigues' formula for a rotation by w about a unit axis k.
    k = np.array([1.0, 2.0, -2.0]) / 3.0
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    R3 = np.eye(3) + s * Kx + (1 - c) * Kx @ Kx
    assert_allclose(expm_numpy(w * Kx), R3, rtol=0, atol=1e-13)


@pytest.mark.parametrize(("state", "form"), VARIANTS)
@pytest.mark.parametrize("Ts", [1e-4, 1e-3])
def test_expm_of_the_filter_jacobian(robot, state, form, Ts):
    # The matrices the filter exponentiates: F Ts of (40), the exact
    # new-state Jacobian and (47), stiff (entries of order K/J).
    rng = np.random.default_rng(3)
    x = np.concatenate([rng.uniform(-1, 1, N), rng.uniform(-2, 2, N),
                        rng.uniform(-1, 1, N), rng.uniform(-2, 2, N)])
    x[2 * N : 3 * N] = x[:N] + rng.uniform(-0.01, 0.01, N)
    if state == "new":
        x = robot.conventional_to_new(x)
    F = robot.jacobian(x, rng.normal(size=N), state=state, form=form) * Ts
    assert np.abs(F).sum(axis=0).max() > 5.0  # scaling and squaring is exercised
    E = _expm_40_digits(F)
    assert _rel(expm_numpy(F), E) < 1e-13
    assert _rel(expm_numpy(F), sla.expm(F)) < 1e-12


# -- a linear model against a textbook Kalman filter ------------------------------------


@pytest.fixture(scope="module")
def linear():
    """A flexible-joint robot with constant M, C = 0 and linear G: a linear plant."""
    sp = pytest.importorskip("sympy")
    q, dq = sp.symbols("q0:2"), sp.symbols("dq0:2")
    Msym = sp.Matrix([[2, sp.Rational(3, 10)], [sp.Rational(3, 10), 1]])
    rob = fjctl.models.custom_robot(Msym, sp.Matrix([3 * q[0], q[1]]), q, dq,
                                    K=[50.0, 80.0], J=[0.1, 0.2], name="linear_two_link")
    # The same model written out: M ddq + G0 q + K (q - theta) = 0 (1),
    # J ddtheta - K (q - theta) = u (2), in the conventional state (38).
    M, G0 = np.array([[2.0, 0.3], [0.3, 1.0]]), np.diag([3.0, 1.0])
    K, J = np.diag([50.0, 80.0]), np.diag([0.1, 0.2])
    Mi, Ji, eye, zero = np.linalg.inv(M), np.linalg.inv(J), np.eye(N), np.zeros((N, N))
    A = np.block([[zero, eye, zero, zero], [-Mi @ (G0 + K), zero, Mi @ K, zero],
                  [zero, zero, zero, eye], [Ji @ K, zero, -Ji @ K, zero]])
    B = np.vstack([zero, zero, zero, Ji])
    return rob, A, B, _new_state_map(K)


def _new_state_map(K):
    """``T`` of (3): the new state ``[Z, dZ, theta, dtheta] = T [q, dq, theta, dtheta]``."""
    eye, zero = np.eye(N), np.zeros((N, N))
    return np.block([[K, zero, -K, zero], [zero, K, zero, -K],
                     [zero, zero, eye, zero], [zero, zero, zero, eye]])


def _textbook_kf(Ad, Bd, H, Qd, Rd, x0, P0, Y, U):
    """Posterior estimates of the standard Kalman filter (short form P+ = (I - L H) P)."""
    x, P, posts, priors = x0.copy(), P0.copy(), [], []
    for y, u in zip(Y, U, strict=True):
        priors.append((x.copy(), P.copy()))
        S = H @ P @ H.T + Rd
        L = P @ H.T @ np.linalg.inv(S)
        x = x + L @ (y - H @ x)
        P = (np.eye(len(x)) - L @ H) @ P
        posts.append(x.copy())
        x = Ad @ x + Bd @ u
        P = Ad @ P @ Ad.T + Qd
    return np.array(posts), priors


@pytest.mark.parametrize("state", ["conventional", "new"])
def test_linear_model_equals_textbook_kalman_filter(linear, state):
    rob, A, B, T = linear
    Ts, steps = 0.01, 12
    if state == "new":
        A, B = T @ A @ np.linalg.inv(T), T @ B
    # Zero-order hold of (A, B) through the augmented exponential.
    aug = np.zeros((M4 + N, M4 + N))
    aug[:M4, :M4], aug[:M4, M4:] = A, B
    E = sla.expm(aug * Ts)
    Ad, Bd = E[:M4, :M4], E[:M4, M4:]
    H = np.hstack([np.zeros((NY, NY)), np.eye(NY)])
    rng = np.random.default_rng(8)
    Qd, Rd, P0 = _spd(rng, M4, 1e-2), _spd(rng, NY, 1e-3), _spd(rng, M4)
    x0 = rng.normal(size=M4)
    Y, U = rng.normal(size=(steps, NY)), rng.normal(size=(steps, N))
    est = discrete_ekf(rob, state, "exact", dt=Ts, Q=Qd, R=Rd, P0=P0, xhat0=x0,
                       rtol=1e-13, atol=1e-13)
    theta = est.block.pack(est.params)
    posts, priors = _textbook_kf(Ad, Bd, H, Qd, Rd, x0, P0, Y, U)
    x = est.x0
    for k in range(steps):
        xm, Pm = priors[k]
        assert_allclose(x[:M4], xm, rtol=1e-10, atol=1e-10 * np.abs(xm).max())
        assert_allclose(covariance_matrix(x[M4:], M4), Pm, rtol=1e-10,
                        atol=1e-10 * np.abs(Pm).max())
        u = np.concatenate([Y[k], U[k]])
        out = est.block.output(k * Ts, x, u, theta)
        assert_allclose(out[:M4], posts[k], rtol=1e-10, atol=1e-10 * np.abs(posts[k]).max())
        x = est.block.update(k * Ts, x, u, theta)


def test_fixed_step_prediction_is_fourth_order(linear):
    """substeps = N: N RK4 steps per period, error O((Ts / N)^4) against the exact ZOH step."""
    rob, A, B, _ = linear
    Ts = 0.05
    aug = np.zeros((M4 + N, M4 + N))
    aug[:M4, :M4], aug[:M4, M4:] = A, B
    E = sla.expm(aug * Ts)
    rng = np.random.default_rng(17)
    x0, u = rng.normal(size=M4), np.concatenate([rng.normal(size=NY), [1.5, -0.5]])
    errors = []
    for nsub in (1, 2, 4):
        est = discrete_ekf(rob, "conventional", dt=Ts, xhat0=x0, substeps=nsub)
        theta = est.block.pack(est.params)
        post = est.block.output(0.0, est.x0, u, theta)
        prior = est.block.update(0.0, est.x0, u, theta)[:M4]
        exact = E[:M4, :M4] @ post + E[:M4, M4:] @ u[NY:]
        errors.append(_rel(prior, exact))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all(orders > 3.7) and np.all(orders < 4.4), (errors, orders)


# -- the continuous limit ----------------------------------------------------------------

TORQUE = np.array([3.0, 1.0])


@pytest.fixture(scope="module")
def recording(robot):
    """A plant trajectory (dense output) from a start away from rest, torque held."""
    x0 = np.array([0.3, -0.2, 0.5, 0.0, 0.3, -0.2, 0.5, 0.0])
    sol = solve_ivp(lambda t, x: robot.dynamics(x, TORQUE), (0.0, 0.05), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    assert sol.success
    return sol


def _continuous_filter(robot, state, Q, R, P0, xh0, y_of_t, T_end):
    est = ekf(robot, state, "exact", Q=Q, R=R, P0=P0, xhat0=xh0)
    theta = est.block.pack(est.params)

    def rhs(t, z):
        return est.block.update(t, z, np.concatenate([y_of_t(t), TORQUE]), theta)

    sol = solve_ivp(rhs, (0.0, T_end), est.x0, method="DOP853", rtol=1e-11, atol=1e-11)
    assert sol.success
    return sol.y[:, -1]


def _discrete_filter(robot, state, Q, R, P0, xh0, y_of_t, T_end, Ts):
    Qd, Rd = discrete_covariances(Q, R, Ts)
    est = discrete_ekf(robot, state, "exact", dt=Ts, Q=Qd, R=Rd, P0=P0, xhat0=xh0,
                       rtol=1e-11, atol=1e-11)
    theta = est.block.pack(est.params)
    x = est.x0
    steps = int(round(T_end / Ts))
    for k in range(steps):
        x = est.block.update(k * Ts, x, np.concatenate([y_of_t(k * Ts), TORQUE]), theta)
    return x  # the prior at T_end


@pytest.mark.parametrize("state", ["conventional", "new"])
def test_discrete_filter_tends_to_continuous_filter(state):
    """With Q_d = Q Ts and R_d = R / Ts the error to the continuous filter is O(Ts).

    A softer joint (K = 200 N m/rad) than the paper's puts Ts = 1 ms to
    0.25 ms in the asymptotic range; with K = 1e4 the same first order
    appears only below about 0.1 ms (the stiff covariance dynamics make
    the second-order terms dominant above).
    """
    soft = fjctl.models.paper_two_link(K=200.0)
    x0 = np.array([0.3, -0.2, 0.5, 0.0, 0.3, -0.2, 0.5, 0.0])
    T_end = 0.03
    rec = solve_ivp(lambda t, x: soft.dynamics(x, TORQUE), (0.0, T_end), x0,
                    method="DOP853", rtol=1e-12, atol=1e-12, dense_output=True)
    Q, R, P0 = np.eye(M4), 1e-3 * np.eye(NY), 1e-2 * np.eye(M4)
    xh0 = rec.sol(0.0) + np.array([0.05, -0.05, 0.0, 0.0, 0.01, 0.0, 0.2, -0.1])
    if state == "new":
        T = _new_state_map(np.diag(soft.K))
        Q, P0, xh0 = T @ Q @ T.T, T @ P0 @ T.T, T @ xh0

    def y_of_t(t):
        return rec.sol(t)[2 * N :]

    ref = _continuous_filter(soft, state, Q, R, P0, xh0, y_of_t, T_end)
    errors = []
    for Ts in (1e-3, 5e-4, 2.5e-4):
        z = _discrete_filter(soft, state, Q, R, P0, xh0, y_of_t, T_end, Ts)
        errors.append((_rel(z[:M4], ref[:M4]),
                       _rel(covariance_matrix(z[M4:], M4), covariance_matrix(ref[M4:], M4))))
    errors = np.array(errors)
    orders = np.log2(errors[:-1] / errors[1:])
    # First order (the update is the continuous innovation term over one
    # period applied before the prediction, a Lie splitting), in the
    # estimate and in the covariance.
    assert np.all(orders > 0.9) and np.all(orders < 1.2), (errors, orders)
    # The measurements matter: the continuous filter is far from the
    # model's open-loop prediction, compared with the error at 0.25 ms.
    f = (lambda t, x: soft.dynamics(x, TORQUE)) if state == "conventional" else (
        lambda t, x: soft.dynamics(x, TORQUE, state="new"))
    open_loop = solve_ivp(f, (0.0, T_end), xh0, rtol=1e-10, atol=1e-10).y[:, -1]
    assert errors[-1, 0] < 0.05 * _rel(open_loop, ref[:M4])


# -- the three variants in a loop of samples ---------------------------------------------


@pytest.mark.parametrize(("state", "form"), VARIANTS)
def test_variants_run_and_stay_spd(robot, recording, state, form):
    Ts, steps = 5e-4, 60
    rng = np.random.default_rng(13)
    truth = recording.sol(np.arange(steps) * Ts).T  # conventional states at the samples
    Y = truth[:, 2 * N :] + rng.normal(scale=[1e-3] * N + [1e-2] * N, size=(steps, NY))
    x_start = truth[0] + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    xh0 = x_start if state == "conventional" else robot.conventional_to_new(x_start)
    # Per-sample Q and R as in the paper's Section 7.2 (I, read per sample).
    est = fjctl.ekf(robot, state, form, dt=Ts, xhat0=xh0)
    theta = est.block.pack(est.params)
    x = est.x0
    for k in range(steps):
        u = np.concatenate([Y[k], TORQUE])
        out = est.block.output(k * Ts, x, u, theta)
        x = est.block.update(k * Ts, x, u, theta)
        P = covariance_matrix(x[M4:], M4)
        assert np.all(np.isfinite(x))
        assert np.linalg.eigvalsh(P).min() > 0.0, k
    # The posterior motor estimates follow the measured motors: with R = I
    # per sample against 1e-3 rad of noise the filter trusts its model, but
    # the estimate stays within the tracked motion.
    motors = out[2 * N : 4 * N]
    assert np.abs(motors[:N] - truth[-1, 2 * N : 3 * N]).max() < 0.05


def test_joseph_form_keeps_the_covariance_positive_definite(robot):
    """A huge prior against a very precise sample: the short form P+ = (I - L H) P loses
    positive definiteness to round-off, the Joseph form of the filter does not."""
    H = np.hstack([np.zeros((NY, NY)), np.eye(NY)])
    short_form_broke = 0
    for seed in range(5):
        rng = np.random.default_rng(seed)
        P0 = _spd(rng, M4, 1e6)
        est = discrete_ekf(robot, "conventional", dt=1e-7, Q=1e-14, R=1e-10, P0=P0)
        theta = est.block.pack(est.params)
        for update in (est.block.update,):
            x = est.x0
            for k in range(4):
                x = update(0.0, x, np.zeros(NY + N), theta)
                # After the first sample P is of the order of R: round-off of
                # the first cancellation (1e6 against 1e-10) is gone.
                if k:
                    assert np.linalg.eigvalsh(covariance_matrix(x[M4:], M4)).min() > 0, (seed, k)
        # The same cycles with the short form (Phi = I to first order at 0.1 us).
        P = P0.copy()
        for _ in range(4):
            L = P @ H.T @ np.linalg.inv(H @ P @ H.T + 1e-10 * np.eye(NY))
            P = (np.eye(M4) - L @ H) @ P
            P = 0.5 * (P + P.T) + 1e-14 * np.eye(M4)
        short_form_broke += np.linalg.eigvalsh(P).min() < 0
    assert short_form_broke >= 3  # the case is a real test of the form


def test_input_output_response_runs_the_cycle(robot, recording):
    """python-control's discrete simulation of the block is the block's own cycle."""
    Ts, steps = 1e-3, 8
    est = fjctl.ekf(robot, "new", "paper", dt=Ts, Q=1e-2, R=1e-3)
    T = np.arange(steps) * Ts
    Y = recording.sol(T)[2 * N :]
    U = np.vstack([Y, np.repeat(TORQUE[:, None], steps, axis=1)])
    resp = ct.input_output_response(est, T, U, est.x0)
    theta = est.block.pack(est.params)
    x = est.x0
    for k in range(steps):
        assert_allclose(resp.states[:, k], x, rtol=1e-14, atol=1e-14)
        assert_allclose(resp.outputs[:, k], est.block.output(T[k], x, U[:, k], theta),
                        rtol=1e-14, atol=1e-14)
        x = est.block.update(T[k], x, U[:, k], theta)


# -- structure, timing and the compiled twin ----------------------------------------------


def test_signals_timing_and_direct_inputs(robot):
    est = fjctl.ekf(robot, "new", "exact", dt=2e-4, name="obs")
    labels = ekf_signal_labels(N, "new")
    assert est.dt == 2e-4 and est.block.dt == 2e-4
    assert est.input_labels == labels["inputs"] and est.output_labels == labels["outputs"]
    assert est.state_labels == labels["states"]
    assert est.block.direct_inputs == labels["inputs"][:NY]
    assert set(est.params) == {f"obs.{k}" for k in DISCRETE_EKF_CONTRACT.keys}
    assert_array_equal(est.params["obs.Ts"], [2e-4])
    # The output (the posterior) depends on the measurement, not on the torque.
    rng = np.random.default_rng(2)
    theta = est.block.pack(est.params)
    x = est.x0
    x[:M4] = robot.conventional_to_new(rng.normal(size=M4) * 0.1)
    y = rng.normal(size=NY)
    a = est.block.output(0.0, x, np.concatenate([y, [1.0, 2.0]]), theta)
    b = est.block.output(0.0, x, np.concatenate([y, [-5.0, 7.0]]), theta)
    c = est.block.output(0.0, x, np.concatenate([y + 0.1, [1.0, 2.0]]), theta)
    assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-3
    # q_hat = theta_hat + Z_hat / K, dq_hat likewise (3).
    assert_allclose(a[M4 : M4 + N], a[NY : NY + N] + a[:N] / robot.K, rtol=1e-14)
    assert_allclose(a[M4 + N :], a[NY + N : M4] + a[N:NY] / robot.K, rtol=1e-14)


# -- covariance conversion, bad input, pickling -------------------------------------------


def test_covariance_conversion():
    rng = np.random.default_rng(4)
    Q, R = _spd(rng, M4), _spd(rng, NY)
    Qd, Rd = discrete_covariances(Q, R, 1e-3)
    assert_allclose(Qd, Q * 1e-3, rtol=1e-15)
    assert_allclose(Rd, R * 1e3, rtol=1e-15)
    Q2, R2 = continuous_covariances(Qd, Rd, 1e-3)
    assert_allclose(Q2, Q, rtol=1e-15)
    assert_allclose(R2, R, rtol=1e-15)
    for bad in (0.0, -1e-3, np.inf, np.nan):
        with pytest.raises(ValueError, match="Ts must be a positive, finite sampling period"):
            discrete_covariances(Q, R, bad)


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    (dict(dt=-1e-3), ValueError, "dt must be 0"),
    (dict(dt=np.nan), ValueError, "dt must be 0"),
    (dict(dt=np.inf), ValueError, "dt must be 0"),
    (dict(dt="1e-3"), ValueError, "dt must be 0"),
    (dict(dt=1e-3, Q=-np.eye(M4)), ValueError, "Q must be positive definite"),
    (dict(dt=1e-3, Q=np.triu(np.ones((M4, M4)))), ValueError, "Q must be symmetric"),
    (dict(dt=1e-3, R=np.zeros(NY)), ValueError, "R must be positive definite"),
    (dict(dt=1e-3, Q=np.eye(M4 - 1)), ValueError, r"Q must be a scalar, a vector of length 8"),
    (dict(dt=1e-3, R=np.eye(M4)), ValueError, r"R must be a scalar, a vector of length 4"),
    (dict(dt=1e-3, P0=np.ones(3)), ValueError, "P0 must be a scalar"),
    (dict(dt=1e-3, xhat0=np.zeros(3)), ValueError, r"xhat0 must be finite with shape \(8,\)"),
    (dict(dt=1e-3, state="links"), ValueError, "state must be"),
    (dict(dt=1e-3, jacobian="numeric"), ValueError, "jacobian must be"),
])
def test_bad_input(robot, kwargs, error, match):
    kwargs = dict(kwargs)
    state, jacobian = kwargs.pop("state", "new"), kwargs.pop("jacobian", "exact")
    with pytest.raises(error, match=match):
        fjctl.ekf(robot, state, jacobian, **kwargs)


def test_bad_tolerances_and_overrides(robot):
    for key in ("rtol", "atol"):
        with pytest.raises(ValueError, match=f"{key} must be positive"):
            discrete_ekf(robot, dt=1e-3, **{key: 0.0})
    with pytest.raises(ValueError, match="dt must be a positive, finite sampling period"):
        discrete_ekf(robot, dt=0.0)
    est = fjctl.ekf(robot, "new", "paper", dt=1e-3)
    # Ts is a parameter of the kernel but must stay the system's timebase.
    with pytest.raises(ValueError, match=r"'ekf.Ts' must equal the block's dt = 0.001"):
        est.block.pack({"ekf.Ts": 2e-3})
    with pytest.raises(ValueError, match="'ekf.R' must be positive definite"):
        est.block.pack({"ekf.R": -np.eye(NY)})
    with pytest.raises(ValueError, match="'ekf.rtol' must be positive"):
        est.block.pack({"ekf.rtol": -1.0})
    with pytest.raises(ValueError, match="must have shape"):
        est.block.pack({"ekf.Q": np.eye(3)})
    with pytest.raises(ValueError, match="'ekf.substeps' must be a non-negative integer"):
        est.block.pack({"ekf.substeps": 1.5})
    for bad in (-1, 1.5):
        with pytest.raises((ValueError, TypeError), match="substeps"):
            discrete_ekf(robot, dt=1e-3, substeps=bad)


def test_pickle_round_trip(robot):
    est = fjctl.ekf(robot, "new", "paper", dt=1e-3, Q=2e-3, R=0.5, xhat0=np.full(M4, 0.1),
                    name="obs")
    est.params["obs.R"] = 0.25 * np.eye(NY)
    back = pickle.loads(pickle.dumps(est))
    assert back.dt == est.dt and back.name == "obs"
    assert back.block.direct_inputs == est.block.direct_inputs
    assert set(back.params) == set(est.params)
    for key, value in est.params.items():
        assert_array_equal(back.params[key], value)
    rng = np.random.default_rng(9)
    x = est.x0
    u = np.concatenate([rng.normal(size=NY) * 0.1, TORQUE])
    theta = est.block.pack(est.params)
    assert_array_equal(back.block.update(0.0, x, u, back.block.pack(back.params)),
                       est.block.update(0.0, x, u, theta))
    assert_array_equal(covariance_states(covariance_matrix(back.x0[M4:], M4)), est.x0[M4:])
