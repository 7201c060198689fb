"""
Controller comparison (Section 7.3)
===================================

Section 7.3 compares the proposed SMC+RBF+EKF (no link measurements) with two
full-state controllers: SMC+DO, the paper's SMC with a disturbance observer,
and SPC+FFC, nonlinear feedforward plus linear singular-perturbation control
(:mod:`fjctl.baselines`; see :ref:`choice-baselines`), all on the 20 %
heavier plant with the disturbance torques of Section 7.  Table 2 reports
five criteria (:mod:`fjctl.metrics`, :ref:`choice-criteria`).

The 10 s run is shortened to 1.5 s, with the pulse at 0.8-1.1 s.

The EKF of SMC+RBF+EKF is the new-state filter with (47).  With the paper's
:math:`Q = R = I` taken literally in the continuous-time filter (42)-(44), it
trusts its model so much more than the motor measurements that it loses the
links when the disturbance acts (which the model does not know) and does
not regain them before the end of the 10 s run (the reproduction's Table 2).
Here the
covariances are read as the paper's per sample of a filter run once per
1 ms control cycle, :math:`Q = I/T_s`, :math:`R = T_s I` in continuous time;
``fjctl reproduce`` reports both readings.
"""

# %%
# Three loops
# -----------
# The loop with the EKF (over 80 states) is fused and compiled.  The two
# full-state baselines have few states: with the implicit BDF solver they
# need a few thousand right-hand-side calls, cheaper interpreted
# (``fused=False``) than compiled.
import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.baselines import smc_do_controller, spc_ffc_controller
from fjctl.closedloop import SolverSettings, closed_loop, signal, simulate
from fjctl.ekf import ekf
from fjctl.metrics import summarize, total_variation_rate
from fjctl.signals import disturbance_pulse, measurement_noise

T, PULSE, TS = 1.5, (0.8, 1.1), 1e-3
robot = fjctl.models.paper_two_link()
plant = robot.perturbed(1.2, 1.2, 1.2)


def pulse():
    return disturbance_pulse(robot.n, t_on=PULSE[0], t_off=PULSE[1])


loops = {
    "SMC+RBF+EKF": closed_loop(
        robot,
        plant=plant,
        estimator=ekf(robot, "new", "paper", Q=np.eye(8) / TS, R=TS * np.eye(4),
                      covariances="paper"),  # P(0) = I
        disturbance=pulse(),
        noise=measurement_noise(robot.n, 1e-3, duration=T, seed=0),
    ),
    "SMC+DO": closed_loop(robot, smc_do_controller(robot), plant=plant, disturbance=pulse()),
    "SPC+FFC": closed_loop(robot, spc_ffc_controller(robot), plant=plant, disturbance=pulse()),
}
runs = {"SMC+RBF+EKF": simulate(loops["SMC+RBF+EKF"], T)}
for label in ("SMC+DO", "SPC+FFC"):
    runs[label] = simulate(loops[label], T, solver=SolverSettings("BDF"), fused=False)

# %%
# Tracking error and torque
# -------------------------
fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 7), layout="constrained")
for label, resp in runs.items():
    e = signal(resp, "qd") - signal(resp, "q")
    axes[0].plot(resp.time, 1e3 * e[0], label=label)
    axes[1].plot(resp.time, 1e3 * e[1], label=label)
    axes[2].plot(resp.time, signal(resp, "u[1]"), label=label, lw=0.8)
axes[0].set_ylabel("e_0 (mrad)")
axes[1].set_ylabel("e_1 (mrad)")
axes[2].set_ylabel("u_1 (N m)")
axes[2].set_xlabel("t (s)")
for ax in axes:
    ax.axvspan(*PULSE, color="0.9", zorder=0)
axes[0].legend(fontsize="small", ncol=2)

# %%
# Table 2, shortened
# ------------------
# Every band and window is explicit (the paper gives none).  As in ``fjctl
# reproduce`` (:class:`fjctl.experiments.Table2Criteria`): a band of 2 % of
# the amplitude of (74) for adjusting and recovery time, adjusting time up to
# the pulse, recovery while it acts, the maximum deviation from its onset to
# the end, RMS over the whole run; the steady-state window is shortened to
# the last 0.3 s.  Chattering is measured before the pulse.
criteria = dict(
    band=0.02 / (5 * np.pi), t0=0.0, t_disturbance=PULSE[0], recovery_stop=PULSE[1],
    deviation_window=(PULSE[0], T), steady_window=0.3, steady_stop=T,
    rms_window=(0.0, T),
)
header = ("adjusting (s)", "recovery (s)", "steady (1e-4 rad)", "max dev (1e-4 rad)",
          "RMS (rad)", "TV of u (N m/s)")
print(f"{'':21s}" + "".join(f"{h:>22s}" for h in header))
summaries, variations = {}, {}
for label, resp in runs.items():
    e = (signal(resp, "qd") - signal(resp, "q")).T
    s = summaries[label] = summarize(resp.time, e, **criteria)
    tv = variations[label] = total_variation_rate(resp.time, signal(resp, "u").T, 0.4, PULSE[0])
    cells = [
        s.adjusting_time, s.recovery_time, 1e4 * s.steady_state_error,
        1e4 * s.maximum_deviation, s.rms, tv,
    ]
    print(f"{label:21s}" + "".join(f"{c[0]:11.4g}{c[1]:11.4g}" for c in cells))

# %%
# Reading the table: with the per-sample covariances the proposed
# controller, without link measurements, settles first and stays closest to
# the reference before, during and after the disturbance, in line with the
# ordering of Table 2 (with the covariances as printed it does not; the
# reproduction's report has both).  Its torque is the
# busiest of the three: the 0.001 rad encoder noise reaches the torque through
# the estimates.  ``inf`` marks a link whose error is not inside the band for
# good by the end of the window: before the pulse for the adjusting time,
# while the 0.3 s pulse acts for the recovery time.

#
# We check the ordering on both links: the proposed controller's adjusting
# time, largest error between 0.5 s and the pulse ("before"), largest
# deviation ("during"), steady-state error ("after") and RMS error are the
# smallest of the three (an ``inf`` counts as larger than any time), and the
# total variation of its torque the largest.
proposed, baselines = "SMC+RBF+EKF", ("SMC+DO", "SPC+FFC")
before = {}
for label, resp in runs.items():
    window = (resp.time >= 0.5) & (resp.time < PULSE[0])
    before[label] = np.abs(signal(resp, "qd") - signal(resp, "q"))[:, window].max(axis=1)
for other in baselines:
    if not np.all(before[proposed] < before[other]):
        raise AssertionError(f"before the pulse {proposed}'s largest error {before[proposed]} "
                             f"is not below {other}'s {before[other]} (rad)")
for criterion in ("adjusting_time", "maximum_deviation", "steady_state_error", "rms"):
    ours = getattr(summaries[proposed], criterion)
    for other in baselines:
        theirs = getattr(summaries[other], criterion)
        if not np.all(ours < theirs):
            raise AssertionError(f"{criterion}: {proposed} {ours} is not below {other} {theirs}")
for other in baselines:
    if not np.all(variations[proposed] > variations[other]):
        raise AssertionError(f"{proposed}'s torque varies less than {other}'s: "
                             f"{variations[proposed]} vs {variations[other]} N m/s")
