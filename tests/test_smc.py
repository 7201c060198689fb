"""Tests for the sliding-mode controllers (22), (27), (36), (37), (8) and the gains.

Reference values are computed here, independently of the kernels, with numpy
from the printed formulas and ``robot.M``, ``robot.C``, ``robot.G`` (in
particular ``h_s`` literally as (11), with matrix inverses).
"""

from __future__ import annotations

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

from fjctl import gains as GN
from fjctl.models import paper_two_link, three_link_arm
from fjctl.plant import plant
from fjctl.rbf import PAPER_CENTRES, RBFConfig
from fjctl.reference import paper_trajectory_74, reference_system
from fjctl.smc import fast_smc, initial_state, slow_smc, smc_controller

SAT = {
    "atan": np.arctan,
    "tanh": np.tanh,
    "sat": lambda x: np.clip(x, -1.0, 1.0),
    "sigmoid": lambda x: 2.0 / (1.0 + np.exp(-x)) - 1.0,
    "sign": np.sign,
}
RTOL = 1e-12

ROBOTS = {"paper": paper_two_link(), "three_link": three_link_arm()}


@pytest.fixture(scope="module")
def robot():
    return ROBOTS["paper"]


# -- independent reference implementations -----------------------------------------------


def hand_phi(x1, x2, centres, width):
    """(33) by broadcasting."""
    d2 = (x1[:, None] - centres[0][None, :]) ** 2 + (x2[:, None] - centres[1][None, :]) ** 2
    return np.exp(-d2 / (2.0 * np.asarray(width)[:, None] ** 2))


def ref_hs(robot, q, dq, u_s):
    """(11): h_s = -(M^-1 + J^-1)^-1 [M^-1 (C dq + G) + J^-1 u_s]."""
    Minv = np.linalg.inv(robot.M(q))
    Jinv = np.diag(1.0 / robot.J)
    return -np.linalg.inv(Minv + Jinv) @ (Minv @ (robot.C(q, dq) @ dq + robot.G(q)) + Jinv @ u_s)


def ref_slow(robot, g, qd, dqd, ddqd, q, dq, sat=np.arctan, W=None, config=None):
    """(18), (19), (22) and, with weights, (34), (36); returns u_s, s_s, rbf_s, e, phi."""
    MJ = robot.M(q) + np.diag(robot.J)
    e, de = qd - q, dqd - dq
    s = g["A_s"] * e + de
    u = MJ @ (g["eps_s"] * sat(s) + g["B_s"] * s + g["A_s"] * (dqd - dq) + ddqd)
    u = u + robot.C(q, dq) @ dq + robot.G(q)
    comp, phi = np.zeros(robot.n), None
    if W is not None:
        phi = hand_phi(e, de, np.asarray(config.centres), config.width_vector(robot.n))
        comp = MJ @ np.sum(W * phi, axis=1)
    return u + comp, s, comp, e, phi


def ref_fast(robot, g, q, dq, th, dth, u_s, W=None, config=None, w=None, tau=None):
    """(3), (13), (23), (27) and (37); returns u_f, s_f, eta, rbf_f, phi, h_s."""
    K, J = robot.K, robot.J
    hs = ref_hs(robot, q, dq, u_s)
    eta = K * (q - th) - hs
    deta = K * (dq - dth) if w is None else K * (dq - dth) - (hs - w) / tau
    s = g["A_f"] * eta + deta
    u = g["eps_prime"] * np.arctan(s) + g["K_p"] * eta + g["K_d"] * deta
    comp, phi = np.zeros(robot.n), None
    if W is not None:
        phi = hand_phi(eta, deta, np.asarray(config.centres), config.width_vector(robot.n))
        comp = J / K * np.sum(W * phi, axis=1)
    return u + comp, s, eta, comp, phi, hs


# -- helpers ---------------------------------------------------------------------------


def signals(sys, y, base):
    """Values of the signals ``base[i]`` in the output vector ``y``."""
    return np.array([y[i] for i, lab in enumerate(sys.output_labels) if lab.startswith(base + "[")])


def inputs(sys, **values):
    """The input vector of ``sys`` from per-signal values (scalars broadcast)."""
    bases = list(dict.fromkeys(lab.split("[")[0] for lab in sys.input_labels))
    n = sys.ninputs // len(bases)
    return np.concatenate([np.broadcast_to(np.asarray(values[b], float), (n,)) for b in bases])


def random_slow_point(rng, n):
    return {
        "qd": rng.uniform(-1, 1, n), "dqd": rng.normal(size=n), "ddqd": rng.normal(size=n),
        "q": rng.uniform(-1, 1, n), "dq": rng.normal(size=n),
    }


def random_fast_point(rng, robot, u_s, q=None, dq=None):
    """Link and motor states with O(1) eta and deta (so the fast RBF is exercised)."""
    n = robot.n
    q = rng.uniform(-1, 1, n) if q is None else q
    dq = rng.normal(size=n) if dq is None else dq
    hs = ref_hs(robot, q, dq, u_s)
    eta0, deta0 = rng.normal(size=n), rng.normal(size=n)
    return {
        "q": q, "dq": dq, "theta": q - (hs + eta0) / robot.K, "dtheta": dq - deta0 / robot.K,
        "u_s": u_s,
    }


PAPER = {
    "A_s": 7.0, "B_s": 10.0, "eps_s": 10.0, "A_f": 400.0, "B_f": 250.0,
    "K_p": 1.0, "K_d": 0.065, "eps_prime": 1e-4,
}
SLOW_GAINS = {k: PAPER[k] for k in ("A_s", "B_s", "eps_s")}
FAST_GAINS = {k: PAPER[k] for k in ("A_f", "B_f", "eps_prime", "K_p", "K_d")}


def close(actual, desired, scale=None):
    """rtol 1e-12, with an absolute floor of 1e-12 times ``scale``.

    ``scale`` is the size of the terms that make up the quantity (default
    ``max(|desired|, 1)``, i.e. 1e-12 N m or rad for small values): where the
    terms cancel, as in ``eta = Z - h_s``, rounding is relative to them.
    """
    ref = max(np.max(np.abs(desired)), 1.0) if scale is None else scale
    assert_allclose(actual, desired, rtol=RTOL, atol=RTOL * ref)


def rbf_scale(W, phi, factor):
    """Size of the terms of ``factor * W_i^T phi_i`` (before they cancel)."""
    return np.max(np.abs(factor)) * np.max(np.sum(np.abs(W * phi), axis=1))


# -- slow controller -------------------------------------------------------------------


@pytest.mark.parametrize("robot_name", list(ROBOTS))
@pytest.mark.parametrize("saturation", list(SAT))
def test_slow_output_is_22(robot_name, saturation):
    robot = ROBOTS[robot_name]
    rng = np.random.default_rng(22)
    sys = slow_smc(robot, **SLOW_GAINS, saturation=saturation)
    assert sys.nstates == 0
    for _ in range(4):
        point = random_slow_point(rng, robot.n)
        y = sys.output(0.0, np.zeros(0), inputs(sys, **point))
        u_s, s_s, _, e, _ = ref_slow(robot, PAPER, sat=SAT[saturation], **point)
        close(signals(sys, y, "u_s"), u_s)
        close(signals(sys, y, "s_s"), s_s)
        close(signals(sys, y, "e"), e)
        assert np.all(signals(sys, y, "rbf_s") == 0.0)


@pytest.mark.parametrize("robot_name", list(ROBOTS))
def test_slow_output_is_36_and_weights_follow_35(robot_name):
    robot = ROBOTS[robot_name]
    rng = np.random.default_rng(36)
    config = RBFConfig(rng.uniform(-1, 1, (2, 4)), rng.uniform(1, 3, robot.n), [5.0] * robot.n)
    sys = slow_smc(robot, A_s=[7.0] * robot.n, B_s=10.0, eps_s=10.0, rbf=config)
    assert sys.nstates == robot.n * 4
    for _ in range(4):
        point = random_slow_point(rng, robot.n)
        W = rng.normal(size=(robot.n, 4))
        u = inputs(sys, **point)
        y = sys.output(0.0, W.reshape(-1), u)
        u_s, s_s, comp, e, phi = ref_slow(robot, PAPER, W=W, config=config, **point)
        close(signals(sys, y, "u_s"), u_s)
        MJ = robot.M(point["q"]) + np.diag(robot.J)
        close(signals(sys, y, "rbf_s"), comp, rbf_scale(W, phi, np.abs(MJ).sum(axis=1)))
        close(signals(sys, y, "s_s"), s_s)
        # (35): dW_i/dt = gamma_i s_i phi_i
        close(sys.dynamics(0.0, W.reshape(-1), u), (5.0 * s_s[:, None] * phi).reshape(-1))


@pytest.mark.parametrize("robot_name", list(ROBOTS))
def test_reaching_law_21_on_rigid_model(robot_name):
    """(22) in (12) gives ds_s/dt = -eps_s sat(s_s) - B_s s_s, (21)."""
    robot = ROBOTS[robot_name]
    rng = np.random.default_rng(21)
    gains = {"A_s": rng.uniform(1, 10, robot.n), "B_s": rng.uniform(1, 10, robot.n),
             "eps_s": rng.uniform(1, 10, robot.n)}
    sys = slow_smc(robot, **gains)
    for _ in range(5):
        p = random_slow_point(rng, robot.n)
        y = sys.output(0.0, np.zeros(0), inputs(sys, **p))
        u_s, s_s = signals(sys, y, "u_s"), signals(sys, y, "s_s")
        rhs = u_s - robot.C(p["q"], p["dq"]) @ p["dq"] - robot.G(p["q"])
        ddq = np.linalg.solve(robot.M(p["q"]) + np.diag(robot.J), rhs)  # (12)
        ds = gains["A_s"] * (p["dqd"] - p["dq"]) + p["ddqd"] - ddq
        expected = -gains["eps_s"] * np.arctan(s_s) - gains["B_s"] * s_s
        assert_allclose(ds, expected, rtol=1e-9, atol=1e-9)


def test_lyapunov_derivative_49_to_50(robot):
    """With delta_s = W*^T phi in (30), (36) and (35) give dV1/dt of (50)."""
    rng = np.random.default_rng(50)
    config = RBFConfig.paper_slow()
    sys = slow_smc(robot, **SLOW_GAINS, rbf=config)
    gamma = config.gain_vector(2)
    for _ in range(5):
        p = random_slow_point(rng, 2)
        p["qd"], p["dqd"] = p["q"] + rng.normal(scale=0.3, size=2), rng.normal(scale=0.5, size=2)
        W_hat, W_star = rng.normal(size=(2, 5)), rng.normal(size=(2, 5))
        u = inputs(sys, **p)
        y = sys.output(0.0, W_hat.reshape(-1), u)
        dW = sys.dynamics(0.0, W_hat.reshape(-1), u).reshape(2, 5)
        u_s, s = signals(sys, y, "u_s"), signals(sys, y, "s_s")
        phi = hand_phi(p["qd"] - p["q"], p["dqd"] - p["dq"], PAPER_CENTRES, [3.0, 3.0])
        delta = np.sum(W_star * phi, axis=1)  # the lumped uncertainty of (30)
        MJ = robot.M(p["q"]) + np.diag(robot.J)
        rhs = u_s - robot.C(p["q"], p["dq"]) @ p["dq"] - robot.G(p["q"])
        ddq = np.linalg.solve(MJ, rhs) - delta  # (30)
        ds = PAPER["A_s"] * (p["dqd"] - p["dq"]) + p["ddqd"] - ddq
        W_tilde = W_hat - W_star
        dV1 = s @ ds + np.sum(np.sum(W_tilde * dW, axis=1) / gamma)  # d/dt of (48)
        expected = -s @ (PAPER["eps_s"] * np.arctan(s) + PAPER["B_s"] * s)  # (50)
        assert_allclose(dV1, expected, rtol=1e-9, atol=1e-9)


# -- fast controller -------------------------------------------------------------------


@pytest.mark.parametrize("robot_name", list(ROBOTS))
@pytest.mark.parametrize("deta", ["dZ", "filtered"])
@pytest.mark.parametrize("with_rbf", [False, True], ids=["27", "37"])
def test_fast_output_is_27_37(robot_name, deta, with_rbf):
    robot = ROBOTS[robot_name]
    n = robot.n
    rng = np.random.default_rng(27)
    config = RBFConfig(rng.uniform(-1, 1, (2, 3)), 2.0, 3.0) if with_rbf else None
    # w - h_s = O(tau) keeps (h_s - w) / tau = O(1) without cancelling many digits
    tau = 0.1
    sys = fast_smc(robot, **FAST_GAINS, rbf=config, deta=deta, filter_time_constant=tau)
    m = 3 if with_rbf else 0
    assert sys.nstates == n * m + (n if deta == "filtered" else 0)
    for _ in range(4):
        p = random_fast_point(rng, robot, rng.normal(scale=20.0, size=n))
        W = rng.normal(size=(n, m))
        hs = ref_hs(robot, p["q"], p["dq"], p["u_s"])
        w = hs + rng.normal(scale=tau, size=n) if deta == "filtered" else None
        x = np.concatenate([W.reshape(-1), [] if w is None else w])
        u = inputs(sys, **p)
        y = sys.output(0.0, x, u)
        u_f, s_f, eta, comp, phi, _ = ref_fast(
            robot, PAPER, p["q"], p["dq"], p["theta"], p["dtheta"], p["u_s"],
            W=W if with_rbf else None, config=config, w=w, tau=tau,
        )
        # eta = Z - h_s cancels |h_s| ~ 1e2 down to O(1): absolute floor at that scale
        scale = np.max(np.abs(hs))
        close(signals(sys, y, "eta"), eta, scale)
        close(signals(sys, y, "s_f"), s_f, scale * PAPER["A_f"])
        close(signals(sys, y, "u_f"), u_f, scale)
        if with_rbf:
            close(signals(sys, y, "rbf_f"), comp, rbf_scale(W, phi, robot.J / robot.K))
        else:
            assert np.all(signals(sys, y, "rbf_f") == 0.0)
        dx = sys.dynamics(0.0, x, u) if sys.nstates else np.zeros(0)
        if with_rbf:  # (35)
            close(dx[: n * m], (3.0 * s_f[:, None] * phi).reshape(-1), 3.0 * scale * PAPER["A_f"])
        if deta == "filtered":  # dw/dt = (h_s - w) / tau
            close(dx[n * m :], (hs - w) / tau, scale / tau)


# -- composite controller --------------------------------------------------------------


@pytest.mark.parametrize("deta", ["dZ", "filtered"])
@pytest.mark.parametrize("with_rbf", [False, True], ids=["SMC", "SMC+RBF"])
def test_composite_is_8_with_36_37(robot, deta, with_rbf):
    rng = np.random.default_rng(8)
    tau = 0.1  # as in test_fast_output_is_27_37
    sys = smc_controller(robot, rbf=with_rbf, deta=deta, filter_time_constant=tau)
    n, gains = 2, GN.PAPER_GAINS
    for _ in range(4):
        ps = random_slow_point(rng, n)
        W_s, W_f = rng.normal(size=(n, 5)), rng.normal(size=(n, 5))
        u_s, s_s, comp_s, e, _ = ref_slow(
            robot, PAPER, W=W_s if with_rbf else None, config=gains.slow_rbf(), **ps
        )
        # h_s of the fast law is evaluated at the slow torque (36)
        pf = random_fast_point(rng, robot, u_s, ps["q"], ps["dq"])
        hs = ref_hs(robot, ps["q"], ps["dq"], u_s)
        w = hs + rng.normal(scale=tau, size=n) if deta == "filtered" else None
        u_f, s_f, eta, comp_f, _, _ = ref_fast(
            robot, PAPER, ps["q"], ps["dq"], pf["theta"], pf["dtheta"], u_s,
            W=W_f if with_rbf else None, config=gains.fast_rbf(), w=w, tau=tau,
        )
        parts = [W_s.reshape(-1), W_f.reshape(-1)] if with_rbf else []
        parts += [] if w is None else [w]
        x = np.concatenate(parts) if parts else np.zeros(0)
        u = inputs(sys, **ps, theta=pf["theta"], dtheta=pf["dtheta"])
        y = sys.output(0.0, x, u)
        scale = np.max(np.abs(hs))  # eta = Z - h_s cancels terms of this size
        close(signals(sys, y, "u_s"), u_s)
        close(signals(sys, y, "s_s"), s_s)
        close(signals(sys, y, "e"), e)
        close(signals(sys, y, "u_f"), u_f, scale)
        close(signals(sys, y, "s_f"), s_f, scale * PAPER["A_f"])
        close(signals(sys, y, "eta"), eta, scale)
        close(signals(sys, y, "u"), u_s + u_f, scale)
        if with_rbf:
            MJ = robot.M(ps["q"]) + np.diag(robot.J)
            phi_s = hand_phi(e, ps["dqd"] - ps["dq"], PAPER_CENTRES, [3.0, 3.0])
            phi_f = hand_phi(eta, s_f - PAPER["A_f"] * eta, PAPER_CENTRES, [3.0, 3.0])
            close(signals(sys, y, "rbf_s"), comp_s, rbf_scale(W_s, phi_s, np.abs(MJ).sum(1)))
            close(signals(sys, y, "rbf_f"), comp_f, rbf_scale(W_f, phi_f, robot.J / robot.K))
        else:
            assert np.all(signals(sys, y, "rbf_s") == 0.0)
            assert np.all(signals(sys, y, "rbf_f") == 0.0)


def test_composite_signals_and_parameters(robot):
    sys = smc_controller(robot, rbf=True, deta="filtered")
    bases = ["qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta"]
    assert sys.input_labels == [f"{b}[{i}]" for b in bases for i in range(2)]
    outs = ["u", "u_s", "u_f", "s_s", "s_f", "eta", "rbf_s", "rbf_f", "e"]
    assert sys.output_labels == [f"{b}[{i}]" for b in outs for i in range(2)]
    assert sys.state_labels[:2] == ["W_s[0,0]", "W_s[0,1]"]
    assert sys.state_labels[10] == "W_f[0,0]"
    assert sys.state_labels[-2:] == ["hs_filt[0]", "hs_filt[1]"]
    keys = ["p", "K", "J", "scale", "A_s", "B_s", "eps_s", "sat_factor_s", "A_f", "eps_prime",
            "K_p", "K_d", "sat_factor_f", "T_s", "U_s", "gamma_s", "T_f", "U_f", "gamma_f",
            "tau_f", "sigma_s", "sigma_e_s", "sigma_f", "sigma_e_f"]
    assert list(sys.params) == [f"smc.{k}" for k in keys]
    # the robust adaptation options (beyond the paper) default to off
    assert all(np.all(sys.params[f"smc.{k}"] == 0.0)
               for k in ("sigma_s", "sigma_e_s", "sigma_f", "sigma_e_f"))
    plain = smc_controller(robot, rbf=False, deta="dZ", name="plain")
    assert plain.nstates == 0
    assert "plain.T_s" not in plain.params and "plain.tau_f" not in plain.params


def test_composite_uses_the_nominal_model(robot):
    sys = smc_controller(robot.perturbed(1.2, 1.2, 1.2))
    assert_allclose(sys.params["smc.scale"], [1.2, 1.2, 1.2])
    assert_allclose(smc_controller(robot).params["smc.scale"], [1.0, 1.0, 1.0])


def test_overrides_replace_gains(robot):
    sys = smc_controller(robot, rbf=False, eps_s=40.0, K_d=[0.1, 0.2], saturation="tanh")
    assert_allclose(sys.params["smc.eps_s"], [40.0, 40.0])
    assert_allclose(sys.params["smc.K_d"], [0.1, 0.2])
    assert sys.block.info["gains"].saturation == "tanh"


# -- parameters at simulation time -----------------------------------------------------


def test_params_override_changes_u_s_by_expected_amount(robot):
    rng = np.random.default_rng(40)
    sys = smc_controller(robot, rbf=False)
    p = random_slow_point(rng, 2)
    u = inputs(sys, **p, theta=p["q"], dtheta=p["dq"])
    x = rng.normal(size=2)
    y0 = sys.output(0.0, x, u)
    y1 = sys.output(0.0, x, u, params={"smc.eps_s": [40.0, 50.0]})
    s_s = signals(sys, y0, "s_s")
    MJ = robot.M(p["q"]) + np.diag(robot.J)
    expected = MJ @ (np.array([30.0, 40.0]) * np.arctan(s_s))
    close(signals(sys, y1, "u_s") - signals(sys, y0, "u_s"), expected, 1e3)
    close(signals(sys, y1, "s_s"), s_s)
    # python-control restores the defaults when no params are passed
    close(sys.output(0.0, x, u), y0)


def test_params_override_in_input_output_response(robot):
    """Constant inputs: W(t) = gamma s phi t exactly, with the overridden gamma."""
    rng = np.random.default_rng(35)
    sys = slow_smc(robot, **SLOW_GAINS, rbf=RBFConfig.paper_slow())
    p = random_slow_point(rng, 2)
    p["qd"] = p["q"] + rng.normal(scale=0.5, size=2)
    u = inputs(sys, **p)
    T = np.linspace(0.0, 0.01, 3)
    resp = ct.input_output_response(
        sys, T, np.tile(u[:, None], (1, T.size)), np.zeros(10),
        params={"slow_smc.gamma_s": [500.0, 700.0]},
    )
    e, de = p["qd"] - p["q"], p["dqd"] - p["dq"]
    s = 7.0 * e + de
    phi = hand_phi(e, de, PAPER_CENTRES, [3.0, 3.0])
    expected = (np.array([500.0, 700.0]) * s)[:, None] * phi * T[-1]
    assert_allclose(resp.states[:, -1], expected.reshape(-1), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize(
    ("key", "value", "match"),
    [("smc.eps_s", -1.0, "eps_s' must be positive"),
     ("smc.tau_f", 0.0, "tau_f' must be positive"),
     ("smc.A_s", [1.0, 2.0, 3.0], r"must have shape \(2,\)")],
)
def test_bad_param_override(robot, key, value, match):
    sys = smc_controller(robot, rbf=False)
    with pytest.raises(ValueError, match=match):
        sys.output(0.0, np.zeros(2), np.zeros(14), params={key: value})


# -- initial state ---------------------------------------------------------------------


def test_initial_state_starts_filter_on_the_manifold(robot):
    sys = smc_controller(robot, rbf=True, deta="filtered")
    qd, dqd, ddqd = paper_trajectory_74().evaluate(0.0)
    start = {"qd": qd, "dqd": dqd, "ddqd": ddqd, "q": 0.0, "dq": 0.0, "theta": 0.0,
             "dtheta": 0.0}
    x0 = initial_state(sys, start)
    u0 = inputs(sys, qd=qd, dqd=dqd, ddqd=ddqd, q=np.zeros(2), dq=np.zeros(2),
                theta=np.zeros(2), dtheta=np.zeros(2))
    u_s = signals(sys, sys.output(0.0, x0, u0), "u_s")
    close(x0[-2:], ref_hs(robot, np.zeros(2), np.zeros(2), u_s))
    # dw/dt = 0 at t = 0: no start-up kick, deta = dZ = 0
    close(sys.dynamics(0.0, x0, u0)[-2:], np.zeros(2), 1e3)
    y = sys.output(0.0, x0, u0)
    close(signals(sys, y, "s_f"), PAPER["A_f"] * signals(sys, y, "eta"), 1e5)
    W = np.arange(10.0).reshape(2, 5)
    assert_allclose(initial_state(sys, start, W_s=W)[:10], W.reshape(-1))
    fast = fast_smc(robot, **FAST_GAINS)
    xf = initial_state(fast, {"q": 0.1, "dq": 0.0, "theta": 0.0, "dtheta": 0.0, "u_s": 5.0})
    close(xf, ref_hs(robot, np.full(2, 0.1), np.zeros(2), np.full(2, 5.0)))
    assert initial_state(slow_smc(robot, **SLOW_GAINS), np.zeros(10)).shape == (0,)
    # the same start through the block's initializer hook (used by closed_loop_x0)
    assert_allclose(sys.block.info["initializer"](u0), x0, rtol=0, atol=0)
    assert "initializer" not in smc_controller(robot, deta="dZ").block.info
    # overridden gains change u_s and hence h_s(0)
    high = {"smc.eps_s": [40.0, 40.0]}
    x_high = sys.block.info["initializer"](u0, params=high)
    u_s_high = signals(sys, sys.output(0.0, x_high, u0, params=high), "u_s")
    close(x_high[-2:], ref_hs(robot, np.zeros(2), np.zeros(2), u_s_high))
    assert not np.allclose(x_high[-2:], x0[-2:])


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"inputs": {"q": 0.0}}, ValueError, "inputs lacks qd"),
        ({"inputs": np.zeros(3)}, ValueError, r"shape \(14,\)"),
        ({"inputs": np.zeros(14), "W_s": np.zeros(3)}, ValueError, "W_s must be finite"),
    ],
)
def test_initial_state_rejects_bad_arguments(robot, kwargs, exc, match):
    with pytest.raises(exc, match=match):
        initial_state(smc_controller(robot), **kwargs)


def test_initial_state_rejects_other_blocks(robot):
    with pytest.raises(TypeError, match="not an fjctl sliding-mode controller"):
        initial_state(plant(robot), np.zeros(6))


# -- validation ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"A_s": -1.0}, "A_s must be positive"),
        ({"B_s": np.nan}, "B_s must be positive and finite"),
        ({"eps_s": [1.0, 2.0, 3.0]}, "eps_s must be a scalar or have length 2"),
        ({"saturation": "arctan"}, "valid names are atan, tanh, sat, sigmoid, sign"),
        ({"saturation_factor": 0.0}, "saturation_factor must be positive"),
        ({"x0": np.zeros(3)}, r"x0 must be finite with shape \(0,\)"),
    ],
)
def test_slow_smc_rejects_bad_arguments(robot, kwargs, match):
    with pytest.raises(ValueError, match=match):
        slow_smc(robot, **{**SLOW_GAINS, **kwargs})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"A_f": 0.0}, "A_f must be positive"),
        ({"B_f": -250.0}, "B_f must be positive"),
        ({"K_d": np.inf}, "K_d must be positive and finite"),
        ({"deta": "exact"}, "deta must be one of 'dZ', 'filtered'"),
        ({"filter_time_constant": -1.0}, "filter_time_constant must be positive"),
        ({"saturation": "heaviside"}, "valid names are"),
    ],
)
def test_fast_smc_rejects_bad_arguments(robot, kwargs, match):
    with pytest.raises(ValueError, match=match):
        fast_smc(robot, **{**FAST_GAINS, **kwargs})


def test_type_errors(robot):
    with pytest.raises(TypeError, match="robot must be a FlexibleJointRobot"):
        slow_smc("robot", **SLOW_GAINS)
    with pytest.raises(TypeError, match="robot must be a FlexibleJointRobot"):
        smc_controller(None)
    with pytest.raises(TypeError, match="rbf must be None or an RBFConfig"):
        fast_smc(robot, **FAST_GAINS, rbf=True)
    with pytest.raises(TypeError, match="gains must be a PaperGains"):
        smc_controller(robot, gains={"A_s": 1.0})
    with pytest.raises(TypeError, match="unknown gain"):
        smc_controller(robot, A_z=1.0)


def test_composite_rejects_bad_gains(robot):
    with pytest.raises(ValueError, match="eps_s must be positive"):
        smc_controller(robot, eps_s=0.0)
    with pytest.raises(ValueError, match="A_f must be a scalar or have length 2"):
        smc_controller(robot, A_f=[1.0, 2.0, 3.0])
    with pytest.raises(ValueError, match="valid names are"):
        smc_controller(robot, saturation="atan2")


# -- gains and stability conditions ----------------------------------------------------


def test_paper_gains_are_section_7():
    g = GN.PAPER_GAINS
    for key, value in {**PAPER, "gamma_s": 2000.0, "gamma_f": 1.0, "U": 3.0,
                       "saturation_factor": 1.0}.items():
        assert float(getattr(g, key)) == value, key
    assert g.saturation == "atan"
    assert_allclose(g.centres, PAPER_CENTRES)
    assert g.slow_rbf() == RBFConfig.paper_slow()
    assert g.fast_rbf() == RBFConfig.paper_fast()
    assert_allclose(g.diagonal("A_f", 3), [400.0] * 3)
    assert g.replace(eps_s=40.0) == GN.PaperGains(eps_s=40.0)
    assert hash(g) == hash(GN.PaperGains())
    assert "eps_prime" in GN.gain_names()


@pytest.mark.parametrize(
    ("kwargs", "exc", "match"),
    [
        ({"A_s": -7.0}, ValueError, "A_s must be positive"),
        ({"gamma_f": np.nan}, ValueError, "gamma_f must be positive and finite"),
        ({"K_p": [[1.0]]}, ValueError, "K_p must be a scalar or a 1-D array"),
        ({"saturation": "relu"}, ValueError, "valid names are"),
        ({"centres": np.zeros((2, 2, 2))}, ValueError, "centres must have shape"),
    ],
)
def test_paper_gains_validation(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        GN.PaperGains(**kwargs)
    with pytest.raises(exc, match=match):
        GN.PAPER_GAINS.replace(**kwargs)


def test_gain_diagonal_errors():
    with pytest.raises(ValueError, match="unknown gain 'A_x'"):
        GN.PAPER_GAINS.diagonal("A_x", 2)
    with pytest.raises(ValueError, match="A_s must be a scalar or have length 3"):
        GN.PaperGains(A_s=[1.0, 2.0]).diagonal("A_s", 3)
    with pytest.raises(TypeError, match="unknown gain"):
        GN.PAPER_GAINS.replace(eps=1.0)


def test_stability_conditions_for_paper_gains(robot):
    report = GN.stability_conditions(GN.PAPER_GAINS, robot)
    print("\nStability conditions (51), (57)-(59), gains of Section 7, nominal arm:")
    print(report)
    # sigma_max(M^-1) = 1 / lambda_min(M); M depends on q_2 only: a fine grid of q_2
    grid = np.linspace(-np.pi, np.pi, 4001)
    bound = max(1.0 / np.linalg.eigvalsh(robot.M([0.0, a]))[0] for a in grid)
    assert_allclose(report.sigma_max_minv, bound, rtol=1e-4)
    # the margins by hand: diagonal gains, so lambda_min = sigma_max = the value
    a_f, b_f, b_s = 400.0, 250.0, 10.0
    assert_allclose(report.margins["51"], 2 * b_f * a_f - a_f**2 / 4, rtol=1e-12)
    assert_allclose(report.margins["57"], b_s * b_f * a_f**2 - bound**2, rtol=1e-9)
    assert_allclose(report.margins["58"], b_f**2 - a_f**2 / 4, rtol=1e-12)
    assert_allclose(report.margins["59"], 0.75 * b_f * a_f**3 - b_f**2 * a_f**2, rtol=1e-12)
    print("holds:", report.holds)
    assert report.holds == {"51": True, "57": True, "58": True, "59": True}
    assert report.all_hold


@pytest.mark.parametrize("seed", range(6))
def test_conditions_are_positive_definiteness_of_D(seed):
    """Each margin is the determinant of D1..D4, whose diagonals are positive."""
    rng = np.random.default_rng(seed)
    a_f, b_f, b_s = rng.uniform(1, 500, 2), rng.uniform(1, 500, 2), rng.uniform(1, 50, 2)
    sig = rng.uniform(0.1, 5)
    la, sa, lb, sb = a_f.min(), a_f.max(), b_f.min(), b_f.max()
    D = {
        "51": [[2 * lb, -sa / 2], [-sa / 2, la]],
        "57": [[b_s.min(), -sig / 2], [-sig / 2, lb * la**2 / 4]],
        "58": [[lb, -sa / 2], [-sa / 2, lb]],
        "59": [[0.75 * lb * la**2, sb * sa], [sb * sa, la]],
    }
    margins = {
        "51": GN.condition_51(a_f, b_f),
        "57": GN.condition_57(b_s, b_f, a_f, sig),
        "58": GN.condition_58(a_f, b_f),
        "59": GN.condition_59(a_f, b_f),
    }
    for key, mat in D.items():
        positive_definite = np.linalg.eigvalsh(np.array(mat))[0] > 0
        assert positive_definite == (margins[key] > 0), key


def test_stability_conditions_arguments(robot):
    with pytest.raises(ValueError, match="exactly one of robot and sigma_max_minv"):
        GN.stability_conditions(GN.PAPER_GAINS)
    with pytest.raises(ValueError, match="sigma_max_minv must be positive"):
        GN.stability_conditions(GN.PAPER_GAINS, sigma_max_minv=-1.0)
    low = GN.stability_conditions(GN.PaperGains(B_f=10.0), sigma_max_minv=1.0)
    assert not low.holds["58"] and not low.all_hold
    with pytest.raises(ValueError, match=r"q must have shape \(N, 2\)"):
        GN.inverse_mass_bound(robot, np.zeros(2))
    q = np.array([[0.0, 0.0], [0.0, np.pi]])
    expected = max(1.0 / np.linalg.eigvalsh(robot.M(c))[0] for c in q)
    assert_allclose(GN.inverse_mass_bound(robot, q), expected, rtol=1e-12)


def test_printed_fast_gains_of_27(robot):
    q = np.array([0.3, -0.7])
    eps_prime, K_p, K_d = GN.printed_fast_gains(robot, q, 400.0, 250.0, 10.0)
    jmu = robot.J / robot.K
    assert_allclose(eps_prime, jmu * 10.0, rtol=1e-12)
    assert_allclose(K_d, jmu * 650.0, rtol=1e-12)
    Minv = np.linalg.inv(robot.M(q))
    expected = np.diag(jmu * 250.0 * 400.0) - np.diag(robot.J) @ (Minv + np.diag(1 / robot.J))
    assert_allclose(K_p, expected, rtol=1e-12, atol=1e-14)
    # with Section 7's numbers, J mu B_f A_f = I and K_p = -J M^-1 (negative definite)
    assert_allclose(K_p, -np.diag(robot.J) @ Minv, rtol=1e-9, atol=1e-14)
    assert np.all(np.linalg.eigvals(K_p).real < 0)


# -- closed loop -----------------------------------------------------------------------


def test_closed_loop_tracking_error_decreases(robot):
    """Perturbed plant (20 %), plain SMC, 0.5 s: the error shrinks, no start-up spike."""
    traj = paper_trajectory_74()
    ctrl = smc_controller(robot, rbf=False, deta="filtered")
    loop = ct.interconnect(
        [reference_system(traj), ctrl, plant(robot.perturbed(1.2, 1.2, 1.2))],
        inputs=[f"d_link[{i}]" for i in range(2)] + [f"d_motor[{i}]" for i in range(2)],
        outputs=["e[0]", "e[1]", "u[0]", "u[1]"],
        check_unused=False,
    )
    qd, dqd, ddqd = traj.evaluate(0.0)
    x_ctrl = initial_state(ctrl, {"qd": qd, "dqd": dqd, "ddqd": ddqd, "q": 0.0, "dq": 0.0,
                                  "theta": 0.0, "dtheta": 0.0})
    T = np.linspace(0.0, 0.5, 251)
    resp = ct.input_output_response(
        loop, T, 0.0, np.concatenate([x_ctrl, np.zeros(8)]), solve_ivp_method="LSODA",
        solve_ivp_kwargs={"rtol": 1e-6, "atol": 1e-8},
    )
    e = np.abs(resp.outputs[:2])
    early, late = e[:, T <= 0.05].max(axis=1), e[:, T >= 0.4].max(axis=1)
    assert np.all(late < 0.5 * early), (early, late)
    assert np.abs(resp.outputs[2:]).max() < 1e3


def test_inverse_mass_bound_reaches_the_supremum_of_the_three_link_arm():
    # An independent search: multi-start Nelder-Mead on lambda_min(M(q)) from
    # a coarse grid.  The default bound must reach its optimum (random draws
    # alone fell short by 0.3 %), and can never exceed it by more than the
    # two searches' tolerances.
    from scipy.optimize import minimize

    arm = three_link_arm()

    def lam(q):
        return float(np.linalg.eigvalsh(arm.M(np.clip(q, -np.pi, np.pi)))[0])

    grid = np.linspace(-np.pi, np.pi, 7)
    starts = np.array(np.meshgrid(grid, grid, grid)).reshape(3, -1).T
    best = min(lam(s) for s in starts)
    best_start = starts[np.argmin([lam(s) for s in starts])]
    best = min(best, minimize(lam, best_start, method="Nelder-Mead",
                              options={"xatol": 1e-10, "fatol": 1e-14}).fun)
    assert_allclose(GN.inverse_mass_bound(arm), 1.0 / best, rtol=1e-7)
