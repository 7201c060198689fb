"""The EKF consistency monitor: the normalised innovation squared against chi-square bounds."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import fjctl
from fjctl.consistency import InconsistencyWarning, innovation_consistency
from fjctl.digital.ekf import discrete_ekf
from fjctl.ekf import covariance_matrix
from fjctl.signals import measurement_noise

TS = 1e-4
AMPLITUDE, VELOCITY_AMPLITUDE = 1e-3, 1e-2
#: the true covariance of the uniform measurement noise, a^2 / 3 per entry
R_TRUE = np.diag([AMPLITUDE**2 / 3] * 2 + [VELOCITY_AMPLITUDE**2 / 3] * 2)


#: Time between the continuous noise's independent draws (its default 1 kHz).
PERIOD = 1e-3


def _loop(plant_scale: float = 1.0, q: float = 1e-9, dt: float = TS):
    """A slow filter (Q = q I) that knows the noise: the discrete one at ``dt``
    with R_TRUE per sample, or (``dt = 0``) the continuous one with the density
    R_TRUE * PERIOD of a reading every PERIOD."""
    robot = fjctl.models.paper_two_link()
    plant = robot if plant_scale == 1.0 else robot.perturbed(plant_scale, plant_scale,
                                                             plant_scale)
    if dt:
        est = discrete_ekf(robot, "new", "exact", dt=dt, Q=q * np.eye(8), R=R_TRUE)
        timing = {"dt": dt, "rate": 1 / dt}
    else:
        est = fjctl.ekf(robot, "new", "exact", Q=q * np.eye(8), R=R_TRUE * PERIOD)
        timing = {}
    noise = measurement_noise(robot.n, AMPLITUDE, velocity_amplitude=VELOCITY_AMPLITUDE,
                              duration=2.0, seed=3, **timing)
    return fjctl.closed_loop(robot, plant=plant, estimator=est, noise=noise, dt=dt)


def _simulated(loop):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        resp = fjctl.simulate(loop, 0.6)
    return loop, resp, caught


def _assert_nis_is_computed_independently(loop, resp, rng):
    # nu = y - H x, S = H P H^T + R_TRUE at the filter's states, y = theta + noise
    # (R_TRUE is the discrete R, and the continuous R / PERIOD)
    c = innovation_consistency(resp, loop)
    labels, out = list(resp.state_labels), list(resp.output_labels)
    start = labels.index("ekf_xhat[0]")
    for k in rng.integers(0, resp.time.size, 8):
        x = resp.states[start: start + 8, k]
        P = covariance_matrix(resp.states[start + 8: start + 44, k], 8)
        y = np.array([resp.outputs[out.index(f"{s}[{i}]"), k] + resp.outputs[
            out.index(f"n_{s}[{i}]"), k] for s in ("theta", "dtheta") for i in range(2)])
        nu = y - x[4:]
        S = P[4:, 4:] + R_TRUE
        assert c.nis[k] == pytest.approx(float(nu @ np.linalg.inv(S) @ nu), rel=1e-9)


@pytest.fixture(scope="module")
def nominal():
    return _simulated(_loop())


def test_a_filter_that_knows_the_noise_has_nis_near_its_degrees_of_freedom(nominal):
    # nominal plant, R the noise's own covariance: E[NIS] = ny = 4 (chi-square mean),
    # whatever the noise's distribution
    loop, resp, caught = nominal
    c = innovation_consistency(resp, loop)
    assert c.degrees == 4
    assert abs(np.mean(c.nis[100:]) - 4.0) < 0.4
    assert c.inconsistent_time < 0.02
    assert not [w for w in caught if issubclass(w.category, InconsistencyWarning)]
    assert resp.consistency["ekf"]["inconsistent_time_s"] == c.inconsistent_time


def test_nis_equals_an_independent_computation(nominal):
    # nu = y - H x^-, S = H P^- H^T + R at the filter's states, y = theta + noise
    _assert_nis_is_computed_independently(*nominal[:2], np.random.default_rng(0))


def test_the_window_average_and_its_bounds(nominal):
    from scipy.stats import chi2

    loop, resp, _ = nominal
    c = innovation_consistency(resp, loop, window=50, alpha=0.05)
    assert np.all(np.isnan(c.average[:49]))
    for k in (49, 300, c.nis.size - 1):
        assert c.average[k] == pytest.approx(np.mean(c.nis[k - 49: k + 1]), rel=1e-12)
    low, high = c.bounds
    assert low == pytest.approx(chi2.ppf(0.025, 200) / 50, rel=1e-12)
    assert high == pytest.approx(chi2.ppf(0.975, 200) / 50, rel=1e-12)


def test_a_model_error_the_filter_does_not_cover_is_warned_of():
    # a 20 % heavier arm and a Q that claims a perfect model: innovations far
    # beyond S, for most of the run
    loop = _loop(plant_scale=1.2)
    with pytest.warns(InconsistencyWarning, match=r"EKF 'ekf'.*inconsistent"):
        resp = fjctl.simulate(loop, 0.3)
    record = resp.consistency["ekf"]
    assert record["fraction_high"] > 0.5 and record["overconfident_time_s"] > 0.1


def test_a_pessimistic_filter_is_recorded_not_warned_of():
    # R a hundred times the noise's covariance: NIS far below the interval
    robot = fjctl.models.paper_two_link()
    est = discrete_ekf(robot, "new", "exact", dt=TS, Q=1e-9 * np.eye(8), R=100 * R_TRUE)
    noise = measurement_noise(robot.n, AMPLITUDE, velocity_amplitude=VELOCITY_AMPLITUDE,
                              duration=2.0, seed=3, dt=TS, rate=1 / TS)
    loop = fjctl.closed_loop(robot, estimator=est, noise=noise, dt=TS)
    with warnings.catch_warnings():
        warnings.simplefilter("error", InconsistencyWarning)
        resp = fjctl.simulate(loop, 0.2)
    record = resp.consistency["ekf"]
    assert record["fraction_low"] > 0.9 and record["overconfident_time_s"] == 0.0


def test_bad_arguments_are_named(nominal):
    loop, resp, _ = nominal
    with pytest.raises(ValueError, match="window"):
        innovation_consistency(resp, loop, window=0)
    with pytest.raises(ValueError, match="alpha"):
        innovation_consistency(resp, loop, alpha=1.5)
    with pytest.raises(ValueError, match="no EKF 'kf'"):
        innovation_consistency(resp, loop, "kf")
    robot = fjctl.models.paper_two_link()
    plain = fjctl.closed_loop(robot, dt=TS)
    with pytest.raises(ValueError, match="name the EKF"):
        innovation_consistency(fjctl.simulate(plain, 0.001), plain)


@pytest.mark.parametrize(("sensors", "extra_var"), [
    ("motor+link", AMPLITUDE**2 / 3), ("motor+torque", 0.1**2 / 3)])
def test_a_filter_with_another_measurement_model_has_nis_near_its_degrees(sensors, extra_var):
    # the monitor uses the filter's own H (fjctl.sensors): with link encoders or
    # torque sensors that know their noise, E[NIS] = ny = 6, within 10 % as above
    robot = fjctl.models.paper_two_link()
    R = np.diag(list(np.diag(R_TRUE)) + [extra_var] * 2)
    est = discrete_ekf(robot, "new", "exact", dt=TS, Q=1e-9 * np.eye(8), R=R, sensors=sensors)
    noise = measurement_noise(robot.n, AMPLITUDE, velocity_amplitude=VELOCITY_AMPLITUDE,
                              duration=2.0, seed=3, dt=TS, rate=1 / TS,
                              link_amplitude=AMPLITUDE if sensors == "motor+link" else None,
                              torque_amplitude=0.1 if sensors == "motor+torque" else None)
    loop = fjctl.closed_loop(robot, plant=robot, estimator=est, noise=noise, dt=TS)
    resp = fjctl.simulate(loop, 0.6)
    c = innovation_consistency(resp, loop)
    assert c.degrees == 6
    assert abs(np.mean(c.nis[100:]) - 6.0) < 0.6


# -- the continuous EKF: judged at its sensor's readings ---------------------------------

@pytest.fixture(scope="module")
def continuous():
    return _simulated(_loop(dt=0.0))


def test_a_continuous_filter_that_knows_the_noise_has_nis_near_its_degrees(continuous):
    # at each reading the noise is a fresh draw of covariance R_TRUE = R / PERIOD,
    # and the slow filter's estimate has hardly seen it: E[NIS] = ny = 4
    loop, resp, caught = continuous
    c = innovation_consistency(resp, loop)
    assert c.reading == "continuous" and c.period == PERIOD and c.degrees == 4
    assert c.nis.size == 601  # the readings 0, 1 ms, ..., 0.6 s
    assert abs(np.mean(c.nis[100:]) - 4.0) < 0.4
    assert c.overconfident_time == 0.0
    assert not [w for w in caught if issubclass(w.category, InconsistencyWarning)]
    assert resp.consistency["ekf"]["reading"] == "continuous"


def test_continuous_nis_equals_an_independent_computation(continuous):
    # at a reading: S = H P H^T + R / PERIOD (the default 1 kHz records every reading)
    _assert_nis_is_computed_independently(*continuous[:2], np.random.default_rng(1))


def test_a_continuous_filter_with_a_model_error_is_warned_of():
    loop = _loop(plant_scale=1.2, dt=0.0)
    with pytest.warns(InconsistencyWarning, match=r"EKF 'ekf'.*inconsistent"):
        resp = fjctl.simulate(loop, 0.3)
    record = resp.consistency["ekf"]
    assert record["fraction_high"] > 0.5 and record["overconfident_time_s"] > 0.1


def test_a_continuous_filter_recorded_off_its_readings(continuous):
    loop, _, _ = continuous
    off = fjctl.simulate(loop, np.linspace(0.0, 0.01, 7) + 3e-4)  # no multiple of 1 ms
    assert "ekf" not in off.consistency
    with pytest.raises(ValueError, match="readings"):
        innovation_consistency(off, loop)
    with pytest.raises(ValueError, match="sensor_period"):
        innovation_consistency(off, loop, sensor_period=0.0)
    # every second reading of a coarser record is judged, at its own spacing
    coarse = fjctl.simulate(loop, np.linspace(0.0, 0.2, 101))
    c = innovation_consistency(coarse, loop)
    assert c.nis.size == 101 and c.time[1] == pytest.approx(2e-3)


def test_the_section_7_continuous_filter_is_quiet_and_a_tight_q_is_warned_of():
    from fjctl.ekf import covariances
    from fjctl.scenario import TrackingScenario

    scenario = TrackingScenario(controller="smc_rbf_ekf", Ts=0.0, horizon=2.0, t_on=1.0,
                                disturbance_duration=0.5, ekf_covariances="physical")
    loop, x0, _ = scenario.build()
    with warnings.catch_warnings():
        warnings.simplefilter("error", InconsistencyWarning)
        resp = fjctl.simulate(loop, 2.0, x0)
    record = resp.consistency["ekf"]
    assert record["overconfident_time_s"] == 0.0 and record["fraction_low"] > 0.9
    tight = 1e-6 * np.asarray(covariances(fjctl.models.paper_two_link(), "new")["Q"])
    with pytest.warns(InconsistencyWarning, match="EKF 'ekf'"):
        resp = fjctl.simulate(loop, 2.0, x0, params={"ekf.Q": tight})
    assert resp.consistency["ekf"]["overconfident_time_s"] > 0.5
