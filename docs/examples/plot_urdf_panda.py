r"""
A seven-joint arm from URDF
===========================

:func:`fjctl.urdf.from_urdf` reads the Franka Panda's URDF (the copy that
ships with fjctl, :data:`fjctl.urdf.PANDA_URDF`, from ``example-robot-data``;
the fingers locked), puts a
spring and a motor at each joint and derives the rigid dynamics as
straight-line Newton-Euler code.  The springs and motors here are
illustrative (5000 N m/rad and 0.5 kg m^2 on every joint), not identified
values.  The paper's gains are for its 2-link arm;
:func:`fjctl.gain_design.design_gains` adapts them to this arm at 1 kHz,
and the sampled SMC+RBF loop tracks a sinusoid on every joint.
"""

# %%
# The arm
# -------
import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.gain_design import design_gains
from fjctl.reference import sinusoid
from fjctl.smc import smc_controller
from fjctl.urdf import PANDA_LOCKED, PANDA_URDF, from_urdf

panda = from_urdf(PANDA_URDF, stiffness=5000.0, motor_inertia=0.5, locked=PANDA_LOCKED)
print(panda)
q0 = np.array([0.0, -0.5, 0.0, -2.0, 0.0, 1.5, 0.8])
print("M(q0) diagonal:", np.round(np.diag(panda.M(q0)), 4))
print("G(q0):", np.round(panda.G(q0), 3))

# %%
# Gains for 1 kHz
# ---------------
# The helper keeps ``A_f``, sets ``B_f`` for (58)-(59), checks (57) with the
# Panda's inverse-inertia bound, and lowers the slow adaptation gain: with
# the paper's ``gamma_s = 2000`` the linearised loop of this light arm is
# unstable at every sampling period.
Ts = 1e-3
design = design_gains(panda, Ts, margin=0.2)
print(design.report)
print("changed:", design.changed)
print(f"sampling limit {design.sampling_limit * 1e3:.2f} ms against Ts = {Ts * 1e3:g} ms")
assert design.report.all_hold and design.sampling_limit > 1.2 * Ts
assert "gamma_s" in design.changed

# %%
# The sampled loop tracks
# -----------------------
reference = sinusoid(np.full(7, 0.1), omega=np.pi, phase=np.linspace(0.0, 1.0, 7))
loop = fjctl.closed_loop(panda, smc_controller(panda, gains=design.gains, dt=Ts),
                         plant=panda, reference=reference, dt=Ts)
resp = fjctl.simulate(loop, 5.0)
labels = list(loop.output_labels)
e = np.asarray(resp.outputs)[[labels.index(f"e[{i}]") for i in range(7)]]
settled = resp.time > 1.0
rms = np.sqrt(np.mean(e[:, settled] ** 2))
print(f"tracking error after 1 s: RMS {rms * 1e3:.3f} mrad, "
      f"peak {np.abs(e[:, settled]).max() * 1e3:.3f} mrad")
assert rms < 1e-3

fig, ax = plt.subplots(figsize=(7, 3.5))
for i in range(7):
    ax.plot(resp.time, e[i] * 1e3, label=f"joint {i + 1}")
ax.set_xlabel("time (s)")
ax.set_ylabel("tracking error (mrad)")
ax.set_ylim(-5, 5)
ax.legend(ncol=4, fontsize=8)
fig.tight_layout()

# %%
# The five controllers on the scenario engine
# -------------------------------------------
# :class:`fjctl.scenario.TrackingScenario` builds the Section 7 loop for any
# robot: trajectory (74)'s form on every joint about the Panda's ready
# pose, the paper's disturbance pulse scaled to the arm, gains designed
# for it at 1 kHz (the design above, read back from the cache), and a
# plant whose springs are 20 % stiffer and motors 20 % lighter than the
# model's.  The paper's SMC has no model of gravity but what its RBF
# network learns, and without the network it cannot hold the Panda's
# gravity torques; SMC+RBF tracks best.  SMC+DO, its momentum observer set
# below the arm's elastic modes, stays stable, but through the disturbance
# its error exceeds the reference's whole excursion (``1 / (5 pi)`` = 64
# mrad), as SPC+FFC's does: a study judges such a nominal run
# ``"lost_tracking"``.  The SMC+RBF+EKF loop with the paper's ``Q = R = I``
# per sample and 1e-3 rad encoder noise loses the arm (a study records the
# run as ``"diverged"``); with the covariances of this scenario's physics
# (:meth:`fjctl.scenario.TrackingScenario.filter_covariances`: its
# disturbance torques and its motion) the same loop tracks.
from fjctl.scenario import RobotSpec, TrackingScenario
from fjctl.urdf import PANDA_LOCKED, PANDA_READY, PANDA_URDF

panda_spec = RobotSpec(urdf=str(PANDA_URDF), stiffness=5000.0, motor_inertia=0.5,
                       locked=PANDA_LOCKED)
peaks = {}
fig, ax = plt.subplots(figsize=(7, 3.5))
runs = [(c, "paper") for c in ("smc", "smc_rbf", "smc_do", "spc_ffc", "smc_rbf_ekf")]
for controller, covariances in [*runs, ("smc_rbf_ekf", "physical")]:
    scenario = TrackingScenario(robot=panda_spec, controller=controller, Ts=Ts, horizon=3.0,
                                t_on=1.5, disturbance_duration=0.75, offset=PANDA_READY,
                                scale_K=1.2, scale_J=0.8, ekf_covariances=covariances)
    if controller == "smc_rbf_ekf":
        controller = f"smc_rbf_ekf ({covariances} Q)"
    loop, x0, info = scenario.build()
    try:
        resp = fjctl.simulate(loop, scenario.horizon, x0)
    except fjctl.SimulationError as exc:
        peaks[controller] = float("inf")
        print(f"{controller}: {exc}")
        continue
    err = np.abs(fjctl.signal(resp, "qd") - fjctl.signal(resp, "q")).max(axis=0)
    peaks[controller] = float(err[resp.time > 0.5].max())
    ax.semilogy(resp.time, err, label=controller)
    print(f"{controller}: peak error after 0.5 s {peaks[controller] * 1e3:.1f} mrad")
ax.axvspan(1.5, 2.25, color="0.9")
ax.set_xlabel("time (s)")
ax.set_ylabel("worst joint |q_d - q| (rad)")
ax.legend(fontsize=8)
fig.tight_layout()
excursion = 1.0 / (5.0 * np.pi)
assert peaks["smc_rbf"] < excursion < peaks["smc_do"] < peaks["smc"] < float("inf")
assert excursion < peaks["spc_ffc"] < float("inf") and peaks["smc"] > 0.3
assert peaks["smc_rbf_ekf (paper Q)"] == float("inf")
assert peaks["smc_rbf_ekf (physical Q)"] < excursion
