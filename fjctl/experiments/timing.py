"""The "computation period" row of Table 1: the cost of one EKF evaluation.

The paper times "the EKF computing for the two links in every sampling
period" on a 2010 laptop (6.8 ms conventional, 5.0 ms new state, "about
26 %" cheaper).  fjctl's EKFs are continuous-time blocks; one evaluation is
one call of the block's update kernel ``block.raw_update(t, x, u, theta)``
(dynamics, Jacobian, gain and Riccati right-hand side, (42)-(44)), the unit
:mod:`fjctl.ekf` documents; the raw kernel, without the argument checks of
``block.update``, which are no part of an EKF cycle.  Two modes are timed:

* ``"interpreted"``: the block's numpy kernels, called from Python;
* ``"compiled"``: the block compiled to C alone (its own translation unit,
  :func:`fjctl.ccore.diagram.compile_diagram`, checked against the
  interpreted evaluation at the timed state), each repeat one call that
  loops the evaluations inside C, so no call overhead is timed.

The cases are timed side by side, interleaved (so that a change of machine
load hits all of them alike), at a state taken from the Section 7.2 (a)
simulation; medians of the repeats are reported.  The clock is the calling
thread's CPU time (:func:`time.thread_time`), not the wall clock: on a
shared machine the time the operating system or the hypervisor gives to
other work would otherwise land on whichever case was running, and one
such interruption was enough to invert the ratio of two 20 ms repeats.
Absolute times depend on the machine; the ratio new / conventional is what
compares with the paper.
"""

from __future__ import annotations

import statistics
import time
import timeit
from collections.abc import Mapping, Sequence
from functools import partial
from typing import Any

import numpy as np

from ..ekf import PAPER_COVARIANCES, covariance_states, ekf
from ..robot import FlexibleJointRobot

__all__ = ["time_ekf_evaluations"]


#: Paper's Table 1 computation periods (ms).
PAPER_PERIOD_MS = {"conventional": 6.8, "new": 5.0}


def _case_state(
    robot: FlexibleJointRobot, state: str, samples: Mapping[str, np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    """``(x, u)`` of a filter of kind ``state``: estimate, covariance and inputs."""
    xhat, P, u = samples[f"{state}_xhat"], samples[f"{state}_P"], samples["u"]
    return np.concatenate([xhat, covariance_states(P)]), np.asarray(u, dtype=float)


def _time_in_c(
    robot: FlexibleJointRobot, samples: Mapping[str, np.ndarray],
    cases: Sequence[tuple[str, str, str]], repeats: int, target_s: float, dt: float,
) -> dict[str, Any]:
    """The ``"compiled"`` mode of :func:`time_ekf_evaluations` (see the module notes)."""
    from ..ccore.diagram import CHECK_RTOL, compile_diagram

    compiled: dict[str, Any] = {}
    points: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for key, state, jac in cases:
        system = ekf(robot, state, jac, dt=dt,  # type: ignore[arg-type]
                     covariances=PAPER_COVARIANCES)
        compiled[key] = compile_diagram(system, check=False)
        points[key] = _case_state(robot, state, samples)
        error = compiled[key].compare(0.0, *points[key])
        if not error <= CHECK_RTOL:
            raise RuntimeError(f"the C {key} filter differs from the interpreted one at the "
                               f"timed state: relative error {error:.3g}")
    numbers = {}
    for key, c in compiled.items():
        per_call = c.evaluation_time(0.0, *points[key], count=1000) / 1000
        numbers[key] = max(1000, int(target_s / max(per_call, 1e-9)))
    runs: dict[str, list[float]] = {key: [] for key in compiled}
    for _ in range(repeats):
        for key, c in compiled.items():  # interleaved
            seconds = c.evaluation_time(0.0, *points[key], count=numbers[key])
            runs[key].append(seconds / numbers[key] * 1e6)
    return _summary(runs, numbers)


def _summary(runs: Mapping[str, list[float]], numbers: Mapping[str, int]) -> dict[str, Any]:
    """Median, min and max per case, and the ratios to the conventional filter."""
    out: dict[str, Any] = {
        key: {"median_us": statistics.median(vals), "min_us": min(vals), "max_us": max(vals),
              "calls_per_repeat": numbers[key]}
        for key, vals in runs.items()
    }
    conv = out["conventional"]["median_us"]
    out["ratio_new_paper_to_conventional"] = out["new_paper"]["median_us"] / conv
    out["ratio_new_exact_to_conventional"] = out["new_exact"]["median_us"] / conv
    return out


def time_ekf_evaluations(
    robot: FlexibleJointRobot,
    samples: Mapping[str, np.ndarray],
    *,
    cases: Sequence[tuple[str, str, str]] = (
        ("conventional", "conventional", "exact"),
        ("new_paper", "new", "paper"),
        ("new_exact", "new", "exact"),
    ),
    repeats: int = 7,
    target_s: float = 0.02,
    dt: float = 0.0,
) -> dict[str, Any]:
    """Median CPU time of one EKF update-kernel call, per filter and mode.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot of the filters.
    samples : mapping
        Where to evaluate: ``"conventional_xhat"``, ``"conventional_P"``,
        ``"new_xhat"``, ``"new_P"`` (estimate and covariance in each
        filter's coordinates) and ``"u"`` (the block input ``[theta_m,
        dtheta_m, u]``).
    cases : sequence of (key, state, jacobian)
        Filters to time.
    repeats : int
        Timing repeats (the median is reported, with min and max).
    target_s : float
        Approximate duration of one repeat of one case (sets the number of
        calls per repeat).
    dt : float
        0: the continuous-time filters (one call evaluates (42)-(44)); a
        sampling period ``Ts > 0``: the discrete filters at ``Ts`` with
        ``Q = R = I`` per sample, whose ``raw_update`` is one filter cycle
        (update with the sample, prediction over ``Ts``).

    Returns
    -------
    dict
        Per mode (``"interpreted"``, ``"compiled"``: see the module notes)
        and case: ``median_us``, ``min_us``, ``max_us``,
        ``calls_per_repeat``; and per mode the ratios ``new_paper /
        conventional`` and ``new_exact / conventional``.
    """
    out: dict[str, Any] = {"unit": "microseconds per update-kernel call", "repeats": repeats,
                           "clock": "time.thread_time (CPU time of the calling thread)",
                           "compiled": "the filter compiled to C alone, looped inside C"}
    timers: dict[str, Any] = {}
    for key, state, jac in cases:
        # the paper's Q = R = P0 = I (per sample for the discrete filter)
        block = ekf(robot, state, jac, dt=dt,  # type: ignore[arg-type]
                    covariances=PAPER_COVARIANCES).block
        theta = block.pack({})
        x, u = _case_state(robot, state, samples)
        update: Any = block.raw_update
        update(0.0, x, u, theta)  # warm up
        timers[key] = timeit.Timer(partial(update, 0.0, x, u, theta), timer=time.thread_time)
    # Calls per repeat from a short calibration of each case.
    numbers = {}
    for key, timer in timers.items():
        per_call = timer.timeit(number=20) / 20
        numbers[key] = max(20, int(target_s / max(per_call, 1e-9)))
    runs: dict[str, list[float]] = {key: [] for key in timers}
    for _ in range(repeats):
        for key, timer in timers.items():  # interleaved
            runs[key].append(timer.timeit(number=numbers[key]) / numbers[key] * 1e6)
    out["interpreted"] = _summary(runs, numbers)
    out["compiled"] = _time_in_c(robot, samples, cases, repeats, target_s, dt)
    out["paper_ms"] = dict(PAPER_PERIOD_MS)
    out["paper_ratio_new_to_conventional"] = (
        PAPER_PERIOD_MS["new"] / PAPER_PERIOD_MS["conventional"]
    )
    return out
