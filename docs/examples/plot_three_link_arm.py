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
report = stability_conditions(PAPER_GAINS, arm)
print(report)

# %%
# The conditions hold for this arm: every margin is positive.  (57) is the
# one that depends on the inertia, through :math:`\sigma_{max}(M(q)^{-1})`
# over the workspace, which :func:`~fjctl.gains.inverse_mass_bound`
# estimates from sampled configurations, the hanging one among them, refined
# by a local search: the estimate is at least
# :math:`1/\lambda_{min}(M(0))`.  With it, (57) reads
# :math:`B_s B_f A_f^2 > \sigma_{max}^2` for the scalar gains of Section 7,
# and we check by hand that it holds by more than three orders of magnitude.
at_rest = 1.0 / np.linalg.eigvalsh(arm.M(np.zeros(3))).min()
bound = report.sigma_max_minv
lhs_57 = float(PAPER_GAINS.B_s) * float(PAPER_GAINS.B_f) * float(PAPER_GAINS.A_f) ** 2
print(f"sigma_max(M(0)^-1) = {at_rest:.4g}; (57): {lhs_57:.3g} against {bound**2:.3g}")
if not (report.all_hold and bound >= at_rest * (1 - 1e-12) and lhs_57 > 1e3 * bound**2):
    raise AssertionError(f"stability conditions for the arm: margins {report.margins}; bound "
                         f"{bound:.4g} against {at_rest:.4g} at rest; (57) {lhs_57:.4g} "
                         f"against sigma_max^2 = {bound**2:.4g}")

# %%
# Closed loop
# -----------
# A 0.5 Hz sinusoid of 0.3, 0.4 and 0.5 rad on the three joints, from rest at
# the hanging configuration; the plant is 20 % heavier than the controller's
# model, as in the paper.
amplitude = np.array([0.3, 0.4, 0.5])
reference = sinusoid(amplitude, frequency_hz=0.5, phase=0.0)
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
late = np.abs(e[:, t > 0.5]).max(axis=1)
print("max |e| over 0.5-1.0 s (mrad):", np.round(1e3 * late, 3))

# %%
# After the first half second every joint tracks its sinusoid to within
# 0.5 % of its amplitude; we check it:
if not np.all(late < 0.005 * amplitude):
    raise AssertionError(f"max |e| over 0.5-1.0 s {late} rad is not within 0.5 % of the "
                         f"amplitudes {amplitude} rad")
