"""
A first closed loop
===================

The paper's two-link arm under the proposed controller (SMC with RBF
compensation, the gains of Section 7), with the plant 20 % heavier than the
controller's model and the disturbance pulse of Section 7, here shortened to a
1.5 s run with the pulse at 0.8-1.1 s.
"""

# %%
# Build the loop
# --------------
# :func:`~fjctl.closedloop.closed_loop` wires reference (74), controller,
# plant and disturbance by signal name (the paper's Figure 2, full-state
# feedback).  The default controller is :func:`fjctl.smc.smc_controller`.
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
print(loop.name, "with blocks", [s.name for s in loop.syslist])

# %%
# Simulate
# --------
# The first call compiles the fused diagram; the response is a
# :class:`control.TimeResponseData` with every block's signals as outputs.
resp = simulate(loop, 1.5)
print(f"{resp.rhs_calls} right-hand-side calls, {resp.wall_time:.1f} s wall time")

t = resp.time
e = signal(resp, "qd") - signal(resp, "q")
u = signal(resp, "u")

fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5), layout="constrained")
for i in range(robot.n):
    axes[0].plot(t, 1e3 * e[i], label=f"link {i}")
    axes[1].plot(t, u[i], label=f"joint {i}")
for ax in axes:
    ax.axvspan(0.8, 1.1, color="0.9", zorder=0)
    ax.legend(loc="upper right")
axes[0].set_ylabel("e = q_d - q (mrad)")
axes[1].set_ylabel("u (N m)")
axes[1].set_xlabel("t (s)")
fig.suptitle("SMC+RBF, 20 % heavier plant, disturbance pulse (grey)")

# %%
# The error after the initial transient and the largest deviation caused by
# the pulse:
before = (t > 0.4) & (t < 0.8)
print("max |e| on 0.4-0.8 s (mrad):", np.round(1e3 * np.abs(e[:, before]).max(axis=1), 3))
after = t >= 0.8
print("max |e| after 0.8 s  (mrad):", np.round(1e3 * np.abs(e[:, after]).max(axis=1), 3))
