"""
Chattering against the switching gain (Section 7.1)
===================================================

Section 7.1 compares the plain SMC, with switching gains
:math:`\\epsilon_s` = 10, 40 and 50, against SMC+RBF with
:math:`\\epsilon_s` = 10, under full-state feedback, 20 % model uncertainty
and disturbance torques.  The paper's claims: a larger :math:`\\epsilon_s`
tracks better but chatters more, and the RBF compensation tracks better still
with the small gain (reduced by 80 %).

Here the 10 s run is shortened to 1.5 s, with the disturbance pulse (15 N m
on the links, 5 N m at the motors) at 0.8-1.1 s.  Chattering is measured by the
total variation of the torque per second,
:func:`fjctl.metrics.total_variation_rate`.
"""

# %%
# The runs
# --------
# SMC+RBF is the loop of the first example, fused and compiled.  The plain SMC
# is a different block structure (no RBF weight states); its three gains are
# parameter overrides of one diagram.  With the implicit BDF solver these
# short runs need a few thousand right-hand-side calls, which cost less
# interpreted (``fused=False``) than compiling another structure would; the
# equations are the same.
import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.closedloop import SolverSettings, closed_loop, signal, simulate
from fjctl.metrics import maximum_deviation, rms, total_variation_rate
from fjctl.signals import disturbance_pulse
from fjctl.smc import smc_controller

T, PULSE = 1.5, (0.8, 1.1)
robot = fjctl.models.paper_two_link()
plant = robot.perturbed(1.2, 1.2, 1.2)


def loop_with(controller):
    return closed_loop(
        robot,
        controller,
        plant=plant,
        disturbance=disturbance_pulse(robot.n, t_on=PULSE[0], t_off=PULSE[1]),
    )


smc_loop = loop_with(smc_controller(robot, rbf=False))
rbf_loop = loop_with(smc_controller(robot, rbf=True))

runs = {}
for eps in (10.0, 40.0, 50.0):
    runs[f"SMC, eps_s = {eps:g}"] = simulate(
        smc_loop, T, params={"smc.eps_s": eps}, solver=SolverSettings("BDF"), fused=False
    )
runs["SMC+RBF, eps_s = 10"] = simulate(rbf_loop, T)

# %%
# Tracking error and torque
# -------------------------
fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 7), layout="constrained")
for label, resp in runs.items():
    e = signal(resp, "qd") - signal(resp, "q")
    axes[0].plot(resp.time, 1e3 * e[0], label=label)
    axes[1].plot(resp.time, 1e3 * e[1], label=label)
    axes[2].plot(resp.time, signal(resp, "u[0]"), label=label, lw=0.8)
axes[0].set_ylabel("e_0 (mrad)")
axes[1].set_ylabel("e_1 (mrad)")
axes[2].set_ylabel("u_0 (N m)")
axes[2].set_xlabel("t (s)")
for ax in axes:
    ax.axvspan(*PULSE, color="0.9", zorder=0)
    ax.label_outer()
for ax in axes[:2]:
    ax.set_yscale("symlog", linthresh=1.0)  # linear within +-1 mrad
axes[0].legend(fontsize="small", ncol=2)

# %%
# Numbers
# -------
# RMS error and the chattering measure after the initial transient and
# before the pulse (0.4-0.8 s), and the largest deviation from the pulse
# onset to the end.
rows = []
for label, resp in runs.items():
    t = resp.time
    e = (signal(resp, "qd") - signal(resp, "q")).T  # metrics take shape (N, n)
    u = signal(resp, "u").T
    rows.append((
        label,
        rms(t, e, 0.4, PULSE[0]),
        maximum_deviation(t, e, PULSE[0], T),
        total_variation_rate(t, u, 0.4, PULSE[0]),
    ))
print(f"{'':22s} {'RMS e (mrad)':>16s} {'max dev (mrad)':>16s} {'TV of u (N m/s)':>18s}")
for label, r, dev, tv in rows:
    print(f"{label:22s} {1e3 * r[0]:7.3f} {1e3 * r[1]:7.3f}  {1e3 * dev[0]:7.3f} "
          f"{1e3 * dev[1]:7.3f}  {tv[0]:8.1f} {tv[1]:8.1f}")

fig, axes = plt.subplots(1, 2, figsize=(8, 3.2), layout="constrained")
labels = [r[0].replace(", ", "\n") for r in rows]
x = np.arange(len(rows))
axes[0].bar(x, [1e3 * np.linalg.norm(r[1]) for r in rows])
axes[0].set_ylabel("RMS of |e|, 0.4-0.8 s (mrad)")
axes[1].bar(x, [r[3].sum() for r in rows], color="C1")
axes[1].set_ylabel("total variation of u, 0.4-0.8 s (N m/s)")
for ax in axes:
    ax.set_xticks(x, labels, fontsize="small")

# %%
# Reading the table: raising :math:`\epsilon_s` from 10 to 50 lowers the
# error, before and after the pulse, while the torque's variation grows a
# little; SMC+RBF, with the small gain, tracks far better than any plain SMC.
# The total variation does not credit SMC+RBF with a smoother torque: the
# adaptive compensation adds torque activity of its own.  The paper judges
# chattering by eye (Figures 4-7); ``fjctl reproduce`` runs the full 10 s
# scenario and reports how its claims fare.
#
# We check each of these statements on both links.  "A little" is less than
# 10 %; "far better" is an RMS error and a largest deviation at least three
# times smaller than those of the best plain SMC.
smc_rows, (_, rbf_rms, rbf_dev, rbf_tv) = rows[:3], rows[3]
for (lo, lo_rms, lo_dev, lo_tv), (hi, hi_rms, hi_dev, hi_tv) in zip(smc_rows[:-1], smc_rows[1:],
                                                                  strict=True):
    if not (np.all(hi_rms < lo_rms) and np.all(hi_dev < lo_dev)):
        raise AssertionError(f"{hi} does not track better than {lo}: RMS {hi_rms} vs {lo_rms}, "
                             f"max deviation {hi_dev} vs {lo_dev} (rad)")
    if not np.all(hi_tv > lo_tv):
        raise AssertionError(f"the torque of {hi} varies less than that of {lo}: "
                             f"{hi_tv} vs {lo_tv} N m/s")
growth = smc_rows[-1][3] / smc_rows[0][3] - 1.0
if not np.all(growth < 0.1):
    raise AssertionError(f"the torque's variation grows by {100 * growth} % from eps_s = 10 to 50")
best_rms, best_dev = smc_rows[-1][1], smc_rows[-1][2]
if not (np.all(rbf_rms < best_rms / 3) and np.all(rbf_dev < best_dev / 3)):
    raise AssertionError(f"SMC+RBF does not track far better: RMS {rbf_rms} vs {best_rms}, "
                         f"max deviation {rbf_dev} vs {best_dev} (rad)")
if not np.all(rbf_tv > smc_rows[0][3]):
    raise AssertionError(f"SMC+RBF's torque varies less than the plain SMC's at the same gain: "
                         f"{rbf_tv} vs {smc_rows[0][3]} N m/s; the text says otherwise")
print(f"from eps_s = 10 to 50 the torque's variation grows by "
      f"{np.round(100 * growth, 1)} %; SMC+RBF's RMS error is "
      f"{np.round(best_rms / rbf_rms, 1)} times below the best plain SMC's")
