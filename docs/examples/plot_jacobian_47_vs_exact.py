"""
The paper's Jacobian (47) against the exact one
===============================================

The new-state EKF linearises (46) with the Jacobian (47), which holds
:math:`M^{-1}`, :math:`C` and :math:`G` constant although they depend on the
new state :math:`[Z, \\dot Z, \\theta, \\dot\\theta]` through
:math:`q = \\theta + Z/K` (see :ref:`choice-jacobian` and the closed form on
:ref:`theory`).  How far apart are they along a real trajectory of the
paper's loop?
"""

# %%
# A trajectory of the closed loop
# -------------------------------
# The loop of the first example (SMC+RBF, 20 % heavier plant, disturbance
# pulse at 0.8-1.1 s), for 1.5 s.
import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.closedloop import closed_loop, signal, simulate
from fjctl.signals import disturbance_pulse

robot = fjctl.models.paper_two_link()
loop = closed_loop(
    robot,
    plant=robot.perturbed(1.2, 1.2, 1.2),
    disturbance=disturbance_pulse(robot.n, t_on=0.8, t_off=1.1),
)
resp = simulate(loop, 1.5)

# %%
# Both Jacobians along it
# -----------------------
# Every 5 ms, the conventional state of the plant is mapped to the new state
# and both Jacobians of (46) are evaluated at the applied torque.
every = 5
t = resp.time[::every]
x_conv = np.vstack([signal(resp, s) for s in ("q", "dq", "theta", "dtheta")])[:, ::every]
u = signal(resp, "u")[:, ::every]
exact, paper = [], []
for k in range(t.size):
    x_new = robot.conventional_to_new(x_conv[:, k])
    exact.append(robot.jacobian(x_new, u[:, k], state="new", form="exact"))
    paper.append(robot.jacobian(x_new, u[:, k], state="new", form="paper"))
exact, paper = np.array(exact), np.array(paper)
distance = np.linalg.norm(exact - paper, axis=(1, 2)) / np.linalg.norm(exact, axis=(1, 2))
print(f"relative Frobenius distance: median {np.median(distance):.2f}, "
      f"range {distance.min():.2f}-{distance.max():.2f}")

fig, ax = plt.subplots(figsize=(7, 3), layout="constrained")
ax.plot(t, distance)
ax.axvspan(0.8, 1.1, color="0.9", zorder=0)
ax.set_xlabel("t (s)")
ax.set_ylabel("||F_exact - F_47|| / ||F_exact||")
ax.set_ylim(bottom=0)

# %%
# Where they differ
# -----------------
# The mean magnitude of each entry of the difference, against the mean
# magnitude of the exact Jacobian.  Only the second block row (the rows of
# :math:`\ddot Z`) differs; its :math:`\theta` columns, zero in (47), are of the
# order of :math:`K` times the gravity gradient.
labels = [f"{b}{i}" for b in ("Z", "dZ", "th", "dth") for i in range(robot.n)]
diff = np.abs(exact - paper).mean(axis=0)
fig, axes = plt.subplots(1, 2, figsize=(9, 4), layout="constrained")
for ax, data, title in (
    (axes[0], np.abs(exact).mean(axis=0), "mean |F_exact|"),
    (axes[1], diff, "mean |F_exact - F_47|"),
):
    image = ax.imshow(np.ma.log10(np.ma.masked_equal(data, 0.0)), cmap="viridis",
                      vmin=-2, vmax=6)
    ax.set_xticks(range(8), labels, rotation=90)
    ax.set_yticks(range(8), [f"d/dt {lab}" for lab in labels])
    ax.set_title(title)
fig.colorbar(image, ax=axes, label="log10 of magnitude (zero entries blank)")

# %%
# The blocks (47) drops are as large as the block it keeps: (47) is a
# different linearisation, not an approximation of the exact one.  Whether
# the filter still works is a question of its gain: the EKF example runs
# (47) in the loop, and ``fjctl.ekf(robot, "new", jacobian="exact")`` is
# the exact filter.
