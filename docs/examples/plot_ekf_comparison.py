"""
The two EKFs (Section 7.2)
==========================

Section 7.2 compares the EKF with the conventional state
:math:`x = [q, \\dot q, \\theta, \\dot\\theta]` (38) against the proposed one
with the new state :math:`x = [Z, \\dot Z, \\theta, \\dot\\theta]` (45), both with
:math:`Q = R = P(0) = I`, on trajectory (75), with uniform noise of amplitude
0.001 rad on the measured motor positions.  Table 1 reports RMS values over
:math:`T = 0.6` s and the computation time per filter evaluation.

Here both filters watch the *same* run: the proposed controller (full-state
feedback) drives the 20 % heavier plant along (75), and the two EKFs observe
its noisy motor measurements side by side.  The new-state filter uses the
Jacobian (47) as printed.  The diagram is wired by hand with
:func:`control.interconnect`, since :func:`~fjctl.closedloop.closed_loop`
builds loops with one estimator in the feedback path.
"""

# %%
# A diagram with two observers
# ----------------------------
import timeit

import control as ct
import matplotlib.pyplot as plt
import numba
import numpy as np

import fjctl
from fjctl.closedloop import signal, simulate
from fjctl.ekf import ekf
from fjctl.metrics import rms, rms_norm
from fjctl.plant import plant
from fjctl.reference import paper_trajectory_75, reference_system
from fjctl.signals import measurement_noise
from fjctl.smc import smc_controller

T = 0.6
robot = fjctl.models.paper_two_link()
n = robot.n

reference = reference_system(paper_trajectory_75())
controller = smc_controller(robot)
true_plant = plant(robot.perturbed(1.2, 1.2, 1.2))
noise = measurement_noise(n, 1e-3, duration=T, seed=0)
filters = {
    "EKF-Conventional state": ekf(robot, "conventional", name="ekf_conv"),
    "EKF-New state": ekf(robot, "new", "paper", name="ekf_new"),
}
blocks = [reference, controller, true_plant, noise, *filters.values()]


def wire(dst, base, *sources):
    """Connect ``dst.base[i]`` to the sum of ``src.src_base[i]`` over the sources."""
    return [[f"{dst}.{base}[{i}]"] + [f"{src}.{sb}[{i}]" for src, sb in sources]
            for i in range(n)]


connections = []
for s in ("qd", "dqd", "ddqd"):
    connections += wire("smc", s, ("reference", s))
for s in ("q", "dq", "theta", "dtheta"):
    connections += wire("smc", s, ("plant", s))
connections += wire("plant", "u", ("smc", "u"))
for name in ("ekf_conv", "ekf_new"):
    connections += wire(name, "theta_m", ("plant", "theta"), ("noise", "n_theta"))
    connections += wire(name, "dtheta_m", ("plant", "dtheta"), ("noise", "n_dtheta"))
    connections += wire(name, "u", ("smc", "u"))

# Outputs: the plant's state and the controller's signals under their own
# names, each filter's estimates prefixed with the filter's name.
outlist, outputs = [], []
for block in (reference, controller, true_plant):
    outlist += [f"{block.name}.{lab}" for lab in block.output_labels]
    outputs += list(block.output_labels)
for block in filters.values():
    outlist += [f"{block.name}.{lab}" for lab in block.output_labels]
    outputs += [f"{block.name}_{lab}" for lab in block.output_labels]

diagram = ct.interconnect(
    blocks, connections=connections, inplist=[], outlist=outlist, outputs=outputs,
    name="twin_ekf", check_unused=False,  # the plant's disturbance inputs stay at zero
)
resp = simulate(diagram, T)

# %%
# Link positions and their estimates
# ----------------------------------
fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5), layout="constrained")
for i, ax in enumerate(axes):
    ax.plot(resp.time, signal(resp, f"q[{i}]"), "k", lw=2.5, alpha=0.3, label="q (true)")
    for label, estimator in filters.items():
        ax.plot(resp.time, signal(resp, f"{estimator.name}_q_hat[{i}]"), label=label)
    ax.set_ylabel(f"q_{i} (rad)")
axes[0].legend(fontsize="small")
axes[1].set_xlabel("t (s)")

fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5), layout="constrained")
for label, estimator in filters.items():
    est_error = signal(resp, "q") - signal(resp, f"{estimator.name}_q_hat")
    for i, ax in enumerate(axes):
        ax.plot(resp.time, 1e3 * est_error[i], label=label)
for i, ax in enumerate(axes):
    ax.set_ylabel(f"q_{i} - q_hat_{i} (mrad)")
axes[0].legend(fontsize="small")
axes[1].set_xlabel("t (s)")

# %%
# Table 1
# -------
# RMS of the estimation error :math:`q - \hat q` over the 0.6 s, and the time
# one evaluation of the filter (the compiled right-hand side of (42)-(44),
# what the paper times per sampling period) takes on this machine.


def evaluation_time(estimator, number=2000):
    """Seconds per call of the filter's compiled right-hand side, best of five."""
    block = estimator.block
    update = block.kernels_for_fusion()[0]  # compiled when the diagram was fused
    theta = block.pack(estimator.params)
    x, u = block.x0, np.zeros(3 * n)
    update(0.0, x, u, theta)
    return min(timeit.repeat(lambda: update(0.0, x, u, theta), number=number, repeat=5)) / number


print(f"{'':24s} {'RMS q_0 - q_hat_0':>18s} {'q_1 - q_hat_1':>14s} {'|q - q_hat|':>12s}"
      f"   {'one evaluation':>15s}")
times = {}
for label, estimator in filters.items():
    t = resp.time
    est = (signal(resp, "q") - signal(resp, f"{estimator.name}_q_hat")).T
    e_rms = rms(t, est)
    times[label] = evaluation_time(estimator)
    print(f"{label:24s} {1e2 * e_rms[0]:12.4f} e-2 {1e2 * e_rms[1]:10.4f} e-2"
          f" {1e2 * rms_norm(t, est):8.4f} e-2   {1e6 * times[label]:11.2f} us")
saving = 1 - times["EKF-New state"] / times["EKF-Conventional state"]
print(f"the new state saves {100 * saving:.0f} % of the evaluation time (paper: about 26 %)")
print(f"(numba optimisation level {int(numba.config.OPT)}; 3 is numba's default)")

# %%
# Both filters estimate the links with nearly the same accuracy, as in
# Table 1.  The paper measured 6.8 ms against 5.0 ms per evaluation on a
# 2010 laptop; compiled, an evaluation takes microseconds, and the saving is
# the part of the work the simpler Jacobian (47) avoids.  Timings depend on
# the compiler's optimisation: this site is built with numba's optimisation
# reduced to shorten the build, so run the script yourself (or ``fjctl
# reproduce``) for representative numbers.
