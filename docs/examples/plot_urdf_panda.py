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
