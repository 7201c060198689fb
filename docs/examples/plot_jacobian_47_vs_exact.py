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
# We check it.  Outside the rows of :math:`\ddot Z` the two Jacobians agree
# to round-off (1e-12 of the largest entry); there, (47)'s :math:`\theta`
# columns are exactly zero, while the exact ones are within a factor of ten
# of :math:`K\,\|\partial G/\partial q\|` (Frobenius norms along the
# trajectory; the gravity gradient by central differences of
# :meth:`~fjctl.robot.FlexibleJointRobot.G`, step 1e-6 rad).
n = robot.n
rows_dz, cols_theta = slice(n, 2 * n), slice(2 * n, 3 * n)
others = np.arange(4 * n) // n != 1  # every row but those of ddZ
scale = np.abs(exact).max()
if np.abs(exact - paper)[:, others].max() > 1e-12 * scale:
    raise AssertionError(f"the Jacobians differ outside the rows of ddZ by "
                         f"{np.abs(exact - paper)[:, others].max():.3g}")
if np.any(paper[:, rows_dz, cols_theta] != 0.0):
    raise AssertionError("(47) has nonzero theta columns in the rows of ddZ")
h = 1e-6
ratio = []
for k in range(t.size):
    q = x_conv[:n, k]
    grad = np.column_stack([(robot.G(q + h * e) - robot.G(q - h * e)) / (2 * h)
                            for e in np.eye(n)])
    ratio.append(np.linalg.norm(exact[k, rows_dz, cols_theta])
                 / (np.mean(robot.K) * np.linalg.norm(grad)))
print(f"||theta columns of the ddZ rows|| / (K ||dG/dq||): "
      f"{min(ratio):.2f}-{max(ratio):.2f}")
if not 0.1 < min(ratio) <= max(ratio) < 10.0:
    raise AssertionError(f"theta columns not of the order of K dG/dq: {min(ratio):.3g}-"
                         f"{max(ratio):.3g}")

# %%
# The blocks (47) drops are as large as the block it keeps: (47) is a
# different linearisation, not an approximation of the exact one.  Whether
# the filter still works is a question of its gain: the EKF example runs
# (47) in the loop, and ``fjctl.ekf(robot, "new", jacobian="exact")`` is
# the exact filter.
#
# We check the first sentence on the trajectory: the dropped block (the
# :math:`\theta` columns of the :math:`\ddot Z` rows) against the kept
# :math:`Z` columns of the same rows, in mean magnitude, and the relative
# distance, which a good approximation would keep well below 1.
dropped = np.abs(exact[:, rows_dz, cols_theta]).mean()
kept = np.abs(paper[:, rows_dz, slice(0, n)]).mean()
print(f"mean |dropped| / mean |kept| = {dropped / kept:.2f}; "
      f"smallest relative distance {distance.min():.2f}")
if not (0.1 < dropped / kept < 10.0 and distance.min() > 0.5):
    raise AssertionError(f"(47) looks like an approximation after all: dropped/kept "
                         f"{dropped / kept:.3g}, relative distance down to {distance.min():.3g}")
