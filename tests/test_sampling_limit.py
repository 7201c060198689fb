"""The largest stable sampling period (fjctl.digital.stability).

The semi-analytic loop matrix (the plant sampled through ``expm`` of its
Jacobians, the controller linearised from its kernels) is checked against
an independent linearisation, the finite-difference Jacobian of the whole
nonlinear sampled loop as python-control steps it, and the limit is
cross-checked by simulating the nonlinear loop on both sides of it.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import fjctl
from fjctl.digital.stability import (
    SamplingPeriodWarning,
    check_sampling_period,
    equilibrium,
    sampled_loop_matrix,
    sampling_limit,
    spectral_radius,
)
from fjctl.reference import polynomial

ROBOT = fjctl.models.paper_two_link()
Q_STAR = np.array([0.3, -0.2])


def _at_rest_loop(Ts: float, controller_kw: dict) -> tuple:
    """The nonlinear sampled loop on a constant reference q*, its state at rest, block offsets."""
    x_plant, _ = equilibrium(ROBOT, Q_STAR)
    ctrl = fjctl.smc_controller(ROBOT, dt=Ts, **controller_kw)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingPeriodWarning)
        loop = fjctl.closed_loop(ROBOT, ctrl, plant=fjctl.plant(ROBOT, dt=Ts, x0=x_plant),
                                 reference=polynomial(Q_STAR[:, None]), dt=Ts)
    names = [s.name for s in loop.syslist]
    offset = {s.name: sum(b.nstates for b in loop.syslist[:names.index(s.name)])
              for s in loop.syslist}
    return loop, fjctl.closed_loop_x0(loop), offset


def _loop_jacobian(loop, x: np.ndarray, params: dict) -> np.ndarray:
    """Central differences of python-control's discrete loop map x[k+1] = F(x[k])."""
    loop._update_params(params)
    h = np.cbrt(np.finfo(float).eps) * np.maximum(np.abs(x), 1e-2)
    cols = []
    for j in range(x.size):
        hi, lo = x.copy(), x.copy()
        hi[j] += h[j]
        lo[j] -= h[j]
        cols.append((loop._rhs(0.0, hi, np.zeros(0)) - loop._rhs(0.0, lo, np.zeros(0)))
                    / (2 * h[j]))
    return np.column_stack(cols)


@pytest.mark.parametrize("Ts", [1e-4, 2.8e-4])
def test_loop_matrix_matches_the_nonlinear_sampled_loop_linearised(Ts):
    semi_analytic = sampled_loop_matrix(fjctl.smc_controller(ROBOT, rbf=False, dt=Ts), Ts,
                                         q_star=Q_STAR)
    loop, x_rest, offset = _at_rest_loop(Ts, {"rbf": False})
    # the analysis' equilibrium is one of the nonlinear loop (python-control's steps)
    step = loop._rhs(0.0, x_rest, np.zeros(0))
    assert np.max(np.abs(step - x_rest)) < 1e-9 * max(1.0, np.abs(x_rest).max())
    n, nc = ROBOT.n, loop.syslist[[s.name for s in loop.syslist].index("smc")].nstates
    order = list(range(offset["plant"], offset["plant"] + 4 * n)) + \
        list(range(offset["smc"], offset["smc"] + nc))
    independent = _loop_jacobian(loop, x_rest, {})[np.ix_(order, order)]
    assert spectral_radius(semi_analytic)[0] == pytest.approx(
        spectral_radius(independent)[0], rel=1e-5)
    assert np.sort(np.abs(np.linalg.eigvals(semi_analytic))) == pytest.approx(
        np.sort(np.abs(np.linalg.eigvals(independent))), rel=1e-4, abs=1e-6)


def test_rbf_weights_give_neutral_modes_the_torque_cannot_see():
    # each joint's row of W (m entries) reaches the torque as one number
    ctrl = fjctl.smc_controller(ROBOT, rbf=True, dt=1e-4)
    _, neutral = spectral_radius(sampled_loop_matrix(ctrl, 1e-4))
    m_s = fjctl.gains.PAPER_GAINS.slow_rbf().nodes
    m_f = fjctl.gains.PAPER_GAINS.fast_rbf().nodes
    assert neutral == ROBOT.n * (m_s - 1) + ROBOT.n * (m_f - 1)
    _, none = spectral_radius(sampled_loop_matrix(fjctl.smc_controller(ROBOT, rbf=False), 1e-4))
    assert none == 0


@pytest.fixture(scope="module")
def smc_limit():
    return sampling_limit(fjctl.smc_controller(ROBOT, rbf=False), q_star=Q_STAR)


def test_paper_gains_need_a_fraction_of_a_millisecond(smc_limit):
    # the fast subsystem's pole near -6,500 1/s: a limit of a few tenths of a ms
    assert 1e-4 < smc_limit.Ts_max < 5e-4
    assert smc_limit.spectral_radius < 1.0
    ctrl = fjctl.smc_controller(ROBOT, rbf=False)
    above = spectral_radius(sampled_loop_matrix(ctrl, smc_limit.Ts_max * 1.01, q_star=Q_STAR))[0]
    assert above >= 1.0
    # a one-sample computational delay roughly halves it
    delayed = sampling_limit(fjctl.smc_controller(ROBOT, rbf=False, dt=1e-4, delay=True),
                             q_star=Q_STAR)
    assert 0.3 * smc_limit.Ts_max < delayed.Ts_max < 0.8 * smc_limit.Ts_max


@pytest.mark.parametrize("factor, stable", [(0.8, True), (1.25, False)])
def test_the_nonlinear_sampled_loop_agrees_with_the_limit(smc_limit, factor, stable):
    Ts = smc_limit.Ts_max * factor
    loop, x_rest, offset = _at_rest_loop(Ts, {"rbf": False})
    n, p0 = ROBOT.n, offset["plant"]
    kick = x_rest.copy()
    kick[p0 + 3 * n] += 1.0  # a motor-speed kick of 1 rad/s
    steps = int(round(0.03 / Ts))
    try:
        resp = fjctl.simulate(loop, steps * Ts, kick, fused=False)
        deviation = np.abs(resp.states[p0:p0 + 4 * n] - x_rest[p0:p0 + 4 * n, None]).max(axis=0)
        grew = bool(deviation[-1] > deviation[0])
    except fjctl.SimulationError:
        grew = True
    assert grew is (not stable)


def test_closed_loop_warns_beyond_the_limit():
    with pytest.warns(SamplingPeriodWarning, match="largest stable period is about 0.3"):
        fjctl.closed_loop(ROBOT, fjctl.smc_controller(ROBOT, rbf=False, dt=1e-3), dt=1e-3)
    with warnings.catch_warnings():
        warnings.simplefilter("error", SamplingPeriodWarning)
        fjctl.closed_loop(ROBOT, fjctl.smc_controller(ROBOT, rbf=False, dt=1e-4), dt=1e-4)
    assert check_sampling_period(object(), 1e-4) is None  # not an fjctl controller


def test_a_loop_unstable_at_rest_has_no_stable_period():
    # a slow-law gain B_s a thousand times the paper's: the rigid-body design
    # outruns the elastic joints, and no sampling period can help, the
    # continuous loop is unstable too (B_s s_s is linear: no boundary layer)
    options = {"rbf": False, "B_s": 1e4}
    none = sampling_limit(fjctl.smc_controller(ROBOT, **options), q_star=Q_STAR)
    assert none.Ts_max == 0.0 and none.spectral_radius > 1.0
    assert "so is the continuous loop" in none.summary()
    # and the nonlinear loop leaves its rest from a tiny kick at a short period
    loop, x_rest, offset = _at_rest_loop(5e-5, options)
    p0 = offset["plant"]
    kick = x_rest.copy()
    kick[p0 + 3 * ROBOT.n] += 1e-6
    try:
        resp = fjctl.simulate(loop, 0.05, kick, fused=False)
        deviation = np.abs(resp.states[p0:p0 + 4 * ROBOT.n] - x_rest[p0:p0 + 4 * ROBOT.n, None])
        assert deviation.max(axis=0)[-1] > 30 * 1e-6
    except fjctl.SimulationError as exc:
        assert "diverging" in str(exc)


def test_bad_arguments():
    ctrl = fjctl.smc_controller(ROBOT, rbf=False)
    with pytest.raises(ValueError, match="Ts must be a positive"):
        sampled_loop_matrix(ctrl, -1e-4)
    with pytest.raises(ValueError, match="0 < Ts_min < Ts_max"):
        sampling_limit(ctrl, Ts_min=1e-3, Ts_max=1e-4)
    with pytest.raises(ValueError, match="q_star must have shape"):
        sampled_loop_matrix(ctrl, 1e-4, q_star=[0.1])
    with pytest.raises(ValueError, match="that a full-state loop does not provide"):
        sampled_loop_matrix(fjctl.plant(ROBOT), 1e-4)
    import control as ct

    with pytest.raises(TypeError, match="made by an fjctl factory"):
        sampled_loop_matrix(ct.ss([[-1.0]], [[1.0]], [[1.0]], [[0.0]]), 1e-4, robot=ROBOT)
