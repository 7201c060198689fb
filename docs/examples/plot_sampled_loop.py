"""
The paper's loop in sampled data: the stable period and the boundary layer
==========================================================================

The controller of Section 7 run digitally: the plant sampled with a
zero-order hold, SMC+RBF evaluated once per period (:mod:`fjctl.digital`).
First the largest stable sampling period of the paper's gains, found from
the linearised sampled loop, and what happens on either side of it; then
what the width of the boundary layer of ``sat`` does to the torque at a
stable period: with the paper's ``atan`` of unit width the torque is smooth,
with a layer a thousand times thinner the sliding-mode law switches at full
scale from sample to sample.
"""

# %%
# The largest stable period
# -------------------------
# :func:`fjctl.digital.sampling_limit` linearises the sampled loop at rest
# (plant sampled exactly, controller from its own kernels) and bisects the
# period at which the spectral radius reaches one.
import warnings

import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.digital import SamplingPeriodWarning, sampling_limit
from fjctl.metrics import total_variation_rate

robot = fjctl.models.paper_two_link()
plant = robot.perturbed(1.2, 1.2, 1.2)  # the 20 % uncertainty of Section 7.1
limit = sampling_limit(fjctl.smc_controller(robot))
print(limit.summary())

# %%
# Inside the limit the loop tracks; beyond it, it diverges.  A period a third
# of the limit leaves room for a one-sample computational delay, which about
# halves it.
T = 1.0
inside, beyond = 1e-4, 1.3 * limit.Ts_max
assert inside < limit.Ts_max / 2 < beyond

loop = fjctl.closed_loop(robot, plant=plant, dt=inside)
resp = fjctl.simulate(loop, T)
error = fjctl.signal(resp, "qd") - fjctl.signal(resp, "q")
print(f"Ts = {inside * 1e3:g} ms: max |e| after 0.5 s = "
      f"{np.abs(error[:, resp.time > 0.5]).max():.2e} rad")
assert np.abs(error[:, resp.time > 0.5]).max() < 0.05

with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always", SamplingPeriodWarning)
    unstable = fjctl.closed_loop(robot, plant=plant, dt=beyond)
assert any(issubclass(w.category, SamplingPeriodWarning) for w in caught)
try:
    fjctl.simulate(unstable, T)
except fjctl.SimulationError as exc:
    print(f"Ts = {beyond * 1e3:.3g} ms: {exc}")
else:
    raise AssertionError("the loop beyond the stability limit should diverge")

# %%
# The width of the boundary layer
# -------------------------------
# The same stable loop at ``eps_s = 50``, with ``sat = atan(s / width)``:
# the paper's unit width, and a width of 0.001 (saturation factors 1 and
# 1000 on both sliding variables, parameters of the block).  The thin
# layer's chattering comes in bursts; the plot shows 10 ms around its
# largest torque jump.
thin = {"smc.eps_s": 50.0, "smc.sat_factor_s": 1e3, "smc.sat_factor_f": 1e3}
wide = {"smc.eps_s": 50.0}
runs = {label: fjctl.simulate(loop, T, params=p) for label, p in
        (("width 1 (atan, as printed)", wide), ("width 0.001", thin))}

# Show 10 ms around the thin layer's largest jump of the torque after 0.5 s.
thin_run = runs["width 0.001"]
late = np.nonzero(thin_run.time[1:] > 0.5)[0] + 1
jumps = np.abs(np.diff(fjctl.signal(thin_run, "u")[0]))[late - 1]
centre = float(thin_run.time[late[int(np.argmax(jumps))]])
window = (centre - 0.005, centre + 0.005)
fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 4.5), constrained_layout=True)
for ax, (label, r) in zip(axes, runs.items(), strict=True):
    keep = (r.time >= window[0]) & (r.time <= window[1])
    ax.step(r.time[keep] * 1e3, fjctl.signal(r, "u")[0, keep], where="post", lw=0.8)
    ax.set_ylabel("u[0] (N m)")
    ax.set_title(f"SMC+RBF, eps_s = 50, Ts = 0.1 ms, {label}", fontsize=9)
axes[-1].set_xlabel("t (ms)")

tv = {label: total_variation_rate(r.time, fjctl.signal(r, "u").T, 0.5, T).mean()
      for label, r in runs.items()}
shown = {label: total_variation_rate(r.time, fjctl.signal(r, "u").T, *window).mean()
         for label, r in runs.items()}
for label, value in tv.items():
    print(f"{label}: total variation rate of u = {value:.3g} N m/s")
# The thin layer chatters: its torque varies orders of magnitude faster,
# over the second and in the window plotted.
assert tv["width 0.001"] > 100 * tv["width 1 (atan, as printed)"]
assert shown["width 0.001"] > 100 * shown["width 1 (atan, as printed)"]
