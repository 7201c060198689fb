r"""Gains for another arm: conditions (51), (57)-(59) with a margin, and the sampling limit.

The paper's gains are for its 2-link arm.  :func:`design_gains` chooses,
for a robot and a sampling period ``Ts``, gains that satisfy the conditions
of Theorems 2 and 3 with a stated relative margin and whose sampled loop is
stable at ``Ts`` with the same margin, starting from the paper's values
(:data:`fjctl.gains.PAPER_GAINS`) and changing only what the conditions and
the sampling limit ask for:

* ``B_f = x A_f`` with ``x = (3/16)^(1/3) = 0.572``.  For scalar gains
  ``a = A_f``, ``b = B_f``, (58) is ``b > a / 2`` and (59) is
  ``b < 3 a / 4``; their relative margins ``1 - a^2 / (4 b^2)`` and
  ``1 - 4 b / (3 a)`` are equal (0.237) at this ``x``, the most both can
  have at once.  (51), ``b > a / 8``, then holds with margin 0.78.
  ``A_f`` keeps the paper's value: the conditions fix only the ratio.
* ``B_s`` is raised, if need be, until (57) holds with the margin:
  ``B_s b a^2 >= sigma_max(M^-1)^2 / (1 - margin)``, with the bound of
  :func:`fjctl.gains.inverse_mass_bound` over the workspace.
* ``gamma_s`` of the slow weight law (35) is lowered tenfold at a time
  while the loop linearised at the start of the trajectory is unstable at
  every sampling period: on a light arm (a large ``sigma_max(M^-1)``, the
  Panda's wrist) the paper's ``gamma_s = 2000`` makes the weight law and the
  slow surface an unstable loop, which (51) and (57)-(59), conditions on
  the approximation error rather than on the adaptation, do not see.
* ``K_d`` of the fast law (27) is lowered, if need be, until the sampling
  limit of the linearised loop (:func:`fjctl.digital.stability.sampling_limit`)
  exceeds ``Ts (1 + margin)``: the limit is inversely proportional to
  ``K_d`` for these laws (the fast law's derivative term acts on the spring
  torque's rate, the stiffest part of the loop); on the three-link arm,
  halving or doubling ``A_f``, ``K_p``, ``A_s``, ``B_s`` or ``eps_s`` left it
  where it was.

The relative margin of a condition ``P - N > 0`` (``P`` its positive term)
is ``(P - N) / P``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._validate import as_float, as_period
from .gains import (
    PAPER_GAINS,
    PaperGains,
    StabilityReport,
    inverse_mass_bound,
    stability_conditions,
)
from .robot import FlexibleJointRobot

__all__ = ["FAST_RATIO", "MAX_CONDITION_MARGIN", "GainDesign", "design_gains", "relative_margins"]

#: ``B_f / A_f`` that gives (58) and (59) equal relative margins.
FAST_RATIO = (3.0 / 16.0) ** (1.0 / 3.0)
#: Their common relative margin there: the most scalar gains can give both.
MAX_CONDITION_MARGIN = 1.0 - 1.0 / (4.0 * FAST_RATIO**2)

#: Attempts at lowering K_d before :func:`design_gains` gives up.
_SAMPLING_ATTEMPTS = 8
#: Tenfold reductions of gamma_s tried while the loop is unstable at every period.
_ADAPTATION_STEPS = 4


@dataclass(frozen=True)
class GainDesign:
    """Gains from :func:`design_gains` and the margins they achieve.

    Attributes
    ----------
    gains : PaperGains
    report : StabilityReport
        The margins of (51), (57)-(59) (:func:`fjctl.gains.stability_conditions`).
    relative_margins : dict of str to float
        Each condition's margin over its positive term.
    sampling_limit : float
        The largest stable sampling period of the linearised loop (s).
    ts : float
        The period designed for (s).
    changed : dict of str to (float, float)
        The gains changed from the starting ones: ``name -> (before, after)``.
    """

    gains: PaperGains
    report: StabilityReport
    relative_margins: dict[str, float]
    sampling_limit: float
    ts: float
    changed: dict[str, tuple[float, float]]


def _scalar(value: Any, name: str) -> float:
    arr = np.asarray(value, dtype=float)
    if arr.ndim and not np.allclose(arr, arr.reshape(-1)[0]):
        raise ValueError(f"design_gains starts from scalar gains; {name} is {arr}")
    return float(arr.reshape(-1)[0])


def relative_margins(gains: PaperGains, sigma_max_minv: float) -> dict[str, float]:
    """Each of (51), (57)-(59) as its margin over its positive term.

    Parameters
    ----------
    gains : PaperGains
    sigma_max_minv : float
        The bound on ``sigma_max(M^-1)`` of (57).

    Returns
    -------
    dict of str to float
    """
    a = float(np.min(gains.A_f))
    b, b_max = float(np.min(gains.B_f)), float(np.max(gains.B_f))
    bs = float(np.min(gains.B_s))
    a_max = float(np.max(gains.A_f))
    positive = {"51": 2 * b * a, "57": bs * b * a**2, "58": b**2, "59": 0.75 * b * a**3}
    negative = {"51": a_max**2 / 4, "57": sigma_max_minv**2, "58": a_max**2 / 4,
                "59": b_max**2 * a_max**2}
    return {k: (positive[k] - negative[k]) / positive[k] for k in positive}


def design_gains(robot: FlexibleJointRobot, ts: Any, *, margin: float = 0.2,
                 start: PaperGains = PAPER_GAINS, sigma_max_minv: float | None = None,
                 controller_options: dict[str, Any] | None = None) -> GainDesign:
    """Gains for ``robot`` sampled at ``ts`` with stability margins (see the module notes).

    Parameters
    ----------
    robot : FlexibleJointRobot
    ts : float
        Sampling period of the digital loop (s).
    margin : float
        Relative margin asked of each condition and of the sampling limit,
        ``0 < margin < MAX_CONDITION_MARGIN`` (0.237).  The default 0.2 is
        a design choice, not the paper's: close to the most (58) and (59)
        allow together, and 20 % of headroom on the period.
    start : PaperGains
        Gains to start from (scalar ``A_f``, ``B_f``, ``B_s``, ``K_d``,
        ``gamma_s``); default the paper's.
    sigma_max_minv : float, optional
        The bound on ``sigma_max(M^-1)``; default
        :func:`fjctl.gains.inverse_mass_bound` of ``robot``.
    controller_options : dict, optional
        Options of :func:`fjctl.smc.smc_controller` for the sampling limit
        (``rbf=``, ``deta=``, ...).

    Returns
    -------
    GainDesign

    Raises
    ------
    TypeError
        For a robot that is not a :class:`~fjctl.robot.FlexibleJointRobot`.
    ValueError
        For a margin out of range, a bad period, or a sampled loop that
        lowering ``K_d`` does not make stable at ``ts`` (the message says so
        and gives the limit reached).
    """
    from .digital.stability import sampling_limit
    from .smc import smc_controller

    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    period = as_period(ts, "ts")
    margin = as_float(margin, "margin")
    if not 0.0 < margin < MAX_CONDITION_MARGIN:
        raise ValueError(f"margin must be in (0, {MAX_CONDITION_MARGIN:.3f}): (58) and (59) "
                         f"cannot both hold with more with scalar gains; got {margin!r}")
    sigma = inverse_mass_bound(robot) if sigma_max_minv is None else \
        as_float(sigma_max_minv, "sigma_max_minv", positive=True)
    a = _scalar(start.A_f, "A_f")
    b = FAST_RATIO * a
    bs_start = _scalar(start.B_s, "B_s")
    bs = max(bs_start, sigma**2 / ((1.0 - margin) * b * a**2))
    k_d = _scalar(start.K_d, "K_d")
    changed: dict[str, tuple[float, float]] = {}
    if b != _scalar(start.B_f, "B_f"):
        changed["B_f"] = (_scalar(start.B_f, "B_f"), b)
    if bs != bs_start:
        changed["B_s"] = (bs_start, bs)
    options = dict(controller_options or {})
    gamma_s = _scalar(start.gamma_s, "gamma_s")

    def limit_of(gains: PaperGains) -> float:
        # the scan brackets the period asked for: only whether the limit
        # exceeds it, and by how much near it, matters here
        controller = smc_controller(robot, gains=gains, **options)
        return float(sampling_limit(controller, Ts_min=period / 100.0,
                                    Ts_max=period * 100.0, points=21).Ts_max)

    limit = previous = 0.0
    for attempt in range(_SAMPLING_ATTEMPTS):
        gains = start.replace(B_f=b, B_s=bs, K_d=k_d, gamma_s=gamma_s)
        limit = limit_of(gains)
        tries = 0
        while limit <= 0.0 and options.get("rbf", True) and tries < _ADAPTATION_STEPS:
            gamma_s /= 10.0
            tries += 1
            gains = start.replace(B_f=b, B_s=bs, K_d=k_d, gamma_s=gamma_s)
            limit = limit_of(gains)
        if limit >= period * (1.0 + margin):
            break
        if limit <= 0.0:
            raise ValueError(
                f"design_gains: the loop of {robot.name!r} linearised at the trajectory's "
                f"start is unstable at every sampling period from {period / 100.0:g} s "
                f"(K_d = {k_d:.3g}, gamma_s = {gamma_s:.3g}): (51) and (57)-(59) hold, but "
                "they are sufficient conditions on the singular-perturbation model, and the "
                "linearised loop is not stable; start from other gains")
        if attempt and limit <= previous * 1.01:
            raise ValueError(
                f"design_gains: lowering K_d no longer raises the sampling limit of "
                f"{robot.name!r} ({limit:.3g} s at K_d = {k_d:.3g}); Ts = {period:g} s "
                "needs other gains or a faster loop")
        previous = limit
        k_d *= 0.95 * limit / (period * (1.0 + margin))
    else:
        raise ValueError(f"design_gains: the sampled loop of {robot.name!r} is not stable at "
                         f"Ts = {period:g} s with margin {margin}: its sampling limit reached "
                         f"{limit:.3g} s with K_d = {k_d:.3g}; sample faster")
    if k_d != _scalar(start.K_d, "K_d"):
        changed["K_d"] = (_scalar(start.K_d, "K_d"), k_d)
    if gamma_s != _scalar(start.gamma_s, "gamma_s"):
        changed["gamma_s"] = (_scalar(start.gamma_s, "gamma_s"), gamma_s)
    report = stability_conditions(gains, sigma_max_minv=sigma)
    return GainDesign(gains, report, relative_margins(gains, sigma), limit, period, changed)
