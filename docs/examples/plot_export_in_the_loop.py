r"""
The exported controller in the loop
===================================

:func:`fjctl.export_c` writes the paper's SMC+RBF+EKF, sampled at 0.1 ms,
as a standalone C99 library (:ref:`deploying`).  This page exports it,
compiles it, puts the compiled ``NAME_step`` in place of the Python
controller and filter in the Section 7 loop -- with the 20 % model error,
the encoder noise and the disturbance pulse -- and compares that loop with
the loop of fjctl's own blocks.
"""

# %%
# Export and compile
# ------------------
# The export writes ``arm.h``, ``arm.c`` and the build files; ``load()``
# compiles ``arm.c`` with fjctl's compiler and calls it through cffi.
import tempfile
import warnings
from pathlib import Path

import control as ct
import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.closedloop import PerformanceWarning
from fjctl.ekf import ekf
from fjctl.export import exported_block
from fjctl.reference import paper_trajectory_74
from fjctl.signals import disturbance_pulse, measurement_noise

robot = fjctl.models.paper_two_link()
Ts, horizon, n = 1e-4, 1.0, robot.n
controller = fjctl.smc_controller(robot, dt=Ts)
estimator = ekf(robot, "new", "paper", dt=Ts)
out = Path(tempfile.mkdtemp()) / "arm"
export = fjctl.export_c(controller, estimator=estimator, out=out, name="arm")
print(sorted(p.name for p in export.files))
for key, value in export.figures.items():
    print(f"{key}: {value}")
library = export.load()
assert library.init() == 0

# %%
# The Python loop and the loop with the exported C
# ------------------------------------------------
# The same plant, reference, noise and disturbance blocks; in the second
# loop one python-control block calls ``arm_step`` each sample in place of
# the controller and the EKF.  Both start from the same state.
plant = fjctl.plant(robot.perturbed(1.2, 1.2, 1.2), dt=Ts, disturbance=disturbance_pulse(n))
noise = measurement_noise(n, 1e-3, duration=horizon + 0.5, seed=0, dt=Ts, rate=1.0 / Ts)
loop = fjctl.closed_loop(robot, controller, plant=plant, estimator=estimator,
                         reference=paper_trajectory_74(), noise=noise, dt=Ts)
python = fjctl.simulate(loop, horizon)

block = exported_block(library, name="exported")
others = [s for s in loop.syslist if s.name not in ("smc", "ekf")]
connections = [[f"exported.{s}[{i}]", f"reference.{s}[{i}]"]
               for s in ("qd", "dqd", "ddqd") for i in range(n)]
connections += [[f"exported.{m}[{i}]", f"plant.{s}[{i}]", f"noise.n_{s}[{i}]"]
                for m, s in (("theta_m", "theta"), ("dtheta_m", "dtheta")) for i in range(n)]
connections += [[f"plant.u[{i}]", f"exported.u[{i}]"] for i in range(n)]
in_the_loop = ct.interconnect([*others, block], connections=connections,
                              outlist=[f"plant.q[{i}]" for i in range(n)]
                              + [f"exported.u[{i}]" for i in range(n)],
                              dt=Ts, check_unused=False, name="in_the_loop")
# The initial state: each block's, in the new diagram's order.
x0_python = fjctl.closed_loop_x0(loop)
parts = {s.name: x0_python[loop.state_offset[b]:loop.state_offset[b] + s.nstates]
         for b, s in enumerate(loop.syslist)}
x0 = np.concatenate([parts[s.name] for s in others] + [parts["smc"], parts["ekf"]])
# fjctl.simulate compiles the fjctl blocks to C and calls the exported
# block back each sample (it warns that it calls a Python block: here that
# block is the point).
with warnings.catch_warnings():
    warnings.simplefilter("ignore", PerformanceWarning)
    exported = fjctl.simulate(in_the_loop, horizon, x0=x0)

# %%
# They agree
# ----------
# The link angles of the two loops agree to 1e-9 of their range over the
# run (the exported C is the C the simulation runs, compiled on its own).
labels = list(loop.output_labels)
q_python = np.asarray(python.outputs)[[labels.index(f"q[{i}]") for i in range(n)]]
q_exported = np.asarray(exported.outputs)[:n]
difference = np.max(np.abs(q_exported - q_python), axis=1) / np.max(np.abs(q_python), axis=1)
print("largest relative difference of q:", difference)
assert np.all(difference < 1e-9)

fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for i in range(n):
    axes[0].plot(python.time, q_python[i], label=f"q[{i}], fjctl blocks")
    axes[0].plot(exported.time, q_exported[i], "--", label=f"q[{i}], exported C")
    axes[1].semilogy(python.time, np.abs(q_exported[i] - q_python[i]) + 1e-300,
                     label=f"|difference| q[{i}]")
axes[0].set_ylabel("link angle (rad)")
axes[1].set_ylabel("difference (rad)")
axes[1].set_xlabel("time (s)")
axes[0].legend(fontsize=8)
axes[1].legend(fontsize=8)
fig.tight_layout()
