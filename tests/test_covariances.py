"""The EKF covariances from the physics (fjctl.ekf.covariances) and the presets of the filters."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import quad_vec
from scipy.linalg import expm

import fjctl
from fjctl.consistency import InconsistencyWarning
from fjctl.digital.ekf import discrete_ekf
from fjctl.ekf import (
    LINK_INERTIA_ERROR,
    LINK_TORQUE_NOISE,
    MOTOR_INERTIA_ERROR,
    MOTOR_TORQUE_NOISE,
    PAPER_COVARIANCES,
    SENSOR_NOISE_AMPLITUDE,
    SENSOR_PERIOD,
    SENSOR_VELOCITY_STD,
    STATE_NOISE_FLOOR,
    STIFFNESS_ERROR,
    TORQUE_CORRELATION_TIME,
    covariance_matrix,
    covariances,
    ekf,
    new_state_map,
    typical_magnitudes,
)
from fjctl.reference import paper_trajectory_74, sinusoid

N = 2
M4 = 4 * N
TS = 1e-4

#: Only the errors named, everything else (and the floor) zero.
NONE = {"inertia_error": 0.0, "stiffness_error": 0.0, "coriolis_error": 0.0,
        "gravity_error": 0.0, "torque_noise": 0.0, "floor": 0.0}


@pytest.fixture(scope="module")
def robot():
    return fjctl.models.paper_two_link()


@pytest.fixture(scope="module")
def mag(robot):
    return typical_magnitudes(robot)


def _rest_jacobian(robot, mag):
    """The model (39) linearised at rest at the trajectory's mean configuration."""
    q = mag["configuration"]
    g = robot.G(q)
    x = np.concatenate([q, np.zeros(N), q + g / robot.K, np.zeros(N)])
    return robot.jacobian(x, g, "conventional")


# -- the magnitudes -----------------------------------------------------------------------


def test_typical_magnitudes_of_trajectory_74(robot, mag):
    # (74): amplitude 1 / (5 pi) rad at 5 pi rad/s on both joints
    a, w = 1.0 / (5.0 * np.pi), 5.0 * np.pi
    assert_allclose(mag["position"], a, rtol=1e-3)
    assert_allclose(mag["velocity"], a * w, rtol=1e-3)
    assert_allclose(mag["link_acceleration"], a * w * w, rtol=1e-3)
    # the spring torque is the links' inverse dynamics, about M(0) ddq_d (the
    # phases of (74) differ by pi / 42, so both links nearly in step)
    bound = np.abs(robot.M(np.zeros(N))).sum(axis=1) * a * w * w
    assert np.all(mag["spring_torque"] < 1.05 * bound)
    assert np.all(mag["spring_torque"] > 0.9 * bound)
    # a sinusoid: the rate is omega times the torque, the correlation time 1 / omega
    assert_allclose(mag["spring_torque_rate"], w * mag["spring_torque"], rtol=2e-2)
    assert_allclose(mag["correlation_time"], 1.0 / w, rtol=2e-2)


def test_typical_magnitudes_of_a_still_arm_and_bad_trajectories(robot):
    still = typical_magnitudes(robot, sinusoid(np.zeros(N), omega=1.0))
    assert_array_equal(still["spring_torque"], np.zeros(N))  # G(0) = 0
    assert_array_equal(still["correlation_time"], np.ones(N))  # at most the 1 s window
    with pytest.raises(ValueError, match="trajectory must have 2 joints"):
        typical_magnitudes(robot, sinusoid(np.ones(3), omega=1.0))
    with pytest.raises(TypeError, match="trajectory must be a fjctl.reference.Trajectory"):
        typical_magnitudes(robot, "74")


# -- analytic properties of Q, R, P0 ------------------------------------------------------------


@pytest.mark.parametrize("state", ["conventional", "new"])
@pytest.mark.parametrize("ts", [None, TS, 1e-3])
def test_symmetric_positive_definite(robot, state, ts):
    cov = covariances(robot, state, ts=ts)
    assert cov["Q"].shape == cov["P0"].shape == (M4, M4) and cov["R"].shape == (2 * N, 2 * N)
    for key in ("Q", "R", "P0"):
        A = cov[key]
        assert_array_equal(A, A.T)
        # positive definite, compared in the units of angles (Z is K times one)
        scale = np.r_[robot.K, robot.K, np.ones(2 * N)] if state == "new" and key != "R" \
            else np.ones(A.shape[0])
        np.linalg.cholesky(A / np.outer(scale, scale))
    # the filters take them as they are
    est = ekf(robot, state, dt=ts or 0.0, **cov)
    assert_array_equal(est.params["ekf.Q"], cov["Q"])


@pytest.mark.parametrize("ts", [None, TS])
def test_new_state_is_the_conventional_one_through_T(robot, ts):
    conv = covariances(robot, "conventional", ts=ts)
    new = covariances(robot, "new", ts=ts)
    T = new_state_map(robot)
    for key in ("Q", "P0"):
        expected = T @ conv[key] @ T.T
        assert_allclose(new[key], expected, rtol=1e-12, atol=1e-12 * np.abs(expected).max())
    assert_array_equal(new["R"], conv["R"])
    # T is the map of robot.conventional_to_new
    x = np.arange(1.0, M4 + 1.0)
    assert_allclose(T @ x, robot.conventional_to_new(x), rtol=1e-15)


def test_zero_uncertainty_leaves_only_the_torque_noise(robot, mag):
    cov = covariances(robot, "conventional", inertia_error=0.0, stiffness_error=0.0,
                      coriolis_error=0.0, gravity_error=0.0, floor=0.0)
    Minv = np.linalg.inv(robot.M(mag["configuration"]))
    tau = TORQUE_CORRELATION_TIME
    expected = np.zeros((M4, M4))
    expected[N : 2 * N, N : 2 * N] = 2.0 * tau * LINK_TORQUE_NOISE**2 * Minv @ Minv.T
    expected[3 * N :, 3 * N :] = 2.0 * tau * MOTOR_TORQUE_NOISE**2 * np.diag(1.0 / robot.J**2)
    assert_allclose(cov["Q"], expected, rtol=1e-12, atol=0)
    # and nothing at all without noise but the floor
    floor_only = covariances(robot, "conventional", **{**NONE, "floor": STATE_NOISE_FLOOR})
    assert_array_equal(floor_only["Q"], STATE_NOISE_FLOOR * np.eye(M4))


def test_a_stiffness_error_anticorrelates_link_and_motor(robot, mag):
    e_K = 0.1
    conv = covariances(robot, "conventional", **{**NONE, "stiffness_error": e_K})["Q"]
    Minv = np.linalg.inv(robot.M(mag["configuration"]))
    density = 2.0 * (e_K * mag["spring_torque"]) ** 2 * mag["correlation_time"]
    for i in range(N):
        dq, dth = N + i, 3 * N + i
        # the spring torque wrong by e_K |tau_s|: + M^-1 on the link, - 1/J on the motor
        assert conv[dq, dth] < 0
        assert_allclose(conv[dq, dth], -Minv[i, i] / robot.J[i] * density[i], rtol=1e-12)
        assert_allclose(conv[dth, dth], density[i] / robot.J[i] ** 2, rtol=1e-12)
    # the sources of different joints are independent: motors uncorrelated
    assert conv[3 * N, 3 * N + 1] == 0.0
    # rank one per joint: correlation -1 between M^-1-weighted link and motor
    assert np.linalg.matrix_rank(conv, tol=1e-9 * np.abs(conv).max()) == N
    # in (45): the spring-force rate ddZ = K (ddq - ddtheta) against ddtheta
    new = covariances(robot, "new", **{**NONE, "stiffness_error": e_K})["Q"]
    for i in range(N):
        assert new[N + i, 3 * N + i] < 0
    # the paper's Q = I has no such term
    assert_array_equal(np.eye(M4)[N : 2 * N, 3 * N :], np.zeros((N, N)))


def test_coriolis_and_gravity_errors_are_link_torques(robot, mag):
    # e_G |G_i| and e_C |(C dq)_i| on link i, through M^-1; the peaks computed
    # here from the trajectory's samples and the robot's G and C
    t = np.linspace(0.0, 1.0, 401)
    qd, dqd, _ = paper_trajectory_74().evaluate_many(t)
    g_peak = np.max(np.abs([robot.G(qd[:, k]) for k in range(t.size)]), axis=0)
    c_peak = np.max(np.abs([robot.C(qd[:, k], dqd[:, k]) @ dqd[:, k]
                            for k in range(t.size)]), axis=0)
    assert_allclose(mag["gravity_torque"], g_peak, rtol=1e-14)
    assert_allclose(mag["coriolis_torque"], c_peak, rtol=1e-14)
    Minv = np.linalg.inv(robot.M(mag["configuration"]))
    tau = mag["correlation_time"]
    for name, peak, e in (("gravity_error", g_peak, 0.2), ("coriolis_error", c_peak, 0.3)):
        cov = covariances(robot, "conventional", **{**NONE, name: e})["Q"]
        expected = np.zeros((M4, M4))
        expected[N : 2 * N, N : 2 * N] = sum(
            2.0 * tau[i] * (e * peak[i]) ** 2 * np.outer(Minv[:, i], Minv[:, i])
            for i in range(N))
        assert_allclose(cov, expected, rtol=1e-12, atol=0)
    # the defaults are Section 7's 20 %
    default = covariances(robot, "conventional")["Q"]
    without = covariances(robot, "conventional", coriolis_error=0.0, gravity_error=0.0)["Q"]
    with_both = without + sum(
        2.0 * tau[i] * ((0.2 * g_peak[i]) ** 2 + (0.2 * c_peak[i]) ** 2)
        * np.pad(np.outer(Minv[:, i], Minv[:, i]), ((N, 2 * N), (N, 2 * N)))
        for i in range(N))
    assert_allclose(default, with_both, rtol=1e-12)
    with pytest.raises(ValueError, match="gravity_error"):
        covariances(robot, gravity_error=-0.1)
    with pytest.raises(ValueError, match="coriolis_error"):
        covariances(robot, coriolis_error=float("nan"))


def test_inertia_errors_scale_the_accelerations(robot, mag):
    cov = covariances(robot, "conventional",
                      **{**NONE, "inertia_error": {"link": 0.2, "motor": 0.0}})["Q"]
    tau = mag["correlation_time"]
    assert_allclose(np.diag(cov)[N : 2 * N], 2.0 * tau * (0.2 * mag["link_acceleration"]) ** 2,
                    rtol=1e-12)
    assert np.count_nonzero(cov) == N  # nothing else, no correlation
    motor = covariances(robot, "conventional",
                        **{**NONE, "inertia_error": {"link": 0.0, "motor": 0.3}})["Q"]
    assert_allclose(np.diag(motor)[3 * N :],
                    2.0 * tau * (0.3 * mag["motor_acceleration"]) ** 2, rtol=1e-12)
    # a missing key keeps its default
    partial = covariances(robot, "conventional", **{**NONE, "inertia_error": {"link": 0.2}})["Q"]
    assert_array_equal(partial, covariances(robot, "conventional", **{
        **NONE, "inertia_error": {"link": 0.2, "motor": MOTOR_INERTIA_ERROR}})["Q"])
    both = covariances(robot, "conventional", **{**NONE, "inertia_error": 0.25})["Q"]
    split = covariances(robot, "conventional",
                        **{**NONE, "inertia_error": {"link": 0.25, "motor": 0.25}})["Q"]
    assert_array_equal(both, split)


def test_defaults_are_the_named_constants(robot):
    stated = covariances(
        robot, "new",
        inertia_error={"link": LINK_INERTIA_ERROR, "motor": MOTOR_INERTIA_ERROR},
        stiffness_error=STIFFNESS_ERROR,
        torque_noise={"motor": MOTOR_TORQUE_NOISE, "link": LINK_TORQUE_NOISE},
        sensor={"position_std": SENSOR_NOISE_AMPLITUDE / np.sqrt(3.0),
                "velocity_std": SENSOR_VELOCITY_STD, "period": SENSOR_PERIOD},
        trajectory=paper_trajectory_74(),
        correlation_time={"torque": TORQUE_CORRELATION_TIME},
        floor=STATE_NOISE_FLOOR,
    )
    default = covariances(robot, "new")
    for key in ("Q", "R", "P0"):
        assert_array_equal(default[key], stated[key])
    # the velocity of the default sensor is its position differenced over 1 ms
    assert SENSOR_VELOCITY_STD == pytest.approx(
        np.sqrt(2.0) * SENSOR_NOISE_AMPLITUDE / np.sqrt(3.0) / SENSOR_PERIOD, rel=1e-12)


# -- discretisation -----------------------------------------------------------------------------


def test_per_sample_Q_is_the_integral_over_one_period(robot, mag):
    Qc = covariances(robot, "conventional")["Q"]
    A = _rest_jacobian(robot, mag)
    for ts in (TS, 1e-3):
        Qd = covariances(robot, "conventional", ts=ts)["Q"]
        integral, _ = quad_vec(lambda s: expm(A * s) @ Qc @ expm(A * s).T, 0.0, ts,
                               epsabs=0.0, epsrel=1e-12)
        assert_allclose(Qd, integral, rtol=1e-8, atol=1e-10 * np.abs(integral).max())
        # the semigroup of the integral: two half periods make one period
        half = covariances(robot, "conventional", ts=ts / 2)["Q"]
        Phi = expm(A * ts / 2)
        assert_allclose(Qd, Phi @ half @ Phi.T + half, rtol=1e-9,
                        atol=1e-12 * np.abs(Qd).max())


def test_per_sample_Q_scales_with_ts_to_first_order(robot):
    Qc = covariances(robot, "new")["Q"]
    errors = []
    for ts in (1e-6, 5e-7):
        Qd = covariances(robot, "new", ts=ts)["Q"]
        errors.append(np.abs(Qd / ts - Qc).max() / np.abs(Qc).max())
    assert errors[0] < 1e-3
    assert errors[1] == pytest.approx(errors[0] / 2, rel=0.05)  # O(ts)


def test_acceleration_noise_reaches_the_positions_within_a_period(robot):
    # one source on the motor accelerations: the integral has the double
    # integrator's Ts^3 / 3 and Ts^2 / 2 (to first order in sqrt(K/J) Ts), Q Ts none
    only = {**NONE, "torque_noise": {"motor": 1.0}}
    q = covariances(robot, "conventional", **only)["Q"][3 * N, 3 * N]
    Qd = covariances(robot, "conventional", ts=TS, **only)["Q"]
    th, dth = 2 * N, 3 * N
    assert Qd[dth, dth] == pytest.approx(q * TS, rel=1e-2)
    assert Qd[th, dth] == pytest.approx(q * TS**2 / 2, rel=1e-2)
    assert Qd[th, th] == pytest.approx(q * TS**3 / 3, rel=1e-2)


# -- R ----------------------------------------------------------------------------------------


def test_R_from_an_encoder_resolution_or_a_stated_noise(robot):
    step = 2 * np.pi / 2**12
    enc = covariances(robot, "new", ts=TS, sensor=step)["R"]
    var = step**2 / 12  # quantisation
    assert_allclose(np.diag(enc), np.repeat([var, 2 * var / SENSOR_PERIOD**2], N), rtol=1e-12)
    assert np.count_nonzero(enc - np.diag(np.diag(enc))) == 0
    stated = covariances(robot, "new", ts=TS,
                         sensor={"position_std": 1e-3, "velocity_std": 0.05})["R"]
    assert_allclose(np.diag(stated), np.repeat([1e-6, 2.5e-3], N), rtol=1e-12)
    # the continuous filter's R is a density: one reading's variance times its period
    dense = covariances(robot, "new", sensor={"resolution": step, "period": 2e-3})["R"]
    assert_allclose(np.diag(dense), np.repeat([var, 2 * var / 2e-3**2], N) * 2e-3, rtol=1e-12)
    # the default: the Section 7.2 noise, uniform of amplitude 1 mrad
    default = covariances(robot, "new", ts=TS)["R"]
    assert default[0, 0] == pytest.approx(SENSOR_NOISE_AMPLITUDE**2 / 3, rel=1e-12)


# -- validation -----------------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"ts": 0.0}, ValueError, "ts must be a positive"),
    ({"ts": -1e-3}, ValueError, "ts must be a positive"),
    ({"ts": "1ms"}, TypeError, "ts must be a real number"),
    ({"inertia_error": -0.1}, ValueError, "inertia_error"),
    ({"inertia_error": {"links": 0.1}}, ValueError, r"inertia_error must have keys"),
    ({"inertia_error": {"link": "a"}}, TypeError, r"inertia_error\['link'\]"),
    ({"stiffness_error": np.nan}, ValueError, "stiffness_error"),
    ({"stiffness_error": True}, TypeError, "stiffness_error"),
    ({"torque_noise": -5.0}, ValueError, "torque_noise"),
    ({"torque_noise": {"motor": -1.0}}, ValueError, r"torque_noise\['motor'\]"),
    ({"sensor": "encoder"}, TypeError, "sensor must be None, an encoder resolution"),
    ({"sensor": -1e-3}, ValueError, r"sensor\['resolution'\]"),
    ({"sensor": {}}, ValueError, "exactly one of 'position_std'"),
    ({"sensor": {"position_std": 1e-3, "resolution": 1e-3}}, ValueError, "exactly one of"),
    ({"sensor": {"position_std": 1e-3, "noise": 1.0}}, ValueError, "sensor must have keys"),
    ({"sensor": {"position_std": 0.0}}, ValueError, r"sensor\['position_std'\]"),
    ({"sensor": {"resolution": 1e-3, "period": 0.0}}, ValueError, r"sensor\['period'\]"),
    ({"sensor": {"position_std": 1e-3, "velocity_std": -1.0}}, ValueError,
     r"sensor\['velocity_std'\]"),
    ({"correlation_time": 0.0}, ValueError, r"correlation_time\['model'\]"),
    ({"correlation_time": {"torque": -1.0}}, ValueError, r"correlation_time\['torque'\]"),
    ({"correlation_time": {"slow": 1.0}}, ValueError, "correlation_time must have keys"),
    ({"floor": -1e-6}, ValueError, "floor"),
    ({"trajectory": np.zeros(2)}, TypeError, "trajectory"),
])
def test_bad_arguments_are_named(robot, kwargs, error, match):
    with pytest.raises(error, match=match):
        covariances(robot, "new", **kwargs)


def test_bad_robot_and_state(robot):
    with pytest.raises(TypeError, match="robot"):
        covariances("paper_two_link")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="state"):
        covariances(robot, "old")  # type: ignore[arg-type]


# -- the presets of the filters ---------------------------------------------------------------


def test_filters_default_to_the_physics_and_keep_the_paper_preset(robot):
    cont, disc = covariances(robot, "new"), covariances(robot, "new", ts=TS)
    for est, cov in ((ekf(robot), cont), (ekf(robot, dt=TS), disc),
                     (discrete_ekf(robot, dt=TS), disc)):
        assert_array_equal(est.params["ekf.Q"], cov["Q"])
        assert_array_equal(est.params["ekf.R"], cov["R"])
        assert_allclose(covariance_matrix(est.x0[M4:], M4), cov["P0"], rtol=1e-15, atol=0)
    for est in (ekf(robot, covariances=PAPER_COVARIANCES),
                ekf(robot, dt=TS, covariances="paper")):
        assert_array_equal(est.params["ekf.Q"], np.eye(M4))
        assert_array_equal(est.params["ekf.R"], np.eye(2 * N))
        assert_array_equal(covariance_matrix(est.x0[M4:], M4), np.eye(M4))
    # a given covariance overrides the preset's, the others stay the preset's
    mixed = ekf(robot, dt=TS, Q=2.0)
    assert_array_equal(mixed.params["ekf.Q"], 2.0 * np.eye(M4))
    assert_array_equal(mixed.params["ekf.R"], disc["R"])
    with pytest.raises(ValueError, match="covariances must be one of"):
        ekf(robot, covariances="identity")
    with pytest.raises(ValueError, match="covariances must be one of"):
        ekf(robot, dt=TS, covariances=None)  # type: ignore[arg-type]


# -- the sampled SMC+RBF+EKF loop with a wrong K and J --------------------------------------------


def _tracking(covariance_kwargs, horizon=0.5):
    """The study's sampled SMC+RBF+EKF loop (Ts = 0.1 ms) on a plant with K x 1.06, J x 0.94."""
    from fjctl.experiments.loops import full_state_loop, loop_x0
    from fjctl.experiments.runs import ControllerSpec
    from fjctl.signals import measurement_noise

    robot = fjctl.models.paper_two_link()
    plant_robot = robot.with_joints(K=1.06 * robot.K, J=0.94 * robot.J)
    controller = ControllerSpec("smc", rbf=True).build(robot, dt=TS, saturation_factor=1.0)
    estimator = ekf(robot, "new", "paper", dt=TS, **covariance_kwargs)
    noise = measurement_noise(N, 1e-3, duration=horizon + TS, rate=1.0 / TS, seed=0, dt=TS)
    trajectory = paper_trajectory_74()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the sampling-period advice
        loop = full_state_loop(robot, controller, plant_robot, trajectory, estimator=estimator,
                               noise=noise, dt=TS)
    zeros = np.zeros(N)
    x0 = loop_x0(loop, controller, trajectory,
                 {"q": zeros, "dq": zeros, "theta": zeros, "dtheta": zeros})
    with warnings.catch_warnings():
        # the consistency monitor: the Section 7 velocities carry no noise, so
        # the innovations are smaller than any positive R_d says (NIS below 4)
        warnings.simplefilter("ignore", InconsistencyWarning)
        resp = fjctl.simulate(loop, horizon, x0)
    labels = list(loop.state_labels)
    q = resp.states[[labels.index(f"plant_q[{i}]") for i in range(N)]]
    qd, _, _ = trajectory.evaluate_many(resp.time)
    after = resp.time >= 0.2  # after the transient from rest
    e = np.abs(qd - q)[:, after]
    return float(np.sqrt(np.mean(e**2, axis=1)).max()), float(e.max())


def test_wrong_stiffness_and_inertia_diverge_with_Q_I_and_track_with_the_physics():
    # the paper's Q = R = P0 = I per sample: the filter trusts its joint model,
    # and 6 % on K and J take the loop past its bounds within 0.1 s (measured
    # at t = 0.071 s: dtheta[0] beyond 2 pi sqrt(K/J))
    with pytest.raises(fjctl.SimulationError, match="diverging") as info:
        _tracking({"covariances": "paper"})
    assert info.value.reason == "bound"
    # the covariances of the physics (K and J wrong by up to 30 %): tracking as
    # on the nominal arm (measured RMS 4.2 mrad, peak 12 mrad over 0.2-0.5 s)
    rms, peak = _tracking({})
    assert rms < 0.01 and peak < 0.03
