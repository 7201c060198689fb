"""
A three-link arm in closed loop
===============================

Everything in fjctl works for other robots.  :func:`fjctl.models.three_link_arm`
is a planar arm of aluminium bars in a vertical plane, with harmonic-drive
joint stiffness and reflected rotor inertias.  Here it tracks a sinusoid on
every joint under the proposed controller, with the paper's gains, after a
check of the stability conditions for its inertia.
"""

# %%
# The arm and the gains
# ---------------------
import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.closedloop import closed_loop, signal, simulate
from fjctl.gains import PAPER_GAINS, stability_conditions
from fjctl.reference import sinusoid
from fjctl.smc import smc_controller

arm = fjctl.models.three_link_arm()
print(arm)
print("M(0) =\n", np.round(arm.M(np.zeros(3)), 4))
print(stability_conditions(PAPER_GAINS, arm))

# %%
# Closed loop
# -----------
# A 0.5 Hz sinusoid of 0.3, 0.4 and 0.5 rad on the three joints, from rest at
# the hanging configuration; the plant is 20 % heavier than the controller's
# model, as in the paper.
reference = sinusoid([0.3, 0.4, 0.5], frequency_hz=0.5, phase=0.0)
loop = closed_loop(
    arm,
    smc_controller(arm),
    plant=arm.perturbed(1.2, 1.2, 1.2),
    reference=reference,
)
resp = simulate(loop, 1.0)

t = resp.time
q, qd = signal(resp, "q"), signal(resp, "qd")
fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 7), layout="constrained")
for i in range(arm.n):
    axes[0].plot(t, qd[i], "k:", lw=1)
    axes[0].plot(t, q[i], label=f"q_{i}")
    axes[1].plot(t, 1e3 * (qd[i] - q[i]), label=f"link {i}")
    axes[2].plot(t, signal(resp, f"u[{i}]"), label=f"joint {i}")
axes[0].set_ylabel("q, q_d (rad)")
axes[1].set_ylabel("e (mrad)")
axes[2].set_ylabel("u (N m)")
axes[2].set_xlabel("t (s)")
for ax in axes:
    ax.legend(fontsize="small", loc="upper left")

e = qd - q
print("max |e| over 0.5-1.0 s (mrad):", np.round(1e3 * np.abs(e[:, t > 0.5]).max(axis=1), 3))
