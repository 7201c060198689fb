"""
Tuning with the stability conditions in view
============================================

Theorem 2 requires (51) and Theorem 3 requires (57)-(59) of the fast gains
:math:`A_f`, :math:`B_f` (and of :math:`B_s` and :math:`M` for (57)).
:mod:`fjctl.gains` evaluates the margins, the left-hand sides of the
conditions, which are positive exactly when a condition holds.  Here they
are mapped over scalar fast gains, with Section 7's choice marked.
"""

import matplotlib.pyplot as plt
import numpy as np

import fjctl
from fjctl.gains import (
    PAPER_GAINS,
    condition_51,
    condition_57,
    condition_58,
    condition_59,
    inverse_mass_bound,
)

robot = fjctl.models.paper_two_link()
bound = inverse_mass_bound(robot)        # max over q of sigma_max(M(q)^-1)
print(f"sigma_max(M^-1) <= {bound:.4f}")

A_f = np.geomspace(1.0, 1e4, 121)
B_f = np.geomspace(1.0, 1e4, 121)
conditions = {
    "(51)": lambda a, b: condition_51(a, b),
    "(57)": lambda a, b: condition_57(PAPER_GAINS.B_s, b, a, bound),
    "(58)": lambda a, b: condition_58(a, b),
    "(59)": lambda a, b: condition_59(a, b),
}
holds = {key: np.array([[f(a, b) > 0 for a in A_f] for b in B_f]) for key, f in conditions.items()}
every = np.logical_and.reduce(list(holds.values()))

fig, ax = plt.subplots(figsize=(6, 5), layout="constrained")
ax.contourf(A_f, B_f, every, levels=[0.5, 1.5], colors=["#cde5c8"])
for (key, mask), color in zip(holds.items(), ("C0", "C1", "C2", "C3"), strict=True):
    ax.contour(A_f, B_f, mask.astype(float), levels=[0.5], colors=color)
    ax.plot([], [], color=color, label=f"boundary of {key}")
ax.plot(float(PAPER_GAINS.A_f), float(PAPER_GAINS.B_f), "k*", ms=12, label="Section 7")
ax.set_xscale("log")
ax.set_yscale("log")
ax.set_xlabel("A_f")
ax.set_ylabel("B_f")
ax.set_title("all conditions hold in the shaded region")
ax.legend(loc="lower right", fontsize="small")

# %%
# For scalar gains (58) reads :math:`B_f > A_f/2` and (59)
# :math:`B_f < \frac34 A_f`: :math:`A_f` must lie between :math:`\frac43 B_f`
# and :math:`2B_f`, a wedge in the log-log plane.  (51) and (57) are weaker.
# Section 7's :math:`A_f = 400`, :math:`B_f = 250` sits inside the wedge.
for key, f in conditions.items():
    print(key, f"margin at Section 7: {f(PAPER_GAINS.A_f, PAPER_GAINS.B_f):.4g}")

# %%
# We check these statements on the grid.  The margins of (58) and (59)
# agree point by point with the two inequalities (no grid point lies on a
# boundary: the ratios 2 and 4/3 are not powers of the grid's step
# :math:`10^{1/30}`); wherever both hold, (51) and (57) hold too, so the
# shaded region is the wedge; and every margin is positive at Section 7's
# gains.
a_grid, b_grid = np.meshgrid(A_f, B_f)  # rows follow B_f, as in ``holds``
wedge = (b_grid > a_grid / 2) & (b_grid < 0.75 * a_grid)
for key, expected in (("(58)", b_grid > a_grid / 2), ("(59)", b_grid < 0.75 * a_grid)):
    wrong = np.count_nonzero(holds[key] != expected)
    if wrong:
        raise AssertionError(f"{key} disagrees with its scalar form at {wrong} grid points")
if not np.array_equal(every, wedge):
    raise AssertionError(f"the conditions together are not the wedge: "
                         f"{np.count_nonzero(every != wedge)} grid points differ")
margins = {key: f(PAPER_GAINS.A_f, PAPER_GAINS.B_f) for key, f in conditions.items()}
if min(margins.values()) <= 0:
    raise AssertionError(f"a condition fails at Section 7's gains: {margins}")
