r"""
Tuning the EKF
==============

The paper sets :math:`Q = R = P(0) = I` for both filters.  Read per sample
of the 0.1 ms loop, that identity tells the filter its joint model is
nearly exact and its encoders are 1 rad noisy, so it follows its model --
stiffness and motor inertia included -- rather than the measurements.  A
plant that differs from the model there defeats it.  This page shows where
fjctl's default covariances come from, what they do on a plant whose
stiffness and motor inertia are a few percent off, and how the consistency
monitor tells a filter that believes itself too much.

The physics behind the defaults, source by source, is in
:ref:`choice-covariances`; the API is :func:`fjctl.ekf.covariances`.
"""

# %%
# Covariances from the physics
# ----------------------------
# :func:`fjctl.ekf.covariances` builds ``Q`` from stated error sources:
# relative errors of the stiffness (30 %), the motor inertia (30 %), the
# link inertia and the Coriolis and gravity torques (20 %), and unmodelled
# torques (5 N m on the motors, 15 N m on the links), at the magnitudes of
# trajectory (74).  A stiffness error
# makes the spring torque wrong, which drives the link and the motor in
# opposite directions; in the new state (45) the spring-force rate
# :math:`\ddot Z = K(\ddot q - \ddot\theta)` and the motor acceleration of
# a joint are therefore almost perfectly anti-correlated in ``Q``, which a
# diagonal ``Q`` cannot say.  Each source enters ``Q`` through its variance,
# so the stiffness part scales with the square of the stated error.
import warnings

import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.consistency import InconsistencyWarning, innovation_consistency
from fjctl.digital.ekf import discrete_ekf
from fjctl.ekf import SENSOR_VELOCITY_STD, covariances
from fjctl.signals import measurement_noise
from fjctl.smc import smc_controller

robot = fjctl.models.paper_two_link()
n, TS = robot.n, 1e-4

Q = covariances(robot, "new")["Q"]  # the continuous filter's density
# the new state is [Z, dZ, theta, dtheta]: the rows of ddZ and ddtheta
dZ, dtheta = np.arange(n, 2 * n), np.arange(3 * n, 4 * n)
corr = Q[dZ, dtheta] / np.sqrt(Q[dZ, dZ] * Q[dtheta, dtheta])
print("correlation of ddZ_i and ddtheta_i in Q:", np.round(corr, 4))
assert np.all(corr < -0.9)

by_error = {e: covariances(robot, "new", stiffness_error=e)["Q"] for e in (0.0, 0.3, 0.6)}
quadratic = (by_error[0.6] - by_error[0.0]) - 4.0 * (by_error[0.3] - by_error[0.0])
assert np.abs(quadratic).max() <= 1e-12 * np.abs(by_error[0.6]).max()

per_sample = covariances(robot, "new", ts=TS)  # Q, R, P0 of the discrete filter
print("per-sample standard deviations, sqrt(diag Q):", np.sqrt(np.diag(per_sample["Q"])))
print("sensor standard deviations, sqrt(diag R):   ", np.sqrt(np.diag(per_sample["R"])))

# %%
# A stiffness 6 % off
# -------------------
# The sampled SMC+RBF+EKF loop of Section 7 at :math:`T_s` = 0.1 ms, the
# filter's model the paper's arm, the plant's joints 6 % stiffer with 6 %
# lighter motors, and the encoder noise of Section 7.2 (1 mrad on the
# motor angles; on the velocities the noise of a finite difference of two
# such readings 1 ms apart, the velocity sensor :func:`~fjctl.ekf.covariances`
# states).  With the paper's identity the loop leaves its bounds within a
# tenth of a second; with the defaults it tracks.
plant = robot.with_joints(K=1.06 * robot.K, J=0.94 * robot.J)


def loop_with(**filter_options):
    estimator = discrete_ekf(robot, "new", "paper", dt=TS, **filter_options)
    noise = measurement_noise(n, 1e-3, velocity_amplitude=np.sqrt(3.0) * SENSOR_VELOCITY_STD,
                              duration=0.6, seed=0, dt=TS, rate=1 / TS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the sampling-period advice: Ts is the paper's
        return fjctl.closed_loop(robot, controller=smc_controller(robot, rbf=True, dt=TS),
                                 plant=plant, estimator=estimator, noise=noise, dt=TS)


def tracking_error(resp, loop):
    labels = list(loop.state_labels)
    q = resp.states[[labels.index(f"plant_q[{i}]") for i in range(n)]]
    return fjctl.signal(resp, "qd") - q


try:
    fjctl.simulate(loop_with(covariances="paper"), 0.5)
except fjctl.SimulationError as err:
    print(f"Q = R = P0 = I: {err.reason} at t = {err.t:.4f} s ({err.state})")
    assert err.reason == "bound" and err.t < 0.1
else:
    raise AssertionError("the paper's covariances tracked the 6 % plant")

physical = loop_with()
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    resp = fjctl.simulate(physical, 0.5)
e = tracking_error(resp, physical)
after = resp.time >= 0.2  # after the start from rest
rms = np.sqrt(np.mean(e[:, after] ** 2, axis=1))
print(f"default covariances: tracking RMS {1e3 * rms} mrad after 0.2 s, "
      f"peak {1e3 * np.abs(e[:, after]).max():.1f} mrad")
assert np.all(rms < 10e-3)

# %%
# Is the filter consistent?
# -------------------------
# A filter whose ``Q`` and ``R`` describe the plant sees innovations whose
# normalised square (NIS) averages the number of measurements, 4 here.
# :func:`fjctl.simulate` checks it for every discrete EKF over a sliding
# window (:mod:`fjctl.consistency`), records it in ``resp.consistency`` and
# warns when a filter is *overconfident* -- its innovations larger than it
# believes -- for longer than 0.1 s
# (:data:`~fjctl.consistency.MAX_INCONSISTENT_TIME`; the window is 100
# samples, 10 ms here).  The defaults, whose ``Q`` covers
# errors of 30 %, are pessimistic on a plant only 6 % off: their NIS stays
# below the interval, which is recorded and not warned of.  A filter that
# claims a perfect model (``Q`` = 1e-9 I) with the sensor's true ``R`` still
# tracks this plant, but the monitor flags it: its innovations are those of
# a model error it does not allow for.
overconfident = loop_with(Q=1e-9 * np.eye(4 * n))
with warnings.catch_warnings(record=True) as flagged:
    warnings.simplefilter("always")
    resp_q = fjctl.simulate(overconfident, 0.5)
c_default = innovation_consistency(resp, physical)
c_tight = innovation_consistency(resp_q, overconfident)
print("default:     ", {k: round(v, 3) for k, v in c_default.record().items()
                        if k in ("median_nis", "fraction_low", "overconfident_time_s")})
print("Q = 1e-9 I:  ", {k: round(v, 3) for k, v in c_tight.record().items()
                        if k in ("median_nis", "fraction_high", "overconfident_time_s")})
assert c_default.overconfident_time == 0.0
assert not [w for w in caught if issubclass(w.category, InconsistencyWarning)]
assert c_tight.overconfident_time > 0.1
assert [w for w in flagged if issubclass(w.category, InconsistencyWarning)]

fig, axes = plt.subplots(2, 1, figsize=(7, 5.5), sharex=True, layout="constrained")
for i in range(n):
    axes[0].plot(resp.time, 1e3 * e[i], label=f"link {i + 1}")
axes[0].set_ylabel("q_d - q (mrad)")
axes[0].set_title("default covariances, K x 1.06 and J x 0.94")
axes[0].legend()
low, high = c_default.bounds
axes[1].axhspan(low, high, color="0.85", label="99 % interval")
axes[1].plot(c_default.time, c_default.average, label="default")
axes[1].plot(c_tight.time, c_tight.average, label="Q = 1e-9 I")
axes[1].axhline(c_default.degrees, color="k", lw=0.8, ls=":")
axes[1].set_ylabel("NIS, 10 ms average")
axes[1].set_xlabel("t (s)")
axes[1].legend()
plt.show()
