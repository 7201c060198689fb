"""
A small study on Dask: SMC against SMC+RBF over payloads and model errors
=========================================================================

A study (:mod:`fjctl.studies`) runs one scenario for several controllers
over a space of parameters and collects one table row per run.  Here two
controllers of Section 7, SMC and SMC+RBF, sampled at 0.2 ms, meet five
random plants: a payload of 0-2 kg at the tip of the last link, and
:math:`M`, :math:`C` and :math:`G` each scaled by a factor of 0.8-1.2.
The same five plants for both controllers (common random numbers), so each
plant gives a paired comparison.  The ``rms_e`` box plot and the Pareto
front of tracking against chattering come from the results table.
"""

# %%
# The study
# ---------
# The space draws four parameters per sample from sample ``j``'s own
# generator, ``default_rng(SeedSequence(seed).spawn(samples)[j])``; the
# disturbance (the paper's 15 N m and 5 N m) acts from 0.9 s for 0.4 s.
# Tracking is measured over the whole 1.5 s, the maximum deviation from
# the onset of the disturbance, and the chattering of the torque in
# ``[chatter_start, t_on] = [0.3, 0.9]`` s, after the transient and before
# the disturbance (:ref:`studies`).  Whether a run kept tracking is judged
# over ``[settle_time, horizon] = [0.5, 1.5]`` s: with a payload of nearly
# 2 kg the transient from the arm at rest lasts past 0.3 s, and an error
# that is still decaying there is no loss of tracking.
import distributed
import matplotlib.pyplot as plt
import numpy as np

from fjctl import studies
from fjctl.studies import plots

spec = studies.StudySpec(
    name="payload",
    controllers=["smc", "smc_rbf"],
    samples=5,
    seed=7,
    space={
        "payload": studies.Uniform(0.0, 2.0),
        "scale_M": studies.Uniform(0.8, 1.2),
        "scale_C": studies.Uniform(0.8, 1.2),
        "scale_G": studies.Uniform(0.8, 1.2),
        "disturbance_duration": [0.4],  # a grid of one value: one cell
    },
    settings={"horizon": 1.5, "Ts": 2e-4, "t_on": 0.9, "chatter_start": 0.3,
              "settle_time": 0.5},
    metrics=["rms_e", "max_deviation", "tv_u", "hf_u"],
)
print(f"{spec.n_runs} runs: {len(spec.controllers)} controllers x "
      f"{len(spec.space.cells())} cell x {spec.samples} samples")

# %%
# Running it
# ----------
# By default :func:`~fjctl.studies.run_study` starts a local Dask cluster
# with one worker process per core, and ``scheduler="tcp://HOST:8786"``
# runs on a cluster started elsewhere.  This page is built inside the
# documentation's build, so the example hands it an in-process client
# with a single worker thread instead: the runs execute in this process.
# Each controller's loop is compiled by its first run; the other runs
# reuse it.
# (The dashboard takes any free port: ":0".)
with distributed.Client(processes=False, n_workers=1, threads_per_worker=1,
                        dashboard_address=":0") as client:
    result = studies.run_study(spec, client=client, figures=False, progress=False)
table = result.table

# %%
# The table has one row per run: identification, every parameter's value
# in the run (the ones the study does not vary at their defaults), the
# metrics (per link, and the worst link without an index), the tracking
# error after the settle time with the limits of lost tracking, the
# consistency record of a discrete EKF (NaN here: these loops have none),
# and how the run ended.
identification = ["run", "controller", "cell", "sample", "chunk"]
inputs = list(studies.PARAMETERS)
tracking = ["tracking_rms", "tracking_peak", "reference_rms", "reference_peak",
            "rms_limit", "peak_limit"]
consistency = list(studies.scenario.CONSISTENCY_COLUMNS)
outcome = ["status", "reason", "evaluations", "solver", "wall_time_s", "worker"]
known = identification + inputs + tracking + consistency + outcome
metrics = [c for c in table.columns if c not in known]
for name, columns in (("identification", identification), ("inputs", inputs),
                      ("metrics", metrics), ("tracking", tracking),
                      ("consistency", consistency), ("outcome", outcome)):
    print(f"{name:>15}: {', '.join(columns)}")
assert list(table.columns) == (identification + inputs + metrics + tracking + consistency
                               + outcome)
assert table[consistency].isna().all().all()
assert metrics == [f"{m}{link}" for m in spec.metrics for link in ("[0]", "[1]", "")]
print()
print(table[["controller", "sample", "payload", "scale_M", "rms_e", "max_deviation",
             "tv_u", "status"]].to_string(index=False, float_format="{:.4g}".format))

# Every run finished and kept tracking: none lost tracking, diverged or
# failed.  Each controller also ran once on the nominal arm
# (``result.nominal``); a run would have lost tracking with an error after
# the settle time beyond ten times that nominal run's and beyond the
# reference's own RMS or peak.
assert (table["status"] == "ok").all(), table.loc[table["status"] != "ok", "reason"]
assert len(table) == spec.n_runs
assert (table["tracking_rms"] <= table["rms_limit"]).all()
assert (table["tracking_peak"] <= table["peak_limit"]).all()
for name, nominal in result.nominal.items():
    print(f"nominal {name:>8}: tracking RMS {nominal['tracking_rms']:.3g} rad, peak "
          f"{nominal['tracking_peak']:.3g} rad after {spec.settings.settle:g} s")

# %%
# Tracking across the plants
# --------------------------
# The box plot shows ``rms_e``, the RMS tracking error of the worse link,
# per controller over the five plants.  The RBF compensation learns what
# the nominal model misses -- the payload, the model errors, the
# disturbance -- and SMC+RBF's RMS error is below two thirds of SMC's on
# every plant, not only in the median: the samples are paired, and the
# ratio holds plant by plant.  Its largest deviation under the disturbance
# is more than five times smaller.
fig, ax = plt.subplots(figsize=(5, 3.5), constrained_layout=True)
plots.metric_distributions(table, "rms_e", ax=ax)

smc = table[table.controller == "smc"].set_index("sample")
rbf = table[table.controller == "smc_rbf"].set_index("sample")
assert (smc.payload == rbf.payload).all()  # common random numbers
ratio = smc.rms_e / rbf.rms_e
print("rms_e of SMC / rms_e of SMC+RBF, plant by plant:",
      ", ".join(f"{r:.2f}" for r in ratio))
assert (ratio > 1.5).all()
assert (smc.max_deviation > 5.0 * rbf.max_deviation).all()

# %%
# Tracking against chattering
# ---------------------------
# The better tracking is paid for in the torque: SMC+RBF's total variation
# rate of ``u`` in the chattering window is higher than SMC's on every
# plant.  Neither controller dominates
# the other: on the Pareto front of tracking against chattering, SMC's
# runs hold the low-chattering end and SMC+RBF's the low-error end.  Each
# controller's front (the line) joins its runs that none of its other runs
# beats on both criteria.  SMC+RBF's front is a single run: on the plant
# with the lightest payload it tracks best and chatters least.
fig, ax = plt.subplots(figsize=(6, 4.5), constrained_layout=True)
plots.pareto_front(table, ax=ax)

print("tv_u of SMC+RBF / tv_u of SMC, plant by plant:",
      ", ".join(f"{r:.2f}" for r in rbf.tv_u / smc.tv_u))
assert (rbf.tv_u > smc.tv_u).all()
assert smc.tv_u.max() < rbf.tv_u.min() and rbf.rms_e.max() < smc.rms_e.min()
front = plots.pareto_indices(table.rms_e.to_numpy(), table.tv_u.to_numpy())
assert set(table.controller.iloc[front]) == {"smc", "smc_rbf"}  # both on the joint front
rbf_front = plots.pareto_indices(rbf.rms_e.to_numpy(), rbf.tv_u.to_numpy())
assert rbf_front.tolist() == [int(np.argmin(rbf.payload.to_numpy()))]

# %%
# The summary
# -----------
# ``result.summary`` is the JSON summary a study writes to ``summary.json``:
# per controller, the count of each status and the statistics of every
# metric over the finished runs, the nominal runs, and the record of the
# execution.
for group in result.summary["groups"]:
    stats = group["metrics"]["rms_e"]
    print(f"{group['key']['controller']:>8}: {group['statuses']}, rms_e median "
          f"{stats['median']:.3g} rad (min {stats['min']:.3g}, max {stats['max']:.3g})")
    assert np.isclose(stats["median"],
                      table.loc[table.controller == group["key"]["controller"], "rms_e"].median(),
                      rtol=0, atol=0)
assert set(result.summary["nominal"]) == {"smc", "smc_rbf"}
# the study's chunks, and the nominal runs' own
print(f"{result.summary['execution']['chunks']} chunks of at most {spec.chunk_size} runs")
