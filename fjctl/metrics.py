"""Performance criteria of the paper's Tables 1 and 2, and chattering measures.

The paper reports an RMS value (Tables 1 and 2) and four further criteria (Table 2): adjusting
time, recovery time, steady-state error and maximum deviation. It cites reference [39] for the
four but gives no definitions, bands or windows, so **every definition in this module is ours**;
each function states its formula. The paper also says chattering "becomes worse" without a
number; :func:`total_variation_rate` and :func:`high_frequency_power_share` make it one.

Conventions shared by all functions:

* ``t`` is time in s: 1-D, finite, strictly increasing, at least two samples. The grid may be
  non-uniform (adaptive ODE solvers produce such grids); integrals use the trapezoidal rule with
  the actual step widths, so dense and sparse regions are weighted by time, not by sample count.
* A signal (error ``e`` in rad, torque ``u`` in N·m) has shape ``(N,)`` or ``(N, n)`` with one
  column per link. A 1-D signal gives a ``float``; a 2-D signal gives an array of shape ``(n,)``.
* The signal between samples is the linear interpolant of the samples. Window bounds that fall
  between samples are inserted by linear interpolation. Windows must lie inside the data; bounds
  beyond the data by less than ``1e-9`` of its span (rounding of a grid) are clamped.
* Bad input raises :class:`ValueError` naming the parameter. No function returns NaN; a link that
  never settles gets ``numpy.inf``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_float, as_float_array, check_bool

__all__ = [
    "ChatteringMeasures",
    "TrackingSummary",
    "adjusting_time",
    "chattering_measures",
    "high_frequency_power_share",
    "maximum_deviation",
    "recovery_time",
    "rms",
    "rms_norm",
    "steady_state_error",
    "summarize",
    "total_variation_rate",
]

FloatArray: TypeAlias = NDArray[np.float64]
FloatOrArray: TypeAlias = "float | FloatArray"

# Window bounds may miss the data by floating-point rounding (e.g. 0.1 * 3 vs a grid point 0.3).
_CLAMP_REL_TOL = 1e-9


# --------------------------------------------------------------------------- validation helpers


def _check_time(t: ArrayLike) -> FloatArray:
    ta = as_float_array(t, "t", finite=False)
    if ta.ndim != 1 or ta.size < 2:
        raise ValueError(f"t must be a 1-D array with at least 2 samples, got shape {ta.shape}")
    if not np.all(np.isfinite(ta)):
        raise ValueError("t must be finite (no NaN or inf)")
    if not np.all(np.diff(ta) > 0):
        raise ValueError("t must be strictly increasing")
    return ta


def _check_signal(t: FloatArray, x: ArrayLike, name: str) -> tuple[FloatArray, bool]:
    """Return the signal as shape (N, n) and whether the input was 1-D."""
    xa = as_float_array(x, name, finite=False)
    if xa.ndim not in (1, 2) or xa.shape[0] != t.size or xa.size == 0:
        raise ValueError(
            f"{name} must have shape ({t.size},) or ({t.size}, n) to match t, got {xa.shape}"
        )
    if not np.all(np.isfinite(xa)):
        raise ValueError(f"{name} must be finite (no NaN or inf)")
    return (xa[:, None] if xa.ndim == 1 else xa), xa.ndim == 1


def _check_window(
    t: FloatArray, t_start: float | None, t_stop: float | None, names: tuple[str, str]
) -> tuple[float, float]:
    """Default bounds to the data span, clamp rounding, check t[0] <= start < stop <= t[-1]."""
    lo, hi = float(t[0]), float(t[-1])
    slack = _CLAMP_REL_TOL * (hi - lo)
    start = lo if t_start is None else as_float(t_start, names[0], finite=False)
    stop = hi if t_stop is None else as_float(t_stop, names[1], finite=False)
    for value, name in ((start, names[0]), (stop, names[1])):
        if not np.isfinite(value) or value < lo - slack or value > hi + slack:
            raise ValueError(f"{name} must lie inside the data [{lo:g}, {hi:g}] s, got {value!r}")
    start, stop = min(max(start, lo), hi), min(max(stop, lo), hi)
    if not start < stop:
        raise ValueError(f"{names[0]} must be less than {names[1]}, got {start!r} >= {stop!r}")
    return start, stop


def _check_band(band: ArrayLike, n: int, relative: bool) -> FloatArray:
    check_bool(relative, "relative")
    ba = as_float_array(band, "band", finite=False)
    if ba.ndim > 1 or (ba.ndim == 1 and ba.size != n):
        raise ValueError(f"band must be a scalar or have shape ({n},), got {ba.shape}")
    if not np.all(np.isfinite(ba)) or not np.all(ba > 0):
        raise ValueError(f"band must be finite and > 0, got {band!r}")
    if relative and not np.all(ba < 1):
        raise ValueError(f"a relative band must be a fraction in (0, 1), got {band!r}")
    return np.broadcast_to(ba, (n,)).astype(float)


def _positive(value: float, name: str) -> float:
    v = as_float(value, name, finite=False)
    if not np.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    return v


def _finish(values: FloatArray, one_d: bool) -> FloatOrArray:
    return float(values[0]) if one_d else values


# --------------------------------------------------------------------------- numerical kernels


def _interp_rows(t: FloatArray, x: FloatArray, tq: FloatArray) -> FloatArray:
    """Linear interpolation of every column of x (N, n) at the times tq (m,) inside [t0, t-1]."""
    k = np.clip(np.searchsorted(t, tq, side="right") - 1, 0, t.size - 2)
    w = ((tq - t[k]) / (t[k + 1] - t[k]))[:, None]
    return x[k] * (1.0 - w) + x[k + 1] * w


def _clip(t: FloatArray, x: FloatArray, start: float, stop: float) -> tuple[FloatArray, FloatArray]:
    """Samples inside (start, stop) with the two bounds inserted by linear interpolation."""
    inner = (t > start) & (t < stop)
    ends = _interp_rows(t, x, np.array([start, stop]))
    tw = np.concatenate(([start], t[inner], [stop]))
    return tw, np.vstack((ends[:1], x[inner], ends[1:]))


def _mean_square(tw: FloatArray, xw: FloatArray) -> FloatArray:
    """Trapezoidal time average of x**2 per column."""
    # Written out rather than np.trapezoid, which needs numpy >= 2.0.
    h = np.diff(tw)[:, None]
    sq = xw**2
    return np.sum(0.5 * (sq[1:] + sq[:-1]) * h, axis=0) / (tw[-1] - tw[0])


def _mean_abs(tw: FloatArray, xw: FloatArray) -> FloatArray:
    """Exact time average of |x| for the piecewise-linear x, per column.

    A plain trapezoid of |x_k| overstates segments that cross zero (a +1 -> -1 segment would
    count as 1 instead of 1/2), so such segments are split at the crossing:
    area = h (a**2 + b**2) / (2 (|a| + |b|)) for samples a, b of opposite sign.
    """
    a, b, h = xw[:-1], xw[1:], np.diff(tw)[:, None]
    abs_a, abs_b = np.abs(a), np.abs(b)
    crosses = a * b < 0
    # The denominator is only used where the segment crosses zero, where it is > 0.
    denom = np.where(crosses, abs_a + abs_b, 1.0)
    area = np.where(crosses, (a**2 + b**2) / (2.0 * denom), 0.5 * (abs_a + abs_b)) * h
    return area.sum(axis=0) / (tw[-1] - tw[0])


def _settling_instants(
    t: FloatArray, x: FloatArray, band: FloatArray, start: float, stop: float, relative: bool
) -> FloatArray:
    """First instant after which |x| <= band up to stop, per column (inf if outside at stop)."""
    tw, xw = _clip(t, x, start, stop)
    if relative:
        band = band * np.max(np.abs(xw), axis=0)
    out = np.empty(xw.shape[1])
    for j in range(xw.shape[1]):
        outside = np.flatnonzero(np.abs(xw[:, j]) > band[j])
        if outside.size == 0:
            out[j] = start
            continue
        k = outside[-1]
        if k == tw.size - 1:
            out[j] = np.inf
            continue
        # Last exit sample k: the interpolant reaches sign(a) * band at fraction s of the step
        # and, |x| being convex on a linear segment, stays inside for the rest of the step.
        a, b = xw[k, j], xw[k + 1, j]
        s = (a - np.copysign(band[j], a)) / (a - b)
        out[j] = tw[k] + s * (tw[k + 1] - tw[k])
    return out


# --------------------------------------------------------------------------- Table 1/2 criteria


def rms(
    t: ArrayLike, e: ArrayLike, t_start: float | None = None, t_stop: float | None = None
) -> FloatOrArray:
    r"""Root mean square of each error component over a time window.

    .. math:: e_{i,\mathrm{rms}} = \sqrt{\frac{1}{t_1 - t_0}\int_{t_0}^{t_1} e_i(t)^2\,dt},

    with the integral evaluated by the trapezoidal rule on the samples (window bounds inserted
    by linear interpolation), so non-uniform grids are weighted by time.

    This is the "RMS value" rows :math:`e_1, e_2` of Tables 1 and 2 (Table 1 uses a trip of
    :math:`T = 0.6` s). The paper defines RMS only in words; the window is the caller's choice.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing (non-uniform allowed).
    e : array_like, shape (N,) or (N, n)
        Error signal, one column per link (rad for tracking/estimation errors).
    t_start, t_stop : float, optional
        Window :math:`[t_0, t_1]` in s; default the whole record.

    Returns
    -------
    float or ndarray, shape (n,)
        RMS per column, in the unit of ``e``.
    """
    ta = _check_time(t)
    x, one_d = _check_signal(ta, e, "e")
    start, stop = _check_window(ta, t_start, t_stop, ("t_start", "t_stop"))
    return _finish(np.sqrt(_mean_square(*_clip(ta, x, start, stop))), one_d)


def rms_norm(
    t: ArrayLike, e: ArrayLike, t_start: float | None = None, t_stop: float | None = None
) -> float:
    r"""RMS of the Euclidean norm of the error vector (the row "e" of Tables 1 and 2).

    .. math:: e_\mathrm{rms} = \sqrt{\frac{1}{t_1 - t_0}\int_{t_0}^{t_1}\lVert e(t)\rVert_2^2\,dt}
              = \sqrt{\textstyle\sum_i e_{i,\mathrm{rms}}^2}.

    The identity holds exactly for the trapezoidal rule, which is linear in :math:`e_i^2`.
    Table 1 and the SMC+RBF+EKF column of Table 2 agree with it to rounding
    (:math:`\sqrt{0.951^2 + 0.998^2} = 1.379`); the SMC+DO and SPC+FFC columns of Table 2 do
    not agree with it (nor with any root-sum-square), so those printed values cannot be
    reproduced from their own :math:`e_1, e_2` rows.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing.
    e : array_like, shape (N,) or (N, n)
        Error vector samples, one column per link.
    t_start, t_stop : float, optional
        Window in s; default the whole record.

    Returns
    -------
    float
        RMS of :math:`\lVert e \rVert_2`, in the unit of ``e``.
    """
    ta = _check_time(t)
    x, _ = _check_signal(ta, e, "e")
    start, stop = _check_window(ta, t_start, t_stop, ("t_start", "t_stop"))
    return float(np.sqrt(np.sum(_mean_square(*_clip(ta, x, start, stop)))))


def adjusting_time(
    t: ArrayLike,
    e: ArrayLike,
    band: ArrayLike,
    t0: float = 0.0,
    *,
    t_stop: float | None = None,
    relative: bool = False,
) -> FloatOrArray:
    r"""Adjusting (settling) time: time from ``t0`` after which :math:`|e_i|` stays in the band.

    .. math:: T_{a,i} = \inf\{\tau \in [t_0, t_1] : |e_i(t)| \le b_i\ \ \forall t \in [\tau, t_1]\}
              - t_0,

    evaluated on the linear interpolant of the samples (the band crossing is interpolated
    within the step of the last exit). :math:`T_{a,i} = 0` if the error is inside the band on
    the whole window, and :math:`T_{a,i} = \infty` if it is still outside at :math:`t_1`
    (``numpy.inf`` keeps per-link arrays comparable and is never NaN).

    Table 2, "Adjusting time (s)". The paper cites [39] without a definition or band; the
    definition above and the band are ours. End the window before a disturbance is applied
    (``t_stop``), otherwise the disturbance response counts as not yet settled.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing.
    e : array_like, shape (N,) or (N, n)
        Error signal, one column per link (rad).
    band : float or array_like, shape (n,)
        Band half-width :math:`b_i > 0`, in the unit of ``e`` (absolute), or a fraction in
        (0, 1) of the peak :math:`\max_{[t_0, t_1]} |e_i|` if ``relative`` is true.
    t0 : float, default 0.0
        Start of the assessment, s (the time the transient starts). Must lie inside the data.
    t_stop : float, optional
        End of the assessment :math:`t_1`, s; default the end of the record.
    relative : bool, default False
        Interpret ``band`` relative to the peak error on the window.

    Returns
    -------
    float or ndarray, shape (n,)
        :math:`T_{a,i}` in s, or ``inf`` for a link that does not settle by ``t_stop``.
    """
    ta = _check_time(t)
    x, one_d = _check_signal(ta, e, "e")
    start, stop = _check_window(ta, t0, t_stop, ("t0", "t_stop"))
    b = _check_band(band, x.shape[1], relative)
    return _finish(_settling_instants(ta, x, b, start, stop, relative) - start, one_d)


def recovery_time(
    t: ArrayLike,
    e: ArrayLike,
    t_disturbance: float,
    band: ArrayLike,
    *,
    t_stop: float | None = None,
    relative: bool = False,
) -> FloatOrArray:
    r"""Recovery time: time from disturbance onset until :math:`|e_i|` is back in the band for good.

    .. math:: T_{r,i} = \inf\{\tau \in [t_d, t_1] : |e_i(t)| \le b_i\ \ \forall t \in [\tau, t_1]\}
              - t_d,

    on the linear interpolant of the samples. :math:`T_{r,i} = 0` if the error never leaves the
    band after :math:`t_d`; :math:`T_{r,i} = \infty` if it is outside the band at :math:`t_1`.
    Measuring from the onset (not from the peak) makes the number include the time the error
    needs to leave the band; it is the same rule as :func:`adjusting_time` started at
    :math:`t_d`.

    Table 2, "Recovery time (s)" (the paper applies its disturbances during 5.5-6.5 s). The
    paper cites [39] without a definition; the definition and band are ours. If the removal of
    a disturbance produces a second transient that should not count, end the window before it
    with ``t_stop``; to measure the removal transient, call again with ``t_disturbance`` set to
    the removal time.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing.
    e : array_like, shape (N,) or (N, n)
        Error signal, one column per link (rad).
    t_disturbance : float
        Disturbance onset :math:`t_d`, s, inside the data.
    band : float or array_like, shape (n,)
        Band half-width :math:`b_i > 0` (unit of ``e``), or a fraction in (0, 1) of the peak
        :math:`\max_{[t_d, t_1]} |e_i|` if ``relative`` is true.
    t_stop : float, optional
        End of the assessment :math:`t_1`, s; default the end of the record.
    relative : bool, default False
        Interpret ``band`` relative to the peak error on the window.

    Returns
    -------
    float or ndarray, shape (n,)
        :math:`T_{r,i}` in s, or ``inf`` for a link that has not recovered by ``t_stop``.
    """
    ta = _check_time(t)
    x, one_d = _check_signal(ta, e, "e")
    start, stop = _check_window(ta, t_disturbance, t_stop, ("t_disturbance", "t_stop"))
    b = _check_band(band, x.shape[1], relative)
    return _finish(_settling_instants(ta, x, b, start, stop, relative) - start, one_d)


def steady_state_error(
    t: ArrayLike,
    e: ArrayLike,
    window: float,
    *,
    t_stop: float | None = None,
    statistic: Literal["mean_abs", "rms"] = "mean_abs",
) -> FloatOrArray:
    r"""Steady-state error: time-averaged :math:`|e_i|` over a final window.

    .. math:: e_{ss,i} = \frac{1}{w}\int_{t_1 - w}^{t_1} |e_i(t)|\,dt \quad
              (\text{default, } \texttt{statistic="mean\_abs"}),

    integrated exactly for the linear interpolant of the samples (steps that cross zero are
    split at the crossing). With ``statistic="rms"`` it is :func:`rms` on the same window.

    Why mean :math:`|e|`: the reference (74) is sinusoidal, so the residual error is an
    oscillation rather than a constant offset; the signed mean would cancel towards zero, the
    maximum is already :func:`maximum_deviation`, and the RMS is already its own row of
    Table 2. The mean magnitude is the remaining, spike-robust level measure, in rad.

    Table 2, "Steady-state error (1e-4 rad)". The paper cites [39] without a definition; the
    definition and window are ours.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing.
    e : array_like, shape (N,) or (N, n)
        Error signal, one column per link (rad).
    window : float
        Window length :math:`w > 0`, s; the window is :math:`(t_1 - w, t_1]` and must lie
        inside the data.
    t_stop : float, optional
        Window end :math:`t_1`, s; default the end of the record.
    statistic : {"mean_abs", "rms"}, default "mean_abs"
        Time-averaged magnitude or RMS over the window.

    Returns
    -------
    float or ndarray, shape (n,)
        :math:`e_{ss,i}` in the unit of ``e``.
    """
    ta = _check_time(t)
    x, one_d = _check_signal(ta, e, "e")
    w = _positive(window, "window")
    stop = float(ta[-1]) if t_stop is None else as_float(t_stop, "t_stop", finite=False)
    start, stop = _check_window(ta, stop - w, stop, ("t_stop - window", "t_stop"))
    tw, xw = _clip(ta, x, start, stop)
    if statistic == "mean_abs":
        values = _mean_abs(tw, xw)
    elif statistic == "rms":
        values = np.sqrt(_mean_square(tw, xw))
    else:
        raise ValueError(f"statistic must be 'mean_abs' or 'rms', got {statistic!r}")
    return _finish(values, one_d)


def maximum_deviation(t: ArrayLike, e: ArrayLike, t_start: float, t_stop: float) -> FloatOrArray:
    r"""Maximum deviation: peak :math:`|e_i|` over a window.

    .. math:: e_{\max,i} = \max_{t \in [t_0, t_1]} |e_i(t)|,

    over the samples in the window and the linearly interpolated bounds (the maximum of a
    piecewise-linear signal lies on one of these points). Choose the window to cover the
    disturbance and the following recovery, e.g. 5.5 s to the end of the recovery.

    Table 2, "Maximum deviation (1e-4 rad)". The paper cites [39] without a definition; the
    definition and window are ours.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing.
    e : array_like, shape (N,) or (N, n)
        Error signal, one column per link (rad).
    t_start, t_stop : float
        Window :math:`[t_0, t_1]`, s, inside the data.

    Returns
    -------
    float or ndarray, shape (n,)
        :math:`e_{\max,i}` in the unit of ``e``.
    """
    ta = _check_time(t)
    x, one_d = _check_signal(ta, e, "e")
    start, stop = _check_window(ta, t_start, t_stop, ("t_start", "t_stop"))
    _, xw = _clip(ta, x, start, stop)
    return _finish(np.max(np.abs(xw), axis=0), one_d)


# --------------------------------------------------------------------------- chattering


def total_variation_rate(
    t: ArrayLike, u: ArrayLike, t_start: float | None = None, t_stop: float | None = None
) -> FloatOrArray:
    r"""Total variation of a torque signal per second, a chattering measure.

    .. math:: \mathrm{TV}_i = \frac{1}{t_1 - t_0}\sum_k |u_i(t_{k+1}) - u_i(t_k)|,

    summed over the samples in :math:`[t_0, t_1]` (bounds linearly interpolated). A smooth
    :math:`A\sin(2\pi f t)` gives :math:`4 A f`; switching adds its jump heights times its
    switching rate, so the number grows with chattering amplitude and frequency.

    The paper (Sections 7.1 and 7.3, Figures 7, 11 and 15) judges chattering by eye; this
    measure is ours. Sampling cannot see variation between samples, so compare signals on
    grids of similar density (e.g. the same solver output step).

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing.
    u : array_like, shape (N,) or (N, n)
        Torque samples, one column per joint (N·m).
    t_start, t_stop : float, optional
        Window in s; default the whole record.

    Returns
    -------
    float or ndarray, shape (n,)
        Total variation rate in N·m/s (unit of ``u`` per second).
    """
    ta = _check_time(t)
    x, one_d = _check_signal(ta, u, "u")
    start, stop = _check_window(ta, t_start, t_stop, ("t_start", "t_stop"))
    _, xw = _clip(ta, x, start, stop)
    return _finish(np.sum(np.abs(np.diff(xw, axis=0)), axis=0) / (stop - start), one_d)


def _resample(
    t: FloatArray, x: FloatArray, start: float, stop: float, fs: float | None
) -> tuple[FloatArray, float]:
    """Uniform samples on [start, stop) at fs (default: the mean sample rate in the window)."""
    if fs is None:
        n_in = int(np.count_nonzero((t >= start) & (t <= stop)))
        fs = max(n_in - 1, 2) / (stop - start)
    # the small slack keeps e.g. 1.0 s * 1000 Hz at 1000 samples despite rounding
    n = int(np.floor((stop - start) * fs + 1e-9))
    if n < 4:
        raise ValueError(f"fs={fs!r} Hz gives fewer than 4 samples in the window; raise fs")
    # endpoint excluded: a signal periodic in the window is then periodic for the DFT as well
    tq = start + np.arange(n) / fs
    return _interp_rows(t, x, tq), fs


def high_frequency_power_share(
    t: ArrayLike,
    u: ArrayLike,
    cutoff_hz: float,
    *,
    t_start: float | None = None,
    t_stop: float | None = None,
    fs: float | None = None,
    detrend: Literal["constant", "linear", "none"] = "constant",
    window: Literal["hann", "boxcar"] = "hann",
) -> FloatOrArray:
    r"""Share of the fluctuating power of a torque signal above a cutoff frequency.

    The window :math:`[t_0, t_1)` is resampled uniformly at ``fs`` (linear interpolation,
    ``M`` samples), detrended, multiplied by a window :math:`w` (periodic Hann by default, to
    keep leakage of the strong low-frequency tracking torque out of the high band), and
    transformed, :math:`X_k = \mathrm{DFT}(w\,\tilde u)_k`, :math:`f_k = k f_s / M`. Then

    .. math:: S_i = \frac{\sum_{f_k > f_c} c_k |X_k|^2}{\sum_{k} c_k |X_k|^2},

    with one-sided weights :math:`c_k = 2` except :math:`c_k = 1` at DC and Nyquist. For
    :math:`a_1 \sin(2\pi f_1 t) + a_2 \sin(2\pi f_2 t)` with :math:`f_1 < f_c < f_2` away from
    the cutoff, :math:`S \approx a_2^2 / (a_1^2 + a_2^2)`. A signal with no fluctuating
    power (constant after detrending) has no high-frequency power: :math:`S = 0`.

    The paper judges chattering by eye (Figures 7, 11, 15); this measure is ours. Pick the
    cutoff well above the reference frequency (2.5 Hz for (74)) and below fs / 2.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing (non-uniform allowed; it is resampled).
    u : array_like, shape (N,) or (N, n)
        Torque samples, one column per joint (N·m).
    cutoff_hz : float
        Cutoff :math:`f_c` in Hz, ``0 < cutoff_hz < fs / 2``.
    t_start, t_stop : float, optional
        Window in s; default the whole record.
    fs : float, optional
        Resampling rate in Hz; default the mean sample rate of the data in the window. Linear
        interpolation attenuates content near fs / 2 of a coarse grid; pass ``fs`` at or
        above the original rate.
    detrend : {"constant", "linear", "none"}, default "constant"
        Remove the mean (default) or a least-squares line before windowing. "linear" also
        removes part of a slow tracking torque that spans few periods, biasing S upward.
    window : {"hann", "boxcar"}, default "hann"
        Periodic Hann or rectangular window.

    Returns
    -------
    float or ndarray, shape (n,)
        :math:`S_i` in [0, 1] (dimensionless).
    """
    ta = _check_time(t)
    x, one_d = _check_signal(ta, u, "u")
    start, stop = _check_window(ta, t_start, t_stop, ("t_start", "t_stop"))
    fc = _positive(cutoff_hz, "cutoff_hz")
    if fs is not None:
        fs = _positive(fs, "fs")
    xs, fs = _resample(ta, x, start, stop, fs)
    if not fc < fs / 2:
        raise ValueError(f"cutoff_hz must be below the Nyquist frequency {fs / 2:g} Hz, got {fc!r}")
    m = xs.shape[0]
    if detrend == "constant":
        xs = xs - xs.mean(axis=0)
    elif detrend == "linear":
        basis = np.column_stack((np.ones(m), np.arange(m, dtype=float)))
        xs = xs - basis @ np.linalg.lstsq(basis, xs, rcond=None)[0]
    elif detrend != "none":
        raise ValueError(f"detrend must be 'constant', 'linear' or 'none', got {detrend!r}")
    if window == "hann":
        xs = xs * (0.5 - 0.5 * np.cos(2.0 * np.pi * np.arange(m) / m))[:, None]
    elif window != "boxcar":
        raise ValueError(f"window must be 'hann' or 'boxcar', got {window!r}")
    power = np.abs(np.fft.rfft(xs, axis=0)) ** 2
    weight = np.full(power.shape[0], 2.0)
    weight[0] = 1.0
    if m % 2 == 0:
        weight[-1] = 1.0
    power *= weight[:, None]
    total = power.sum(axis=0)
    high = power[np.fft.rfftfreq(m, d=1.0 / fs) > fc].sum(axis=0)
    # np.divide with where= avoids a 0/0 (and its RuntimeWarning) for a constant signal.
    share = np.divide(high, total, out=np.zeros_like(total), where=total > 0)
    return _finish(share, one_d)


@dataclass(frozen=True, eq=False)
class ChatteringMeasures:
    """Both chattering measures of one torque signal (see :func:`chattering_measures`).

    Attributes
    ----------
    total_variation_rate : ndarray, shape (n,)
        Total variation per second, N·m/s.
    high_frequency_power_share : ndarray, shape (n,)
        Share of fluctuating power above ``cutoff_hz``, in [0, 1].
    cutoff_hz : float
        Cutoff used for the power share, Hz.
    """

    total_variation_rate: FloatArray
    high_frequency_power_share: FloatArray
    cutoff_hz: float


def chattering_measures(
    t: ArrayLike,
    u: ArrayLike,
    cutoff_hz: float,
    *,
    t_start: float | None = None,
    t_stop: float | None = None,
    fs: float | None = None,
) -> ChatteringMeasures:
    """Total variation rate and high-frequency power share of a torque signal on one window.

    Parameters
    ----------
    t, u, t_start, t_stop
        As in :func:`total_variation_rate`.
    cutoff_hz, fs
        As in :func:`high_frequency_power_share` (defaults: mean removal, periodic Hann).

    Returns
    -------
    ChatteringMeasures
        Both measures, as arrays of shape (n,) even for a 1-D ``u``.
    """
    tv = total_variation_rate(t, u, t_start, t_stop)
    share = high_frequency_power_share(t, u, cutoff_hz, t_start=t_start, t_stop=t_stop, fs=fs)
    return ChatteringMeasures(np.atleast_1d(tv), np.atleast_1d(share), float(cutoff_hz))


# --------------------------------------------------------------------------- Table 2 summary


@dataclass(frozen=True, eq=False)
class TrackingSummary:
    """The Table 2 criteria of one tracking-error record (see :func:`summarize`).

    Attributes
    ----------
    adjusting_time, recovery_time : ndarray, shape (n,)
        s; ``inf`` where a link does not settle/recover in its window.
    steady_state_error, maximum_deviation, rms : ndarray, shape (n,)
        In the unit of ``e`` (rad).
    rms_norm : float
        RMS of the error norm (row "e"), unit of ``e``.
    """

    adjusting_time: FloatArray
    recovery_time: FloatArray
    steady_state_error: FloatArray
    maximum_deviation: FloatArray
    rms: FloatArray
    rms_norm: float


def summarize(
    t: ArrayLike,
    e: ArrayLike,
    *,
    band: ArrayLike,
    t0: float,
    t_disturbance: float,
    recovery_stop: float,
    deviation_window: tuple[float, float],
    steady_window: float,
    steady_stop: float,
    rms_window: tuple[float, float],
    relative_band: bool = False,
) -> TrackingSummary:
    """Compute the Table 2 set for a tracking error, with every band and window explicit.

    * adjusting time: :func:`adjusting_time` on ``[t0, t_disturbance]`` (the initial
      transient, ended by the disturbance);
    * recovery time: :func:`recovery_time` on ``[t_disturbance, recovery_stop]``;
    * steady-state error: :func:`steady_state_error` (mean magnitude) on
      ``(steady_stop - steady_window, steady_stop]``;
    * maximum deviation: :func:`maximum_deviation` on ``deviation_window``;
    * RMS (rows e1, e2 and e): :func:`rms` and :func:`rms_norm` on ``rms_window``.

    The paper cites [39] for these criteria without definitions, bands or windows; these are
    ours, and none is defaulted so that every reported number states its settings.

    Parameters
    ----------
    t : array_like, shape (N,)
        Time in s, strictly increasing.
    e : array_like, shape (N,) or (N, n)
        Tracking error, one column per link (rad).
    band : float or array_like, shape (n,)
        Band for adjusting and recovery time (absolute in rad, or relative, see
        ``relative_band``).
    t0 : float
        Start of the initial transient, s.
    t_disturbance : float
        Disturbance onset, s (5.5 s in the paper).
    recovery_stop : float
        End of the recovery assessment, s.
    deviation_window : (float, float)
        Window of the maximum deviation, s.
    steady_window : float
        Length of the steady-state window, s.
    steady_stop : float
        End of the steady-state window, s.
    rms_window : (float, float)
        Window of the RMS values, s.
    relative_band : bool, default False
        Interpret ``band`` as a fraction of the peak error of each window.

    Returns
    -------
    TrackingSummary
        All criteria as arrays of shape (n,) (``rms_norm`` a float).
    """
    return TrackingSummary(
        adjusting_time=np.atleast_1d(
            adjusting_time(t, e, band, t0, t_stop=t_disturbance, relative=relative_band)
        ),
        recovery_time=np.atleast_1d(
            recovery_time(t, e, t_disturbance, band, t_stop=recovery_stop, relative=relative_band)
        ),
        steady_state_error=np.atleast_1d(
            steady_state_error(t, e, steady_window, t_stop=steady_stop)
        ),
        maximum_deviation=np.atleast_1d(maximum_deviation(t, e, *deviation_window)),
        rms=np.atleast_1d(rms(t, e, *rms_window)),
        rms_norm=rms_norm(t, e, *rms_window),
    )
