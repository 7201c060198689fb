"""
python-control blocks of your own in a compiled loop
====================================================

A diagram may mix fjctl's blocks with python-control's own.  Here the
paper's controller (SMC+RBF) runs on the estimates of the new-state EKF,
but the EKF sees the motor angles through a user's low-pass filter made with
``control.ss``; and next to it, a user's motor-side PD law made with
``control.nlsys`` replaces the SMC.  :func:`fjctl.simulate` keeps both loops
compiled: the linear filter is evaluated from its matrices by a compiled
kernel, the nonlinear PD is called in Python from inside the compiled loop
(with a :class:`~fjctl.closedloop.PerformanceWarning` saying so), and
``resp.solver["fusion"]`` records which block ran how.  Each fused run is
checked against python-control's own, block-by-block evaluation of the same
diagram.
"""

# %%
# The loop with a measurement filter
# ----------------------------------
# ``tau dtheta_f/dt = theta - theta_f`` between the plant's motor angles and
# the EKF's measurement input; every other connection is the one
# :func:`fjctl.closed_loop` makes.  Connections are written with base
# names (``"smc.qd"`` stands for ``qd[0], qd[1]``).
import warnings

import control as ct
import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.closedloop import PerformanceWarning, closed_loop_x0, signal, simulate
from fjctl.ekf import ekf
from fjctl.reference import paper_trajectory_74, reference_system
from fjctl.smc import smc_controller

robot = fjctl.models.paper_two_link()
n = robot.n
TAU, T = 2e-4, 1.0

lowpass = ct.ss(
    -np.eye(n) / TAU, np.eye(n) / TAU, np.eye(n), np.zeros((n, n)),
    states=[f"theta_f[{i}]" for i in range(n)],
    inputs=[f"theta[{i}]" for i in range(n)],
    outputs=[f"theta_f[{i}]" for i in range(n)],
    name="lowpass",
)
blocks = [
    reference_system(paper_trajectory_74(), name="reference"),
    smc_controller(robot, rbf=True, name="smc"),
    ekf(robot, "new", name="ekf"),
    lowpass,
    fjctl.plant(robot),
]
connections = [[f"smc.{s}", f"reference.{s}"] for s in ("qd", "dqd", "ddqd")]
connections += [[f"smc.{s}", f"ekf.{s}_hat"] for s in ("q", "dq", "theta", "dtheta")]
connections += [
    ["plant.u", "smc.u"],
    ["lowpass.theta", "plant.theta"],
    ["ekf.theta_m", "lowpass.theta_f"],
    ["ekf.dtheta_m", "plant.dtheta"],
    ["ekf.u", "smc.u"],
]
filtered = ct.interconnect(
    blocks, connections=connections, outlist=["plant.q", "smc.u", "ekf.q_hat"],
    outputs=[f"{s}[{i}]" for s in ("q", "u", "q_hat") for i in range(n)],
    check_unused=False, name="ekf_with_lowpass",
)
resp = simulate(filtered, T)
print("what ran how:", resp.solver["fusion"])
assert resp.fused and resp.solver["fusion"]["linear"] == ["lowpass"]
assert not resp.solver["fusion"]["python"]

# %%
# A controller of your own
# ------------------------
# A motor-side PD law, ``u = kp (qd - theta) + kd (dqd - dtheta)``, as a plain
# ``control.nlsys`` with python-control parameters; :func:`fjctl.closed_loop`
# wires it by its signal names, as it wires fjctl's controllers.


def pd_output(t, x, u, params):
    qd, dqd = u[:n], u[n : 2 * n]
    theta, dtheta = u[5 * n : 6 * n], u[6 * n :]
    return params["kp"] * (qd - theta) + params["kd"] * (dqd - dtheta)


pd = ct.nlsys(
    None, pd_output,
    inputs=[f"{s}[{i}]" for s in ("qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta")
            for i in range(n)],
    outputs=[f"u[{i}]" for i in range(n)], params={"kp": 200.0, "kd": 20.0}, name="pd",
)
user_loop = fjctl.closed_loop(robot, pd, estimator=ekf(robot, "new"), name="ekf_with_pd")
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always", PerformanceWarning)
    pd_resp = simulate(user_loop, T)
print(caught[0].message if caught else "no warning")
print("what ran how:", pd_resp.solver["fusion"])
assert pd_resp.solver["fusion"]["python"] == ["pd"]
assert any(issubclass(w.category, PerformanceWarning) for w in caught)

# %%
# The same runs, interpreted
# --------------------------
# ``fused=False`` simulates python-control's interconnected diagram, block by
# block.  Both runs integrate the same right-hand side with the same
# solver, so over a short run they agree to the integration tolerance
# (``rtol = 1e-6`` of :class:`~fjctl.closedloop.SolverSettings`).
for label, diagram in (("low-pass", filtered), ("PD", user_loop)):
    check = simulate(diagram, 0.05, closed_loop_x0(diagram), fused=False)
    short = simulate(diagram, 0.05, closed_loop_x0(diagram))
    gap = float(np.max(np.abs(signal(check, "q") - signal(short, "q"))))
    print(f"{label}: fused against interpreted over 0.05 s, max |q difference| = {gap:.1e} rad")
    assert gap < 1e-5

# %%
# Link angles and their estimates
# -------------------------------
fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5))
for ax, (label, r) in zip(axes, (("SMC+RBF, EKF behind a low-pass", resp),
                                 ("user PD, EKF", pd_resp)), strict=True):
    for i, color in enumerate(("C0", "C1")):
        ax.plot(r.time, signal(r, f"q[{i}]"), color=color, lw=1.5, label=f"q[{i}]")
        ax.plot(r.time, signal(r, f"q_hat[{i}]"), "k--", lw=0.8,
                label="EKF estimates" if i == 0 else None)
    ax.set_title(label, fontsize=10)
    ax.set_ylabel("rad")
    ax.legend(fontsize=8, ncol=4)
axes[-1].set_xlabel("t (s)")
fig.tight_layout()
