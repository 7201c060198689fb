"""
The two EKFs (Section 7.2)
==========================

Section 7.2 compares the EKF with the conventional state
:math:`x = [q, \\dot q, \\theta, \\dot\\theta]` (38) against the proposed one
with the new state :math:`x = [Z, \\dot Z, \\theta, \\dot\\theta]` (45), both with
:math:`Q = R = P(0) = I`, on trajectory (75), with uniform noise of amplitude
0.001 rad on the measured motor positions.  Table 1 reports RMS values over
:math:`T = 0.6` s and the computation time per filter evaluation.

Here the filters watch the *same* run, the diagram of Table 1 in
``fjctl reproduce``: the proposed controller (SMC+RBF, full-state feedback)
drives the 20 % heavier plant along (75), and the EKFs observe its noisy
motor measurements side by side: the conventional one with (40), the
new-state one with the Jacobian (47) as printed (the paper's filter), and,
as in the reproduction, the new-state one with the exact Jacobian of (46).
The diagram is wired by hand with :func:`control.interconnect`, since
:func:`~fjctl.closedloop.closed_loop` builds loops with one estimator in the
feedback path.
"""

# %%
# A diagram with three observers
# ------------------------------
# The settings are the reproduction's
# (:class:`fjctl.experiments.Section7Config`): noise seed 20220, the
# explicit RK45 solver (the sampled noise puts 1000 kinks per second into
# the right-hand side, at each of which BDF drops to first order), output
# at 1 kHz.
import functools

import control as ct
import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.ccore.diagram import compile_diagram
from fjctl.closedloop import SolverSettings, signal, simulate
from fjctl.ekf import ekf
from fjctl.experiments import RunCache, Section7Config
from fjctl.experiments.analysis import estimation_rms
from fjctl.experiments.runs import ekf_comparison_run
from fjctl.metrics import rms, rms_norm
from fjctl.plant import plant
from fjctl.reference import paper_trajectory_75, reference_system
from fjctl.signals import measurement_noise
from fjctl.smc import smc_controller

T, SEED, NOISE = 0.6, 20220, 1e-3
robot = fjctl.models.paper_two_link()
n = robot.n
# the paper's Q = R = P(0) = I, a named preset (the default of ekf() is
# derived from the physics: fjctl.ekf.covariances)
paper = {"covariances": "paper"}

reference = reference_system(paper_trajectory_75())
controller = smc_controller(robot, rbf=True)
true_plant = plant(robot.perturbed(1.2, 1.2, 1.2))
noise = measurement_noise(n, NOISE, duration=T, seed=SEED)
filters = {
    "EKF-Conventional state": ekf(robot, "conventional", "exact", **paper, name="ekf_conv"),
    "EKF-New state (47)": ekf(robot, "new", "paper", **paper, name="ekf_new"),
    "EKF-New state, exact Jacobian": ekf(robot, "new", "exact", **paper, name="ekf_new_exact"),
}
blocks = [reference, controller, true_plant, *filters.values(), noise]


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
for estimator in filters.values():
    connections += wire(estimator.name, "theta_m", ("plant", "theta"), ("noise", "n_theta"))
    connections += wire(estimator.name, "dtheta_m", ("plant", "dtheta"), ("noise", "n_dtheta"))
    connections += wire(estimator.name, "u", ("smc", "u"))

# Outputs: every signal under its own name, each filter's estimates prefixed
# with the filter's name.
outlist, outputs = [], []
for block in blocks:
    outlist += [f"{block.name}.{lab}" for lab in block.output_labels]
    prefix = f"{block.name}_" if block in filters.values() else ""
    outputs += [prefix + lab for lab in block.output_labels]

diagram = ct.interconnect(
    blocks, connections=connections, inplist=[], outlist=outlist, outputs=outputs,
    name="twin_ekf", check_unused=False,  # the plant's disturbance inputs stay at zero
)
resp = simulate(diagram, T, rate=1000.0, solver=SolverSettings("RK45"))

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
# RMS of the estimation error :math:`q - \hat q` over the 0.6 s, the largest
# error, and the time one evaluation of the filter (the compiled right-hand
# side of (42)-(44), what the paper times per sampling period) takes on this
# machine.


def evaluation_times(estimators, number=20000, repeats=7):
    """Seconds per evaluation of each filter's right-hand side, compiled to C.

    Each filter is compiled alone (:func:`fjctl.ccore.diagram.compile_diagram`)
    and its evaluations are looped inside C, so no Python call overhead is
    timed.  CPU time of this thread, so that other processes on the machine do
    not count; the filters take turns in every repeat, and each keeps its best.
    """
    compiled = {}
    for estimator in estimators:
        c = compile_diagram(estimator)
        x, u = estimator.block.x0, np.zeros(3 * n)
        compiled[estimator.name] = functools.partial(c.evaluation_time, 0.0, x, u,
                                                     count=number)
    best = dict.fromkeys(compiled, np.inf)
    for _ in range(repeats):
        for name, timed in compiled.items():
            best[name] = min(best[name], timed() / number)
    return best


t = resp.time
q = signal(resp, "q").T
print(f"{'':30s} {'RMS q_0 - q_hat_0':>18s} {'q_1 - q_hat_1':>14s} {'|q - q_hat|':>12s}"
      f" {'max |q_i - q_hat_i|':>20s}   {'one evaluation':>15s}")
table, largest = {}, {}
times = evaluation_times(filters.values())
for label, estimator in filters.items():
    est = q - signal(resp, f"{estimator.name}_q_hat").T
    table[estimator.name] = np.append(rms(t, est), rms_norm(t, est))
    largest[estimator.name] = np.abs(est).max()
    e1, e2, e = 1e2 * table[estimator.name]
    print(f"{label:30s} {e1:12.4f} e-2 {e2:10.4f} e-2 {e:8.4f} e-2"
          f" {1e3 * largest[estimator.name]:15.2f} mrad   {1e6 * times[estimator.name]:11.2f} us")
saving = 1 - times["ekf_new"] / times["ekf_conv"]
print(f"the new state with (47) saves {100 * saving:.0f} % of the evaluation time "
      f"(paper: about 26 %)")

# %%
# The reproduction's Table 1
# --------------------------
# ``fjctl reproduce`` builds the same diagram with
# :func:`fjctl.experiments.loops.twin_ekf_loop` and computes Table 1 with
# :func:`fjctl.experiments.analysis.estimation_rms`.  We compute its numbers
# here through that API and compare: the same equations, solver and step
# sequence, so the two computations agree to round-off (we allow 1e-9
# relative).  We also compare with the values it published
# (``docs/_static/reproduction/results.json``, key
# ``scenarios/7.2/table1/uncertain_plant``, in rad: per link, then the
# norm).  Across machines and optimisation levels round-off may change the
# solver's steps, which moves these values by about their integration
# error: running the reproduction's diagram with ``rtol = 1e-8`` instead of
# the reproduction's 1e-6 changes them by less than 1e-6 relative, so we
# allow 1e-5.
PUBLISHED = {
    "ekf_conv": (0.0033353727670648488, 0.00404772123066315, 0.005244879279491476),
    "ekf_new": (0.0037373156014846426, 0.0033424502713253093, 0.00501393076551553),
    "ekf_new_exact": (0.006077747768417094, 0.007807418727922047, 0.009894180366741194),
}
config = Section7Config()
settings = (config.seed, config.noise_amplitude, config.ekf_horizon, config.uncertainty,
            config.solver_ekf.method, config.rate)
if settings != (SEED, NOISE, T, 1.2, "RK45", 1000.0):
    raise AssertionError(f"the reproduction's settings changed: seed, noise, horizon, plant "
                         f"scale, solver, rate = {settings}")
run = ekf_comparison_run(RunCache(), config, robot, progress=lambda line: None)
print(f"{'':16s} {'example (1e-2 rad)':>26s} {'reproduction (1e-2 rad)':>26s}"
      f" {'largest relative difference':>28s}")
for name in table:
    entry = estimation_rms(run, f"{name}_q_hat", (0.0, T))
    theirs = np.append(entry["per_link"], entry["norm"])
    print(f"{name:16s} {np.array2string(1e2 * table[name], precision=4):>26s} "
          f"{np.array2string(1e2 * theirs, precision=4):>26s}"
          f" {np.abs(table[name] / theirs - 1).max():28.1e}")
    if not np.allclose(table[name], theirs, rtol=1e-9, atol=0.0):
        raise AssertionError(f"{name}: the example's Table 1 entry {table[name]} differs from "
                             f"the reproduction's {theirs} (rad)")
    if not np.allclose(theirs, PUBLISHED[name], rtol=1e-5, atol=0.0):
        raise AssertionError(f"{name}: the reproduction's Table 1 entry {theirs} no longer "
                             f"matches the published {PUBLISHED[name]} (rad)")

# %%
# What the numbers say
# --------------------
# The conventional filter and the paper's new-state filter with (47)
# estimate the links with nearly the same accuracy, as in Table 1: their RMS
# errors :math:`|q - \hat q|` are within 10 % of each other (the paper's
# within 1 %).  The estimates follow :math:`q`: their largest error stays
# below 10 mrad, and each link's RMS error below a quarter of the RMS of
# :math:`q` itself (the arm moves :math:`\pm 31.8` mrad along (75)).  The
# new-state filter with the exact Jacobian is less accurate than with (47)
# on this 20 % heavier plant, by a factor between 1.5 and 2.5 (as in the
# reproduction's Table 1).  We check these statements:
ratio = table["ekf_conv"][-1] / table["ekf_new"][-1]
if not 1 / 1.1 < ratio < 1.1:
    raise AssertionError(f"the two filters' RMS errors differ by a factor {ratio:.3f}")
q_rms = rms(t, q)
for name in ("ekf_conv", "ekf_new"):
    if not (largest[name] < 10e-3 and np.all(table[name][:n] < q_rms / 4)):
        raise AssertionError(f"{name} does not track q: max error {largest[name]:.3g} rad, "
                             f"RMS error {table[name][:n]} against RMS of q {q_rms} rad")
exact_ratio = table["ekf_new_exact"][-1] / table["ekf_new"][-1]
if not 1.5 < exact_ratio < 2.5:
    raise AssertionError(f"the exact Jacobian's RMS error is {exact_ratio:.2f} times that of (47)")
print(f"RMS conventional / new (47) = {ratio:.3f}; exact / (47) = {exact_ratio:.2f}")

# %%
# The paper measured 6.8 ms against 5.0 ms per evaluation on a 2010 laptop.
# Compiled to C, an evaluation takes about a microsecond, and the new state
# with (47) saves time: the part of the work the simpler Jacobian (47)
# avoids.  The script checks that every evaluation takes less than 50 us and
# that the new state with (47) is the faster.
if not (max(times.values()) < 50e-6 and times["ekf_new"] < times["ekf_conv"]):
    raise AssertionError(f"evaluation times {times} (s): not microseconds, or (47) saves nothing")
