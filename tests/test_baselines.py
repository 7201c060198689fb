"""Baseline controllers of Section 7.3: SMC + DO and SPC + FFC."""

from __future__ import annotations

import numpy as np
import pytest

import fjctl
from fjctl.baselines import smc_do_controller, spc_ffc_controller, spc_ffc_default_gains
from fjctl.closedloop import closed_loop, signal, simulate
from fjctl.signals import disturbance_pulse

ROBOT = fjctl.models.paper_two_link()


def test_spc_ffc_output_is_feedforward_plus_pd_plus_fast_damping():
    sys = spc_ffc_controller(ROBOT)
    gains = spc_ffc_default_gains(ROBOT)
    rng = np.random.default_rng(4)
    qd, dqd, ddqd, q, dq, th, dth = rng.uniform(-1, 1, (7, 2))
    u = sys.output(0.0, [], np.concatenate([qd, dqd, ddqd, q, dq, th, dth]))
    # the printed structure, typed independently
    ff = (ROBOT.M(qd) + np.diag(ROBOT.J)) @ ddqd + ROBOT.C(qd, dqd) @ dqd + ROBOT.G(qd)
    u_s = ff + gains["K_P"] * (qd - q) + gains["K_D"] * (dqd - dq)
    u_f = gains["K_v"] * (dq - dth)
    np.testing.assert_allclose(u[:2], u_s + u_f, rtol=1e-12)
    np.testing.assert_allclose(u[2:4], u_s, rtol=1e-12)
    np.testing.assert_allclose(u[4:6], u_f, rtol=1e-12)


def test_default_fast_damping_gives_damping_ratio_0_7():
    gains = spc_ffc_default_gains(ROBOT)
    m0 = ROBOT.M(np.zeros(2))
    omega = np.sqrt(ROBOT.K * (np.diag(np.linalg.inv(m0)) + 1 / ROBOT.J))
    np.testing.assert_allclose(gains["K_v"] / (2 * ROBOT.J * omega), 0.7, rtol=1e-12)


def test_momentum_observer_rate_equals_its_definition():
    sys = smc_do_controller(ROBOT, deta="dZ")
    rng = np.random.default_rng(5)
    u_in = rng.uniform(-1, 1, 14)
    sigma = rng.uniform(-1, 1, 2)
    q, dq = u_in[6:8], u_in[8:10]
    y = sys.output(0.0, sigma, u_in)
    torque, d_hat = y[:2], y[12:14]
    mass_j = ROBOT.M(q) + np.diag(ROBOT.J)
    np.testing.assert_allclose(d_hat, 50.0 * (mass_j @ dq - sigma), rtol=1e-12)
    dsigma = sys.dynamics(0.0, sigma, u_in)
    expected = torque + ROBOT.C(q, dq).T @ dq - ROBOT.G(q) + d_hat
    np.testing.assert_allclose(dsigma, expected, rtol=1e-11, atol=1e-11)


def test_observer_estimates_a_link_disturbance_and_spc_ffc_tracks_worse():
    dist = {"link": 15.0, "motor": 0.0, "t_on": 0.6, "t_off": 1.2}
    do = simulate(closed_loop(ROBOT, smc_do_controller(ROBOT),
                              disturbance=disturbance_pulse(2, **dist)), 1.2)
    d_hat = signal(do, "d_hat")
    # 0.3 s into the pulse (15 observer time constants) the estimate is
    # within 20 % of the 15 N m link torque (the flexible plant is not the
    # rigid model the observer assumes, hence the margin)
    k = np.searchsorted(do.time, 0.9)
    np.testing.assert_allclose(d_hat[:, k], 15.0, rtol=0.2)
    spc = simulate(closed_loop(ROBOT, spc_ffc_controller(ROBOT),
                               disturbance=disturbance_pulse(2, **dist)), 1.2)
    late = do.time >= 0.6
    rms_do = np.sqrt(np.mean((signal(do, "qd") - signal(do, "q"))[:, late] ** 2, axis=1))
    rms_spc = np.sqrt(np.mean((signal(spc, "qd") - signal(spc, "q"))[:, late] ** 2, axis=1))
    assert np.all(rms_do < rms_spc), (rms_do, rms_spc)


@pytest.mark.parametrize(
    ("factory", "kwargs", "match"),
    [
        (smc_do_controller, {"observer_gain": -1.0}, "observer_gain"),
        (smc_do_controller, {"deta": "bogus"}, "deta"),
        (spc_ffc_controller, {"K_P": [1.0, 0.0]}, "K_P"),
        (spc_ffc_controller, {"K_v": np.nan}, "K_v"),
    ],
)
def test_bad_gains_are_named(factory, kwargs, match):
    with pytest.raises(ValueError, match=match):
        factory(ROBOT, **kwargs)
