"""
The two EKFs (Section 7.2)
==========================

Section 7.2 compares the EKF with the conventional state
:math:`x = [q, \\dot q, \\theta, \\dot\\theta]` (38) against the proposed one
with the new state :math:`x = [Z, \\dot Z, \\theta, \\dot\\theta]` (45), both with
:math:`Q = R = P(0) = I`, on trajectory (75), with uniform noise of amplitude
0.001 rad on the measured motor positions.  Table 1 reports RMS values over
:math:`T = 0.6` s and the computation time per filter evaluation.

Here each filter runs in the closed loop of the proposed controller (the
controller sees only the estimates), on the 20 % heavier plant, for the
0.6 s of Table 1.  The new-state filter uses the Jacobian (47) as printed.
"""

# %%
# The loops
# ---------
# Both loops contain a disturbance block with the paper's pulse at
# 5.5-6.5 s, outside this horizon: the same diagram structure then serves the
# controller comparison of the next example.
import timeit

import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.closedloop import closed_loop, signal, simulate
from fjctl.ekf import ekf
from fjctl.metrics import rms, rms_norm
from fjctl.reference import paper_trajectory_75
from fjctl.signals import disturbance_pulse, measurement_noise

T = 0.6
robot = fjctl.models.paper_two_link()

filters = {
    "EKF-Conventional state": ekf(robot, "conventional", jit=True),
    "EKF-New state": ekf(robot, "new", "paper", jit=True),
}
runs = {}
for label, estimator in filters.items():
    loop = closed_loop(
        robot,
        plant=robot.perturbed(1.2, 1.2, 1.2),
        estimator=estimator,
        reference=paper_trajectory_75(),
        disturbance=disturbance_pulse(robot.n),
        noise=measurement_noise(robot.n, 1e-3, duration=T, seed=0),
    )
    runs[label] = simulate(loop, T)

# %%
# Link positions and their estimates
# ----------------------------------
fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5), layout="constrained")
for i, ax in enumerate(axes):
    first = next(iter(runs.values()))
    ax.plot(first.time, signal(first, f"qd[{i}]"), "k:", label="q_d (75)")
    for label, resp in runs.items():
        ax.plot(resp.time, signal(resp, f"q_hat[{i}]"), label=f"{label}: estimate")
    ax.set_ylabel(f"q_{i} (rad)")
axes[0].legend(fontsize="small")
axes[1].set_xlabel("t (s)")

fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5), layout="constrained")
for label, resp in runs.items():
    est_error = signal(resp, "q") - signal(resp, "q_hat")
    for i, ax in enumerate(axes):
        ax.plot(resp.time, 1e3 * est_error[i], label=label)
for i, ax in enumerate(axes):
    ax.set_ylabel(f"q_{i} - q_hat_{i} (mrad)")
axes[0].legend(fontsize="small")
axes[1].set_xlabel("t (s)")

# %%
# Table 1
# -------
# RMS of the estimation error :math:`q - \hat q` and of the tracking error
# :math:`q_d - q` over the 0.6 s, and the time one filter evaluation (the
# compiled right-hand side of (42)-(44), what the paper times per sampling
# period) takes on this machine.
def evaluation_time(estimator, number=2000):
    """Seconds per call of the filter's compiled right-hand side, best of five."""
    block = estimator.block
    update = block.kernels_for_fusion()[0]
    theta = block.pack(estimator.params)
    x, u = block.x0, np.zeros(3 * robot.n)
    update(0.0, x, u, theta)  # compiled already; make sure
    return min(timeit.repeat(lambda: update(0.0, x, u, theta), number=number, repeat=5)) / number


print(f"{'':24s} {'estimation RMS (1e-2 rad)':>27s} {'tracking RMS (1e-2 rad)':>25s} "
      f"{'one evaluation (us)':>20s}")
for label, resp in runs.items():
    t = resp.time
    est = (signal(resp, "q") - signal(resp, "q_hat")).T
    trk = (signal(resp, "qd") - signal(resp, "q")).T
    seconds = evaluation_time(filters[label])
    e_rms, t_rms = rms(t, est), rms(t, trk)
    print(f"{label:24s} {1e2 * e_rms[0]:7.4f} {1e2 * e_rms[1]:7.4f} {1e2 * rms_norm(t, est):7.4f}"
          f"   {1e2 * t_rms[0]:7.4f} {1e2 * t_rms[1]:7.4f} {1e2 * rms_norm(t, trk):7.4f}"
          f"   {1e6 * seconds:10.2f}")

# %%
# The paper measured 6.8 ms against 5.0 ms on a 2010 laptop in its own
# implementation; compiled, one evaluation takes microseconds, and the ratio
# depends on how much of the work the Jacobian is.
