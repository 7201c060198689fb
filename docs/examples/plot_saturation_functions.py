"""
Choosing a saturation function
==============================

The reaching laws (21) and (25), :math:`\\dot s = -\\epsilon\\,\\mathrm{sat}(s) - Bs`,
replace the discontinuous :math:`\\mathrm{sign}(s)` of classical sliding-mode
control by a smooth saturation with an adjustable factor.  Section 7 uses
:math:`\\arctan` as printed, whose range is :math:`\\pm\\pi/2`
(:ref:`choice-saturation`).  :mod:`fjctl.saturation` provides five kinds.
"""

# %%
# The functions
# -------------
import matplotlib.pyplot as plt
import numpy as np

from fjctl.metrics import total_variation_rate
from fjctl.saturation import SATURATION_KINDS, get_saturation

s = np.linspace(-4, 4, 801)
fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), layout="constrained")
for kind in SATURATION_KINDS:
    axes[0].plot(s, get_saturation(kind)(s), label=kind)
axes[0].set_title("factor 1")
atan = get_saturation("atan")
for factor in (0.5, 1.0, 5.0, 50.0):
    axes[1].plot(s, atan(s, factor), label=f"atan, factor {factor:g}")
axes[1].plot(s, np.pi / 2 * np.sign(s), "k:", label="(pi/2) sign")
axes[1].set_title("atan: the factor is the slope at 0")
for ax in axes:
    ax.set_xlabel("s")
    ax.legend(fontsize="small")
axes[0].set_ylabel("sat(s)")

# %%
# Their effect on a sampled reaching law
# --------------------------------------
# A scalar sliding variable under the reaching law with
# :math:`\epsilon = 10`, :math:`B = 10` and a disturbance
# :math:`d(t) = 5\sin(2\pi t)` the switching term must reject, with the control
# computed at 1 kHz and held between samples, as a digital controller does.
# With ``sign`` the sampled switching chatters at the sampling rate; the
# smooth functions trade that for a small residual :math:`s`, which a larger
# factor shrinks.
eps, B, dt = 10.0, 10.0, 1e-3
t = np.arange(0.0, 2.0, dt)
disturbance = 5.0 * np.sin(2 * np.pi * t)


def reaching(kind, factor):
    sat = get_saturation(kind)
    s_k, s_hist, v_hist = 1.0, [], []
    for d in disturbance:
        v = -eps * float(sat(s_k, factor)) - B * s_k
        s_hist.append(s_k)
        v_hist.append(v)
        s_k += dt * (v + d)
    return np.array(s_hist), np.array(v_hist)


cases = [("sign", 1.0), ("sat", 20.0), ("tanh", 20.0), ("atan", 1.0), ("atan", 20.0)]
fig, axes = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5), layout="constrained")
print(f"{'':16s} {'max |s| after 1 s':>18s} {'TV of control (1/s^2)':>22s}")
for kind, factor in cases:
    s_hist, v_hist = reaching(kind, factor)
    label = f"{kind}, factor {factor:g}"
    axes[0].plot(t, s_hist, label=label, lw=0.8)
    axes[1].plot(t, v_hist, label=label, lw=0.8)
    late = t >= 1.0
    print(f"{label:16s} {np.abs(s_hist[late]).max():18.4f} "
          f"{total_variation_rate(t, v_hist, 1.0, t[-1]):22.1f}")
axes[0].set_ylim(-0.3, 0.3)
axes[0].set_ylabel("s")
axes[1].set_ylabel("-eps sat(s) - B s")
axes[1].set_xlabel("t (s)")
axes[1].legend(fontsize="small", ncol=2)
axes[1].set_xlim(0.9, 1.4)
