"""Robust adaptation options of the RBF weight laws (beyond the paper's (35)).

Reference values are computed here with numpy from the formulas
(``dW_i = gamma_i s_i phi_i - sigma_i W_i - sigma_e_i |s_i| W_i``, then the
projection ``rho - (W^T rho / ||W||^2) W`` where ``||W|| >= W_max`` and
``W^T rho > 0``), or are closed-form solutions of the weight ODE.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from fjctl.closedloop import closed_loop, closed_loop_x0
from fjctl.fused import fuse
from fjctl.models import paper_two_link
from fjctl.rbf import (
    PAPER_CENTRES,
    RBFConfig,
    RobustAdaptation,
    rbf_activations,
    rbf_leakage,
    rbf_projection,
    rbf_weight_rate,
)
from fjctl.saturation import saturation_code
from fjctl.smc import fast_law, fast_smc, slow_smc, smc_controller

ROBOT = paper_two_link()
N, M = ROBOT.n, PAPER_CENTRES.shape[1]
SLOW_GAINS = {"A_s": 7.0, "B_s": 10.0, "eps_s": 10.0}
FAST_GAINS = {"A_f": 400.0, "B_f": 250.0, "eps_prime": 1e-4, "K_p": 1.0, "K_d": 0.065}


def hand_phi(x1, x2, centres=PAPER_CENTRES, width=3.0):
    """(33) by broadcasting."""
    d2 = (x1[:, None] - centres[0][None, :]) ** 2 + (x2[:, None] - centres[1][None, :]) ** 2
    return np.exp(-d2 / (2.0 * np.broadcast_to(width, x1.shape)[:, None] ** 2))


def hand_robust(law, W, s, sigma, sigma_e, bound=None):
    """The robust law per joint row, as matrices (n, m): leakage, then projection."""
    law, W = law.reshape(W.shape[0], -1), W.reshape(W.shape[0], -1)
    rho = law - np.asarray(sigma)[:, None] * W - (np.asarray(sigma_e) * np.abs(s))[:, None] * W
    if bound is not None:
        for i in range(W.shape[0]):
            w = W[i]
            if np.linalg.norm(w) >= bound[i] and w @ rho[i] > 0:
                rho[i] = rho[i] - np.outer(w, w) @ rho[i] / (w @ w)
    return rho.reshape(-1)


def random_inputs(rng):
    """Controller inputs ``qd, dqd, ddqd, q, dq, theta, dtheta`` near the working range."""
    q = rng.uniform(-0.5, 0.5, N)
    theta = q + rng.uniform(-1e-3, 1e-3, N)
    return np.concatenate([rng.uniform(-0.5, 0.5, 3 * N), q, rng.uniform(-1, 1, N), theta,
                           rng.uniform(-1, 1, N)])


# -- kernels -------------------------------------------------------------------------------


def test_leakage_kernel_against_hand_computation():
    rng = np.random.default_rng(11)
    n, m = 3, 4
    for _ in range(20):
        law, W = rng.standard_normal(n * m), 10 * rng.standard_normal(n * m)
        s = rng.standard_normal(n)
        sigma, sigma_e = rng.uniform(0, 2, n), rng.uniform(0, 2, n)
        sigma[1] = sigma_e[1] = 0.0  # joint 1 untouched
        expected = hand_robust(law, W.reshape(n, m), s, sigma, sigma_e)
        got = rbf_leakage(law.copy(), W, s, sigma, sigma_e)
        assert_allclose(got, expected, rtol=1e-13, atol=1e-13)
        assert np.array_equal(got[m : 2 * m], law[m : 2 * m])


def test_projection_kernel_against_hand_computation():
    rng = np.random.default_rng(12)
    n, m = 4, 5
    bound = np.array([1.0, 2.0, 3.0, 4.0])
    cases = {"inside": 0, "on or beyond, outward": 0, "beyond, inward": 0}
    for _ in range(50):
        W = rng.standard_normal((n, m))
        # rows inside, on (up to rounding, kept off the knife edge) and beyond their bound
        W *= (bound * rng.choice([0.5, 1 + 1e-12, 1.3], n) / np.linalg.norm(W, axis=1))[:, None]
        rho = rng.standard_normal(n * m)
        expected = hand_robust(rho, W, np.zeros(n), np.zeros(n), np.zeros(n), bound)
        got = rbf_projection(rho.copy(), W.reshape(-1), bound)
        assert_allclose(got, expected, rtol=1e-12, atol=1e-13)
        for i in range(n):
            outward = W[i] @ rho.reshape(n, m)[i] > 0
            at_bound = np.linalg.norm(W[i]) >= bound[i]
            row = got.reshape(n, m)[i]
            if at_bound and outward:
                cases["on or beyond, outward"] += 1
                # the radial component is gone: ||W|| stops growing
                assert abs(W[i] @ row) <= 1e-12 * np.linalg.norm(W[i]) * np.linalg.norm(row)
            else:
                cases["inside" if not at_bound else "beyond, inward"] += 1
                assert np.array_equal(row, rho.reshape(n, m)[i])
    assert min(cases.values()) > 10, cases


def test_projection_leaves_the_law_alone_without_a_bound():
    rng = np.random.default_rng(13)
    rho, W = rng.standard_normal(6), 1e3 * rng.standard_normal(6)
    assert np.array_equal(rbf_projection(rho.copy(), W, np.zeros(0)), rho)
    assert np.array_equal(rbf_leakage(rho.copy(), W, np.ones(2), np.zeros(0), np.zeros(0)), rho)


# -- controller blocks ------------------------------------------------------------------------

ROBUST_S = RobustAdaptation(sigma=[0.3, 0.7], sigma_e=[0.05, 0.2], weight_bound=[40.0, 60.0])
ROBUST_F = RobustAdaptation(sigma=0.02, sigma_e=[0.4, 0.1], weight_bound=8.0)


def _slow_hand(u, W_s, adaptation=None):
    """Slow law (35) (+ options) from the inputs: e (18), s_s (19), phi (33)."""
    qd, dqd, q, dq = u[:N], u[N : 2 * N], u[3 * N : 4 * N], u[4 * N : 5 * N]
    e, de = qd - q, dqd - dq
    s = 7.0 * e + de
    law = (2000.0 * s[:, None] * hand_phi(e, de)).reshape(-1)
    if adaptation is None:
        return law
    v = adaptation.vectors(N)
    return hand_robust(law, W_s.reshape(N, M), s, v["sigma"], v["sigma_e"], v.get("W_max"))


def _fast_hand(y, W_f, adaptation=None):
    """Fast law (35) (+ options) from the block's s_f and eta: deta = s_f - A_f eta (23)."""
    s_f, eta = y[4 * N : 5 * N], y[5 * N : 6 * N]
    deta = s_f - 400.0 * eta
    law = (1.0 * s_f[:, None] * hand_phi(eta, deta)).reshape(-1)
    if adaptation is None:
        return law
    v = adaptation.vectors(N)
    return hand_robust(law, W_f.reshape(N, M), s_f, v["sigma"], v["sigma_e"], v.get("W_max"))


def _random_state(rng, sys):
    """Weights of both signs, some rows beyond the bounds above, filter near h_s."""
    x = np.zeros(sys.nstates)
    x[: N * M] = rng.uniform(-30, 30, N * M)
    x[N * M : 2 * N * M] = rng.uniform(-6, 6, N * M)
    x[2 * N * M :] = rng.uniform(-1, 1, N)
    return x


def test_controller_derivative_with_all_options():
    # interpreted kernels here; the compiled ones are checked against these in the
    # fused test below
    sys = smc_controller(ROBOT, adaptation_s=ROBUST_S, adaptation_f=ROBUST_F)
    assert {"smc.sigma_s", "smc.sigma_e_s", "smc.W_max_s", "smc.sigma_f", "smc.sigma_e_f",
            "smc.W_max_f"} <= set(sys.params)
    block = sys.block
    theta = block.pack({})
    rng = np.random.default_rng(21)
    projected = 0
    for _ in range(10):
        x, u = _random_state(rng, sys), random_inputs(rng)
        dx = np.asarray(block.update(0.0, x, u, theta))
        y = np.asarray(block.output(0.0, x, u, theta))
        W_s, W_f = x[: N * M], x[N * M : 2 * N * M]
        assert_allclose(dx[: N * M], _slow_hand(u, W_s, ROBUST_S), rtol=1e-10, atol=1e-9)
        assert_allclose(dx[N * M : 2 * N * M], _fast_hand(y, W_f, ROBUST_F), rtol=1e-8,
                        atol=1e-10)
        projected += sum(np.linalg.norm(W_s.reshape(N, M), axis=1) >= [40.0, 60.0])
    assert projected > 0  # the projection branch was exercised


@pytest.mark.parametrize("option", ["sigma", "sigma_e", "weight_bound"])
def test_each_option_alone_on_the_separate_blocks(option):
    values = {"sigma": 0.4, "sigma_e": 0.3, "weight_bound": 20.0}
    robust = RobustAdaptation(**{option: values[option]})
    slow = slow_smc(ROBOT, **SLOW_GAINS, rbf=RBFConfig.paper_slow(), adaptation=robust)
    fast = fast_smc(ROBOT, **FAST_GAINS, rbf=RBFConfig.paper_fast(), adaptation=robust,
                    deta="dZ")
    rng = np.random.default_rng(22)
    for _ in range(5):
        u = random_inputs(rng)
        W = rng.uniform(-30, 30, N * M)
        dW = np.asarray(slow.block.update(0.0, W, u[: 5 * N], slow.block.pack({})))
        assert_allclose(dW, _slow_hand(u, W, robust), rtol=1e-10, atol=1e-9)
        u_f = np.concatenate([u[3 * N : 7 * N], rng.uniform(-5, 5, N)])
        W = rng.uniform(-6, 6, N * M)
        theta = fast.block.pack({})
        dW = np.asarray(fast.block.update(0.0, W, u_f, theta))
        y = np.asarray(fast.block.output(0.0, W, u_f, theta))
        # fast_smc outputs u_f, s_f, eta: shift them to smc_controller's positions
        y = np.concatenate([np.zeros(3 * N), y[: 3 * N]])
        assert_allclose(dW, _fast_hand(y, W, robust), rtol=1e-8, atol=1e-10)


def test_options_off_give_the_papers_law_exactly():
    default = smc_controller(ROBOT)
    explicit = smc_controller(ROBOT, adaptation_s=RobustAdaptation(), name="smc_explicit",
                              adaptation_f=RobustAdaptation(sigma=0.0, sigma_e=0.0))
    for key in ("sigma_s", "sigma_e_s", "sigma_f", "sigma_e_f"):
        assert np.array_equal(default.params[f"smc.{key}"], np.zeros(N))
    assert not any(k.startswith("smc.W_max") for k in default.params)
    rk = ROBOT.kernels()
    rng = np.random.default_rng(23)
    for _ in range(10):
        x, u = _random_state(rng, default), random_inputs(rng)
        theta = default.block.pack({})
        dx = np.asarray(default.block.update(0.0, x, u, theta))
        y = np.asarray(default.block.output(0.0, x, u, theta))
        assert np.array_equal(dx, explicit.block.update(0.0, x, u, explicit.block.pack({})))
        # slow: (35) with the network (33) on E = [e, de] (32)
        qd, dqd, q, dq = u[:N], u[N : 2 * N], u[3 * N : 4 * N], u[4 * N : 5 * N]
        e, de = qd - q, dqd - dq
        s_s = y[3 * N : 4 * N]
        law_s = rbf_weight_rate(s_s, rbf_activations(e, de, PAPER_CENTRES, np.full(N, 3.0)),
                                np.full(N, 2000.0))
        assert np.array_equal(dx[: N * M], law_s)
        # fast: the paper's fast law kernel (37)/(35) on the same signals
        th, dth, u_s = u[5 * N : 6 * N], u[6 * N :], y[N : 2 * N]
        p, k, j, scale = theta[0], theta[1], theta[2], theta[3]
        hs = rk.slow_manifold(q, dq, u_s, p, j, scale)
        w = x[2 * N * M :]
        rate = (hs - w) / 1e-3
        gains = SimpleNamespace(A_f=np.full(N, 400.0), eps_prime=np.full(N, 1e-4),
                                K_p=np.ones(N), K_d=np.full(N, 0.065), sat_factor_f=np.ones(N),
                                T_f=PAPER_CENTRES, U_f=np.full(N, 3.0), gamma_f=np.ones(N))
        *_, law_f = fast_law(k * (q - th), k * (dq - dth), hs, rate, x[N * M : 2 * N * M],
                             j / k, gains, saturation_code("atan"))
        assert np.array_equal(dx[N * M : 2 * N * M], law_f)


def test_leakage_parameters_are_overridable():
    # a block built without options takes the leakage rates as params=
    default = smc_controller(ROBOT)
    built = smc_controller(ROBOT, adaptation_s=RobustAdaptation(sigma=0.3, sigma_e=0.1),
                           adaptation_f=RobustAdaptation(sigma=0.02, sigma_e=0.5))
    overrides = {"smc.sigma_s": 0.3, "smc.sigma_e_s": 0.1, "smc.sigma_f": 0.02,
                 "smc.sigma_e_f": 0.5}
    rng = np.random.default_rng(24)
    x, u = _random_state(rng, default), random_inputs(rng)
    a = default.block.update(0.0, x, u, default.block.pack(overrides))
    b = built.block.update(0.0, x, u, built.block.pack({}))
    assert np.array_equal(a, b)
    assert not np.allclose(a, default.block.update(0.0, x, u, default.block.pack({})))


# -- integration -----------------------------------------------------------------------------


def _weight_ode(block, u_of_t, theta):
    return lambda t, W: np.asarray(block.update(t, W, u_of_t(t), theta))


def _slow_inputs(t):
    # e and de sweep the network's plane, so phi turns and W slides on the sphere
    return np.array([0.4 * np.sin(3 * t), -0.3 * np.cos(2 * t), 1.2 * np.cos(3 * t),
                     0.6 * np.sin(2 * t), 0, 0, 0, 0, 0, 0])


def test_projection_keeps_the_weights_in_the_ball():
    config = RBFConfig(PAPER_CENTRES, 3.0, 20.0)
    bound = np.array([5.0, 3.0])
    free = slow_smc(ROBOT, **SLOW_GAINS, rbf=config)
    bounded = slow_smc(ROBOT, **SLOW_GAINS, rbf=config,
                       adaptation=RobustAdaptation(weight_bound=bound))
    t_eval = np.linspace(0, 4, 801)
    norms = {}
    for key, sys in (("free", free), ("bounded", bounded)):
        sol = solve_ivp(_weight_ode(sys.block, _slow_inputs, sys.block.pack({})), (0, 4),
                        np.zeros(N * M), t_eval=t_eval, rtol=1e-9, atol=1e-12)
        assert sol.success
        norms[key] = np.linalg.norm(sol.y.reshape(N, M, -1), axis=1)
        if key == "bounded":
            W_end = sol.y[:, -1].reshape(N, M)
            W_hit = sol.y[:, np.argmax(norms[key][0] >= 0.999 * bound[0])].reshape(N, M)
    # without the bound the weights leave the ball: the test is not vacuous
    assert np.all(norms["free"].max(axis=1) > 2 * bound)
    # with it they reach the bound and stay inside (integration overshoot < 1e-6)
    assert np.all(norms["bounded"].max(axis=1) >= 0.999 * bound)
    assert np.all(norms["bounded"] <= bound[:, None] * (1 + 1e-6))
    # and keep adapting on the sphere instead of freezing
    assert np.linalg.norm(W_end[0] - W_hit[0]) > 0.1 * bound[0]


def test_leakage_equilibria_in_closed_form():
    # Constant inputs: phi and s are constant, so dW = g - c W with g = gamma s phi and
    # c = sigma + sigma_e |s|: W(t) = (g / c) (1 - exp(-c t)) from W(0) = 0.
    u = np.array([0.2, -0.1, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    e, de = u[:N], u[N : 2 * N]
    s = 7.0 * e + de
    g = (20.0 * s[:, None] * hand_phi(e, de)).reshape(-1)
    config = RBFConfig(PAPER_CENTRES, 3.0, 20.0)
    for robust, c in ((RobustAdaptation(sigma=0.8), np.full(N, 0.8)),
                      (RobustAdaptation(sigma_e=[0.5, 2.0]), np.array([0.5, 2.0]) * np.abs(s))):
        sys = slow_smc(ROBOT, **SLOW_GAINS, rbf=config, adaptation=robust)
        sol = solve_ivp(_weight_ode(sys.block, lambda t: u, sys.block.pack({})), (0, 3),
                        np.zeros(N * M), t_eval=[1.0, 3.0], rtol=1e-10, atol=1e-12)
        cc = np.repeat(c, M)
        for k, t in enumerate((1.0, 3.0)):
            assert_allclose(sol.y[:, k], g / cc * (1 - np.exp(-cc * t)), rtol=1e-7)


# -- fused path ------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def robust_loop():
    ctrl = smc_controller(ROBOT, adaptation_s=ROBUST_S, adaptation_f=ROBUST_F)
    loop = closed_loop(ROBOT, ctrl, plant=ROBOT.perturbed(1.2, 1.2, 1.2))
    return loop, fuse(loop), closed_loop_x0(loop)


@pytest.mark.parametrize("overrides", [{}, {"smc.sigma_s": 0.0, "smc.W_max_f": 2.0,
                                            "smc.sigma_e_f": 1.5}])
def test_fused_path_equals_interpreted_with_options(robust_loop, overrides):
    loop, fused, x0 = robust_loop
    fused._update_params(overrides)
    loop._update_params(overrides)
    labels = list(loop.state_labels)
    weights = [i for i, lab in enumerate(labels) if "W_s[" in lab or "W_f[" in lab]
    rng = np.random.default_rng(31)
    for t in (0.0, 0.3):
        x = x0 + 0.01 * rng.standard_normal(x0.size)
        x[weights] = rng.uniform(-40, 40, len(weights))  # rows beyond the bounds too
        a, b = fused._rhs(t, x, []), loop._rhs(t, x, [])
        assert_allclose(a, b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))
        assert_allclose(fused._out(t, x, []), loop._out(t, x, []), rtol=1e-12, atol=1e-10)


# -- validation --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"sigma": -0.1}, "sigma must be non-negative"),
        ({"sigma": np.nan}, "sigma must be non-negative"),
        ({"sigma_e": [0.1, -1.0]}, "sigma_e must be non-negative"),
        ({"sigma_e": "big"}, "sigma_e must be a non-negative"),
        ({"weight_bound": 0.0}, "weight_bound must be positive"),
        ({"weight_bound": -5.0}, "weight_bound must be positive"),
        ({"weight_bound": np.inf}, "weight_bound must be positive"),
        ({"sigma": [[0.1]]}, "sigma must be a scalar or a 1-D array"),
    ],
)
def test_bad_option_values_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RobustAdaptation(**kwargs)


@pytest.mark.parametrize(
    "key, value, match",
    [
        ("smc.sigma_s", -0.1, "'smc.sigma_s' must be non-negative"),
        ("smc.sigma_e_f", [0.0, -2.0], "'smc.sigma_e_f' must be non-negative"),
        ("smc.W_max_s", 0.0, "'smc.W_max_s' must be positive"),
        ("smc.W_max_f", -1.0, "'smc.W_max_f' must be positive"),
    ],
)
def test_bad_parameter_overrides_are_rejected(key, value, match):
    sys = smc_controller(ROBOT, adaptation_s=RobustAdaptation(weight_bound=10.0),
                         adaptation_f=RobustAdaptation(weight_bound=10.0))
    with pytest.raises(ValueError, match=match):
        sys.block.pack({key: value})


def test_options_need_a_network_and_the_right_type():
    with pytest.raises(ValueError, match="adaptation_s modifies the RBF adaptation law"):
        smc_controller(ROBOT, rbf=False, adaptation_s=RobustAdaptation(sigma=0.1))
    with pytest.raises(ValueError, match="adaptation modifies the RBF adaptation law"):
        slow_smc(ROBOT, **SLOW_GAINS, adaptation=RobustAdaptation(weight_bound=1.0))
    with pytest.raises(TypeError, match="adaptation_f must be None or a"):
        smc_controller(ROBOT, adaptation_f={"sigma": 0.1})
    with pytest.raises(ValueError, match="sigma must be a scalar or have length 2"):
        smc_controller(ROBOT, adaptation_s=RobustAdaptation(sigma=[0.1, 0.2, 0.3]))
    # the paper's law without a network is accepted
    assert smc_controller(ROBOT, rbf=False, adaptation_s=RobustAdaptation()).nstates == N
