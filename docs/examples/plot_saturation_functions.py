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
from scipy.optimize import brentq

from fjctl.metrics import total_variation_rate
from fjctl.saturation import SATURATION_KINDS, get_saturation

if len(SATURATION_KINDS) != 5:
    raise AssertionError(f"expected five saturation kinds, got {SATURATION_KINDS}")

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
# We check what the plots show: ``atan`` stays inside :math:`\pm\pi/2` and
# approaches it (at :math:`s = 10^6` it is within :math:`10^{-5}` of
# :math:`\pi/2`, as :math:`\pi/2 - \arctan x \approx 1/x`), and its slope at 0,
# a central difference with step :math:`10^{-7}/\mathrm{factor}`, is the factor
# to :math:`10^{-12}` relative (the difference's truncation error is
# :math:`(10^{-7})^2/3` relative, and there is no cancellation: ``atan`` is odd).
wide = np.linspace(-1e6, 1e6, 20001)
if not (np.abs(atan(wide)).max() < np.pi / 2 and np.pi / 2 - atan(1e6) < 1e-5):
    raise AssertionError(f"atan's range is not +-pi/2: max |atan| = {np.abs(atan(wide)).max()!r}")
for factor in (0.5, 1.0, 5.0, 50.0):
    h = 1e-7 / factor
    slope = (atan(h, factor) - atan(-h, factor)) / (2 * h)
    if abs(slope - factor) > 1e-12 * factor:
        raise AssertionError(f"slope of atan at 0 with factor {factor:g} is {slope!r}")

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
late = t >= 1.0
residual, variation, switches = {}, {}, {}
for kind, factor in cases:
    s_hist, v_hist = reaching(kind, factor)
    label = f"{kind}, factor {factor:g}"
    axes[0].plot(t, s_hist, label=label, lw=0.8)
    axes[1].plot(t, v_hist, label=label, lw=0.8)
    residual[kind, factor] = np.abs(s_hist[late]).max()
    variation[kind, factor] = total_variation_rate(t, v_hist, 1.0, t[-1])
    # sign changes of s per second after 1 s
    switches[kind, factor] = np.count_nonzero(np.diff(np.sign(s_hist[late]))) / (t[-1] - 1.0)
    print(f"{label:16s} {residual[kind, factor]:18.4f} {variation[kind, factor]:22.1f}")
axes[0].set_ylim(-0.3, 0.3)
axes[0].set_ylabel("s")
axes[1].set_ylabel("-eps sat(s) - B s")
axes[1].set_xlabel("t (s)")
axes[1].legend(fontsize="small", ncol=2)
axes[1].set_xlim(0.9, 1.4)

# %%
# We check the story the table tells.  ``sign`` switches at the sampling
# rate: after the first second, :math:`s` changes sign more than 400 times
# per second (of at most 1000 at 1 kHz), and the total
# variation of its control is more than 100 times that of every smooth
# function.  A smooth function instead settles where the reaching law
# balances the disturbance, :math:`\epsilon\,\mathrm{sat}(s) + Bs = d`; at the
# peak :math:`d = 5` this quasi-static residual :math:`s^*` is what the
# simulation shows, within 10 % (the disturbance, at 1 Hz, is slow against
# the reaching law's rate :math:`\epsilon\,\mathrm{factor} + B` of 20-210 1/s,
# so the lag is small), and raising the factor of ``atan`` from 1 to 20 shrinks
# it about ninefold.


def balance(s_k, kind, factor, d=5.0):
    """Reaching law plus disturbance, zero at the quasi-static residual."""
    return d - eps * float(get_saturation(kind)(s_k, factor)) - B * s_k


print(f"sign: {switches['sign', 1.0]:.0f} sign changes of s per second after 1 s")
if switches["sign", 1.0] < 400:
    raise AssertionError(f"sign switches only {switches['sign', 1.0]:.0f} times per second")
for kind, factor in cases[1:]:
    ratio = variation["sign", 1.0] / variation[kind, factor]
    if ratio < 100:
        raise AssertionError(f"{kind}, factor {factor:g}: total variation only {ratio:.1f} "
                             "times below that of sign")
    s_star = brentq(balance, 0.0, 1.0, args=(kind, factor))
    print(f"{kind}, factor {factor:g}: residual {residual[kind, factor]:.4f}, "
          f"quasi-static s* = {s_star:.4f}")
    if abs(residual[kind, factor] - s_star) > 0.1 * s_star:
        raise AssertionError(f"{kind}, factor {factor:g}: residual {residual[kind, factor]:.4f} "
                             f"is not the quasi-static {s_star:.4f} to 10 %")
if not residual["atan", 20.0] < residual["atan", 1.0] / 5:
    raise AssertionError(f"a larger factor does not shrink atan's residual: {residual}")
