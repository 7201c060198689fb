"""Is the EKF consistent?  The normalised innovation squared against chi-square bounds.

A Kalman filter whose model and covariances describe the plant sees
innovations ``nu_k = y_k - H x^-_k`` that are zero-mean with covariance
``S_k = H P^-_k H^T + R_d``; the normalised innovation squared
``NIS_k = nu_k^T S_k^{-1} nu_k`` is then chi-square distributed with
``ny`` degrees of freedom, and the sum of ``N`` of them with ``N ny``
(Bar-Shalom, Li and Kirubarajan, *Estimation with Applications to Tracking
and Navigation*, 2001, Section 5.4).  Over a sliding window of ``N``
samples, the average NIS outside the two-sided ``1 - alpha`` interval of
``chi2(N ny) / N`` says that the filter is inconsistent there: above it,
the innovations are larger than the filter believes (a model error its
``Q`` does not cover, the divergence of Section 7.3's printed covariances);
below it, the filter is pessimistic.

:func:`innovation_consistency` computes it from a simulation's response.
For a discrete EKF (:func:`fjctl.digital.ekf.discrete_ekf`) the filter's
states at sample ``k`` are its prediction ``x^-_k, P^-_k`` (the update with
``y_k`` is part of the step to ``k + 1``), ``H`` is that of the filter's
measurement model (:func:`fjctl.sensors.measurement_matrix`: the last
``2n`` estimated states (41) for the motor encoders, a joint torque or link
angle more with an extra sensor), and ``y_k`` is the filter's measurement
input, rebuilt from the loop's recorded outputs through its connections.

A continuous EKF (:func:`fjctl.ekf.ekf`, (42)-(44)) has a density ``R``,
not a covariance: its innovation ``y(t) - H x(t)`` is white noise of
intensity ``R`` only in the limit.  A sensor that delivers independent
readings ``sensor_period`` apart (the 1 kHz of Section 7's noise,
:data:`fjctl.ekf.SENSOR_PERIOD`; a continuous ``R`` is one reading's
variance times that period) gives at each reading ``t_k`` an innovation of
covariance ``S_k = H P(t_k) H^T + R / sensor_period``, and the test is run
on those: the recorded instants on multiples of ``sensor_period``.  The
estimate at ``t_k`` has already seen part of the reading ``y_k`` (the
noise is interpolated between readings), which makes ``nu_k`` slightly
smaller than ``S_k`` says: the continuous test errs towards calling a
filter pessimistic, never towards a false alarm of overconfidence.

:func:`fjctl.simulate` runs it for every EKF of a loop, records it in
``resp.consistency`` and warns (:class:`InconsistencyWarning`) when a
filter is overconfident (its average NIS above the interval) for longer
than ``max_inconsistent_time``; a pessimistic filter (below it) is
recorded, not warned of.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from ._validate import as_float, as_int

__all__ = [
    "ALPHA",
    "MAX_INCONSISTENT_TIME",
    "WINDOW",
    "Consistency",
    "InconsistencyWarning",
    "check_loop_consistency",
    "innovation_consistency",
]

#: Samples in the sliding window of the average NIS (10 ms at Ts = 0.1 ms):
#: long enough that the chi-square interval is narrow (+-11 % at 100 x 4
#: degrees of freedom), short against the 1 s disturbance of Section 7.
WINDOW = 100

#: Two-sided significance of the window's interval: a consistent filter is
#: outside it in 1 % of its windows.
ALPHA = 0.01

#: A filter inconsistent for longer than this (s) in one run is warned of by
#: :func:`fjctl.simulate`: 100 windows of Section 7's 0.1 ms sampling, more
#: than chance gives a consistent filter.
MAX_INCONSISTENT_TIME = 0.1


class InconsistencyWarning(UserWarning):
    """An EKF's innovations disagree with its covariances for longer than allowed."""


@dataclass(frozen=True)
class Consistency:
    """The NIS of one discrete EKF over a run.

    Attributes
    ----------
    block : str
        The filter's name.
    time : ndarray, shape (N,)
        Times of the NIS: a discrete filter's samples, or a continuous
        filter's readings.
    nis : ndarray, shape (N,)
        ``nu_k^T S_k^{-1} nu_k``.
    average : ndarray, shape (N,)
        The average NIS over the window ending at each sample (NaN for the
        first ``window - 1`` samples).
    bounds : (float, float)
        The window's interval ``chi2(window ny) / window`` at ``1 - alpha``.
    window : int
    alpha : float
    degrees : int
        ``ny``, the measurements per sample.
    inconsistent_time : float
        Time (s) during which the average was outside the bounds (samples
        outside times the recording step).
    overconfident_time : float
        The part of it above the upper bound: innovations larger than the
        filter believes.
    fraction_high, fraction_low : float
        Shares of the windows above and below the bounds.
    reading : {"discrete", "continuous"}
        The filter's kind.
    period : float
        Time (s) between the NIS samples: the filter's ``Ts``, or the
        ``sensor_period`` of a continuous filter.
    """

    block: str
    time: np.ndarray
    nis: np.ndarray
    average: np.ndarray
    bounds: tuple[float, float]
    window: int
    alpha: float
    degrees: int
    inconsistent_time: float
    overconfident_time: float
    fraction_high: float
    fraction_low: float
    reading: str = "discrete"
    period: float = float("nan")

    def record(self) -> dict[str, Any]:
        """The summary (no arrays) for ``resp.consistency`` and study tables.

        Returns
        -------
        dict
        """
        finite = self.average[np.isfinite(self.average)]
        return {
            "window": self.window, "alpha": self.alpha, "degrees": self.degrees,
            "bounds": [float(b) for b in self.bounds],
            "median_nis": float(np.median(self.nis)) if self.nis.size else float("nan"),
            "max_average": float(np.max(finite)) if finite.size else float("nan"),
            "inconsistent_time_s": self.inconsistent_time,
            "overconfident_time_s": self.overconfident_time,
            "fraction_high": self.fraction_high, "fraction_low": self.fraction_low,
            "reading": self.reading, "period_s": self.period,
        }


#: The kernel kinds of the EKF blocks: continuous (42)-(44) and discrete.
_EKF_KINDS = ("ekf", "discrete_ekf")


def _ekfs(sys: ct.InterconnectedSystem) -> list[int]:
    """Indices of the loop's EKF blocks, continuous and discrete."""
    out = []
    for b, sub in enumerate(sys.syslist):
        key = getattr(getattr(sub, "block", None), "kernel_key", None)
        if key and key[0] in _EKF_KINDS:
            out.append(b)
    return out


def _readings(time: np.ndarray, period: float) -> np.ndarray:
    """Indices of the recorded times that fall on a reading, a multiple of ``period``."""
    k = np.round(time / period)
    # on a multiple up to rounding: linspace output times miss k * period by ulps
    on = np.abs(time - k * period) <= 1e-9 * max(period, float(np.max(np.abs(time), initial=0)))
    # one index per reading (a time recorded twice, at a breakpoint, counts once)
    idx = np.flatnonzero(on)
    if idx.size:
        idx = idx[np.concatenate([[True], np.diff(k[idx]) > 0])]
    return idx


def _measurements(sys: ct.InterconnectedSystem, b: int, outputs: np.ndarray,
                  ny: int) -> np.ndarray:
    """The first ``ny`` inputs of subsystem ``b`` at the recorded samples, from the outputs."""
    connect = np.asarray(sys.connect_map, float)
    output_map = np.asarray(sys.output_map, float)
    first = int(sum(s.ninputs for s in sys.syslist[:b]))
    rows = connect[first: first + ny]
    sub = sys.syslist[b]
    y = np.zeros((ny, outputs.shape[1]))
    for r in range(ny):
        for j in np.flatnonzero(rows[r]):
            match = [i for i in range(output_map.shape[0])
                     if output_map[i, j] == 1.0 and np.count_nonzero(output_map[i]) == 1]
            if not match:
                raise ValueError(
                    f"the measurement {sub.input_labels[r]!r} of block {sub.name!r} is not "
                    "rebuilt from the loop's outputs: a signal it is wired from is not one of "
                    "them (fjctl.closed_loop lists every block's outputs)")
            y[r] += rows[r, j] * outputs[match[0]]
    return y


def _projected_triangle(H: np.ndarray) -> np.ndarray:
    """The matrix ``G`` with ``vec(H P H^T) = p G`` for ``p`` the upper triangle of ``P``.

    ``p`` row by row as the EKF stores it (:func:`fjctl.ekf.covariance_states`);
    an off-diagonal entry stands for ``P[i, j]`` and ``P[j, i]``.
    """
    ny, m = H.shape
    rows, cols = np.triu_indices(m)
    G = np.einsum("ai,bj->ijab", H, H)
    mapped = G[rows, cols] + np.where((rows != cols)[:, None, None], G[cols, rows], 0.0)
    return mapped.reshape(rows.size, ny * ny)


def innovation_consistency(
    resp: Any,
    sys: ct.InterconnectedSystem,
    block: str | None = None,
    *,
    window: int = WINDOW,
    alpha: float = ALPHA,
    sensor_period: float | None = None,
) -> Consistency:
    """The NIS of an EKF in a simulated loop, and its window test.

    Parameters
    ----------
    resp : control.TimeResponseData
        :func:`fjctl.simulate` of ``sys``, with its states.
    sys : control.InterconnectedSystem
        The loop, sampled or continuous.
    block : str, optional
        The filter's name; default the loop's only EKF.
    window : int
        Samples per window (>= 1).
    alpha : float
        Two-sided significance, ``0 < alpha < 1``.
    sensor_period : float, optional
        For a continuous EKF: the time (s) between independent readings
        (module notes); default :data:`fjctl.ekf.SENSOR_PERIOD`, 1 ms.  The
        response must be recorded on (a subset of) its multiples, as
        :func:`fjctl.simulate` does at its default rate.  Ignored for a
        discrete EKF, whose readings are its samples.

    Returns
    -------
    Consistency

    Raises
    ------
    ValueError
        If the loop has no EKF named ``block`` (or several and no name),
        ``resp`` does not match ``sys``, the measurement cannot be rebuilt
        from the recorded outputs, or a continuous filter's response has
        fewer than two recorded readings; for a bad ``window``, ``alpha``
        or ``sensor_period``.
    """
    from scipy.stats import chi2

    from ._ekf_model import SENSOR_PERIOD
    from .sensors import measurement_matrix

    window = as_int(window, "window", minimum=1)
    alpha = as_float(alpha, "alpha", positive=True)
    if not alpha < 1.0:
        raise ValueError(f"alpha must be in (0, 1), got {alpha}")
    period = as_float(SENSOR_PERIOD if sensor_period is None else sensor_period,
                      "sensor_period", positive=True)
    if not isinstance(sys, ct.InterconnectedSystem):
        raise TypeError(f"sys must be a control.InterconnectedSystem, got {type(sys).__name__}")
    filters = _ekfs(sys)
    names = [sys.syslist[b].name for b in filters]
    if block is None:
        if len(filters) != 1:
            raise ValueError(f"block: name the EKF of {sys.name!r}; it has "
                             f"{len(filters)} ({names})")
        b = filters[0]
    elif block in names:
        b = filters[names.index(block)]
    else:
        raise ValueError(f"block: {sys.name!r} has no EKF {block!r}; it has {names}")
    states = np.asarray(resp.states, float)
    outputs = np.asarray(resp.outputs, float)
    if states.shape[0] != sys.nstates or outputs.shape[0] != sys.noutputs:
        raise ValueError(f"resp does not hold the states and outputs of {sys.name!r}")
    time = np.asarray(resp.time, float)
    sub = sys.syslist[b]
    kblock = sub.block
    continuous = kblock.kernel_key[0] == "ekf"
    if continuous:
        keep = _readings(time, period)
        if keep.size < 2:
            raise ValueError(
                f"resp: the continuous EKF {sub.name!r} is judged at its sensor's readings, "
                f"multiples of sensor_period = {period:g} s, and resp records "
                f"{keep.size} of them; simulate at a rate that is a multiple of "
                f"{1.0 / period:g} Hz")
        states, outputs, time = states[:, keep], outputs[:, keep], time[keep]
    merged = {**dict(getattr(sys, "params", {}) or {}), **dict(getattr(resp, "params", {}) or {})}
    theta = dict(zip(kblock.params, kblock.pack(merged), strict=True))
    m = int(np.asarray(theta["Q"]).shape[0])
    ny = int(np.asarray(theta["R"]).shape[0])
    # H of the filter's measurement model (fjctl.sensors), from its K
    H = measurement_matrix(theta["K"], kblock.info.get("sensors", "motor"),
                           kblock.info.get("state", "new"),
                           bool(kblock.info.get("disturbance", False)))
    offset = int(sum(s.nstates for s in sys.syslist[:b]))
    xhat = states[offset: offset + m]
    R = np.asarray(theta["R"], float).reshape(ny, ny)
    if continuous:  # a density: one reading's covariance is R / period
        R = R / period
    y = _measurements(sys, b, outputs, ny)
    nu = (y - H @ xhat).T  # (N, ny)
    # H P H^T is linear in the stored upper triangle of P: one product with
    # the map of that triangle, rather than every P formed in full.
    S = (states[offset + m: offset + sub.nstates].T
         @ _projected_triangle(H)).reshape(-1, ny, ny) + R
    nis = np.einsum("ki,ki->k", nu, np.linalg.solve(S, nu[..., None])[..., 0])
    average = np.full(nis.size, np.nan)
    if nis.size >= window:
        sums = np.cumsum(np.concatenate([[0.0], nis]))
        average[window - 1:] = (sums[window:] - sums[:-window]) / window
    low, high = (float(v) / window for v in chi2.ppf([alpha / 2, 1 - alpha / 2], window * ny))
    valid = np.isfinite(average)
    above, below = valid & (average > high), valid & (average < low)
    step = float(np.median(np.diff(time))) if time.size > 1 else 0.0
    count = max(int(np.count_nonzero(valid)), 1)
    return Consistency(
        block=sub.name, time=time, nis=nis, average=average, bounds=(low, high),
        window=window, alpha=alpha, degrees=ny,
        inconsistent_time=float(np.count_nonzero(above | below)) * step,
        overconfident_time=float(np.count_nonzero(above)) * step,
        fraction_high=float(np.count_nonzero(above)) / count,
        fraction_low=float(np.count_nonzero(below)) / count,
        reading="continuous" if continuous else "discrete",
        period=period if continuous else float(np.asarray(theta["Ts"]).reshape(-1)[0]),
    )


def check_loop_consistency(
    resp: Any, sys: ct.InterconnectedSystem, *,
    max_inconsistent_time: float = MAX_INCONSISTENT_TIME,
) -> dict[str, dict[str, Any]]:
    """:func:`innovation_consistency` of every EKF of ``sys``; warn if one is off.

    Parameters
    ----------
    resp : control.TimeResponseData
    sys : control.InterconnectedSystem
    max_inconsistent_time : float
        Warn when a filter's ``overconfident_time`` exceeds this (s).

    Returns
    -------
    dict
        :meth:`Consistency.record` by filter name; empty for a loop without
        EKFs.  A filter whose measurements are not among the loop's outputs,
        or a continuous one recorded off its sensor's readings, is left
        out.

    Warns
    -----
    InconsistencyWarning
        For each filter overconfident (average NIS above the interval) for
        longer than ``max_inconsistent_time``.
    """
    limit = as_float(max_inconsistent_time, "max_inconsistent_time", nonnegative=True)
    out: dict[str, dict[str, Any]] = {}
    if not isinstance(sys, ct.InterconnectedSystem):
        return out
    for b in _ekfs(sys):
        name = sys.syslist[b].name
        try:
            result = innovation_consistency(resp, sys, name)
        except ValueError:
            continue  # the measurement is not recorded: nothing to judge
        out[name] = result.record()
        # Only an overconfident filter is warned of: it is the one that
        # diverges.  A pessimistic one (NIS below the interval: an R larger
        # than the noise, as for exactly measured speeds) is recorded.
        if result.overconfident_time > limit:
            high = result.bounds[1]
            warnings.warn(
                f"simulate: the EKF {name!r} of {sys.name!r} is inconsistent for "
                f"{result.overconfident_time:.3g} s (more than {limit:g} s): its average NIS "
                f"over {result.window} samples exceeds {high:.3g} in "
                f"{100 * result.fraction_high:.0f} % of the windows; its innovations are "
                "larger than its Q and R allow (resp.consistency has the figures)",
                InconsistencyWarning, stacklevel=3)
    return out
