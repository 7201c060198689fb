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
missing = [f"{block.name}.{lab}" for block in loop.syslist for lab in block.output_labels
           if lab not in resp.output_labels]
if missing:
    raise AssertionError(f"signals missing from the response: {missing}")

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
# The error after the initial transient, and from the pulse's onset to the
# end:
before = (t > 0.4) & (t < 0.8)
e_before = np.abs(e[:, before]).max(axis=1)
print("max |e| on 0.4-0.8 s (mrad):", np.round(1e3 * e_before, 3))
after = t >= 0.8
e_after = np.abs(e[:, after]).max(axis=1)
print("max |e| after 0.8 s  (mrad):", np.round(1e3 * e_after, 3))

# %%
# After the initial transient both links are within 5 mrad of the reference
# (8 % of the 64 mrad amplitude of (74)).  The pulse pushes link 1's error
# above its level before the pulse, while link 0's error keeps shrinking
# through it.  We check it:
if not np.all(e_before < 5e-3):
    raise AssertionError(f"max |e| on 0.4-0.8 s is {e_before} rad, not within 5 mrad")
if not (e_after[1] > e_before[1] and e_after[0] < e_before[0]):
    raise AssertionError(f"max |e| before the pulse {e_before}, after its onset {e_after} (rad)")
