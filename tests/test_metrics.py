"""Known-answer tests for fjctl.metrics: every expected value is derived analytically here."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fjctl import metrics as m

RNG_SEED = 20220622


def _random_grid(t0: float, t1: float, n: int, seed: int = RNG_SEED) -> np.ndarray:
    """Sorted random interior points plus both ends: a strongly non-uniform grid."""
    rng = np.random.default_rng(seed)
    return np.concatenate(([t0], np.sort(rng.uniform(t0, t1, n - 2)), [t1]))


# --------------------------------------------------------------------------- RMS


@pytest.mark.parametrize(
    ("amplitude", "freq", "phase", "periods"),
    [(1.0, 1.0, 0.0, 1), (0.05, 2.5, np.pi / 6, 3), (3.0, 10.0, 1.0, 7)],
)
def test_rms_sine_whole_periods(amplitude, freq, phase, periods):
    t = np.linspace(0.0, periods / freq, 20001)
    e = amplitude * np.sin(2 * np.pi * freq * t + phase)
    assert_allclose(m.rms(t, e), amplitude / np.sqrt(2), rtol=1e-6)


def test_rms_sine_on_random_nonuniform_grid():
    t = _random_grid(0.0, 2.0, 200_000)
    e = np.column_stack((np.sin(2 * np.pi * t), 0.5 * np.cos(6 * np.pi * t)))
    assert_allclose(m.rms(t, e), [1 / np.sqrt(2), 0.5 / np.sqrt(2)], rtol=1e-4)


def test_rms_weights_by_time_not_by_sample_count():
    # 20000 steps on [0, 0.5], 500 on [0.5, 1]: a sample mean would weight the first half 40x.
    t = np.concatenate((np.linspace(0.0, 0.5, 20001), np.linspace(0.5, 1.0, 501)[1:]))
    e = t.copy()  # ramp: RMS over [0, 1] is 1/sqrt(3)
    assert_allclose(m.rms(t, e), 1 / np.sqrt(3), rtol=1e-5)
    assert abs(np.sqrt(np.mean(e**2)) - 1 / np.sqrt(3)) > 0.1  # the naive answer is far off


@pytest.mark.parametrize(("t_start", "t_stop"), [(0.25, 0.75), (0.1234, 0.9), (0.0, 0.3333)])
def test_rms_window_between_grid_points(t_start, t_stop):
    t = np.linspace(0.0, 1.0, 7001)  # step 1/7000: the bounds are not grid points
    expected = np.sqrt((t_stop**3 - t_start**3) / (3 * (t_stop - t_start)))
    assert_allclose(m.rms(t, t, t_start, t_stop), expected, rtol=1e-6)


def test_rms_constant_is_exact_on_any_grid():
    t = _random_grid(-1.0, 3.0, 50)
    e = np.column_stack((np.full(50, -0.2), np.full(50, 7.0)))
    assert_allclose(m.rms(t, e), [0.2, 7.0], rtol=1e-13)


def test_rms_returns_float_for_1d_and_array_for_2d():
    t = np.linspace(0, 1, 11)
    assert isinstance(m.rms(t, t), float)
    assert np.shape(m.rms(t, np.column_stack((t, t)))) == (2,)


def test_rms_norm_equals_root_sum_square_and_rms_of_norm():
    t = _random_grid(0.0, 1.0, 3000, seed=7)
    rng = np.random.default_rng(8)
    e = rng.normal(size=(3000, 2)) * [0.01, 0.03]
    per_link = m.rms(t, e, 0.1, 0.9)
    assert_allclose(m.rms_norm(t, e, 0.1, 0.9), np.sqrt(np.sum(per_link**2)), rtol=1e-12)
    # On grid-point bounds it is also the RMS of the sampled norm (between samples the norm of
    # the interpolated vector differs from the interpolated norm, so bounds must be nodes).
    norm = np.linalg.norm(e, axis=1)
    assert_allclose(m.rms_norm(t, e, t[300], t[2700]), m.rms(t, norm, t[300], t[2700]), rtol=1e-12)
    assert_allclose(m.rms_norm(t, e), m.rms(t, norm), rtol=1e-12)


def test_rms_norm_of_rotating_vector_is_its_radius():
    t = _random_grid(0.0, 1.3, 500)
    e = 0.3 * np.column_stack((np.cos(9 * t), np.sin(9 * t)))  # |e| = 0.3 at every instant
    assert_allclose(m.rms_norm(t, e), 0.3, rtol=1e-13)


# --------------------------------------------------------------------------- adjusting time


@pytest.mark.parametrize(("tau", "band"), [(0.1, 0.05), (0.3, 1e-3), (1.0, 0.5)])
def test_adjusting_time_exponential_decay(tau, band):
    t = np.linspace(0.0, 20 * tau, 200_001)  # link 2 settles by 2 tau ln(2000) < 16 tau
    e = np.column_stack((np.exp(-t / tau), -2.0 * np.exp(-t / (2 * tau))))
    expected = [tau * np.log(1 / band), 2 * tau * np.log(2 / band)]
    assert_allclose(m.adjusting_time(t, e, band), expected, atol=1e-6)


def test_adjusting_time_measured_from_t0():
    t0, tau, band = 2.0, 0.2, 0.01
    t = np.linspace(1.0, 5.0, 40_001)
    e = np.where(t < t0, 1.0, np.exp(-(t - t0) / tau))
    assert_allclose(m.adjusting_time(t, e, band, t0), tau * np.log(1 / band), atol=1e-6)


def test_adjusting_time_relative_band():
    tau = 0.25
    t = np.linspace(0.0, 3.0, 30_001)
    e = 3.0 * np.exp(-t / tau)  # peak |e| on the window is 3
    assert_allclose(m.adjusting_time(t, e, 0.02, relative=True), tau * np.log(50), atol=1e-6)


def test_adjusting_time_counts_the_last_entry_not_the_first():
    # piecewise-linear knots on the grid: enters |e| <= 0.25 at 0.75, leaves at 1.5,
    # re-enters for good at 2.5
    t = np.linspace(0.0, 4.0, 401)
    e = np.interp(t, [0, 1, 2, 3, 4], [1.0, 0.0, 0.5, 0.0, 0.0])
    assert_allclose(m.adjusting_time(t, e, 0.25), 2.5, atol=1e-12)


def test_adjusting_time_interpolates_a_sign_change_between_samples():
    # linear from +1 to -0.1 on [0, 1]: reaches +0.5 at s = 0.5 / 1.1
    t = np.array([0.0, 1.0, 2.0])
    e = np.array([1.0, -0.1, 0.05])
    assert_allclose(m.adjusting_time(t, e, 0.5), 0.5 / 1.1, rtol=1e-14)


def test_adjusting_time_per_link_band_and_inside_from_start():
    t = np.linspace(0.0, 1.0, 101)
    e = np.column_stack((np.full(101, 0.01), 1.0 - t))
    assert_allclose(m.adjusting_time(t, e, [0.02, 0.4]), [0.0, 0.6], atol=1e-12)


def test_adjusting_time_never_settles_is_inf():
    t = np.linspace(0.0, 2.0, 2001)
    e = np.column_stack((np.cos(2 * np.pi * t), np.exp(-t / 0.1)))  # cos ends outside, at 1
    result = m.adjusting_time(t, e, 0.1)
    assert result[0] == np.inf
    assert_allclose(result[1], 0.1 * np.log(10), atol=1e-6)


def test_adjusting_time_t_stop_excludes_a_later_disturbance():
    t = np.linspace(0.0, 8.0, 80_001)
    e = np.exp(-t / 0.2) + np.where(t > 5.5, 1.0, 0.0)  # a persistent offset from 5.5 s on
    assert m.adjusting_time(t, e, 0.01) == np.inf
    assert_allclose(m.adjusting_time(t, e, 0.01, t_stop=5.5), 0.2 * np.log(100), atol=1e-6)


# --------------------------------------------------------------------------- recovery time


def _bump(t: np.ndarray, t_d: float, duration: float, amplitude: float) -> np.ndarray:
    """Half-sine disturbance response: zero, then A sin(pi (t - t_d) / D) on [t_d, t_d + D]."""
    inside = (t >= t_d) & (t <= t_d + duration)
    return np.where(inside, amplitude * np.sin(np.pi * (t - t_d) / duration), 0.0)


@pytest.mark.parametrize(("amplitude", "band"), [(1.0, 0.1), (2e-3, 1e-4), (-0.5, 0.3)])
def test_recovery_time_half_sine_response(amplitude, band):
    t_d, duration = 5.5, 0.4
    t = np.linspace(0.0, 10.0, 200_001)
    e = _bump(t, t_d, duration, amplitude)
    # back inside for good when |A| sin(pi x / D) = b on the falling side
    expected = duration * (1 - np.arcsin(band / abs(amplitude)) / np.pi)
    assert_allclose(m.recovery_time(t, e, t_d, band), expected, atol=1e-6)


def test_recovery_time_per_link_with_window_end():
    t = np.linspace(0.0, 10.0, 100_001)
    e = np.column_stack((_bump(t, 5.5, 0.2, 1.0), _bump(t, 5.5, 0.6, -0.4)))
    # a later event at 8 s is outside the window [5.5, 7.0]
    e[:, 0] += _bump(t, 8.0, 0.5, 1.0)
    expected = [0.2 * (1 - np.arcsin(0.2) / np.pi), 0.6 * (1 - np.arcsin(0.5) / np.pi)]
    assert_allclose(m.recovery_time(t, e, 5.5, 0.2, t_stop=7.0), expected, atol=1e-6)


def test_recovery_time_zero_when_band_never_left_and_inf_when_not_recovered():
    t = np.linspace(0.0, 10.0, 10_001)
    e = np.column_stack((_bump(t, 5.5, 1.0, 0.05), np.where(t >= 5.5, 1.0, 0.0)))
    result = m.recovery_time(t, e, 5.5, 0.1)
    assert result[0] == 0.0
    assert result[1] == np.inf


def test_recovery_time_relative_band():
    t = np.linspace(0.0, 10.0, 200_001)
    e = _bump(t, 5.5, 0.4, 3.0)  # peak |e| on [5.5, 10] is 3
    expected = 0.4 * (1 - np.arcsin(0.1) / np.pi)
    assert_allclose(m.recovery_time(t, e, 5.5, 0.1, relative=True), expected, atol=1e-6)


# --------------------------------------------------------------------------- steady-state error


@pytest.mark.parametrize(
    ("statistic", "factor"), [("mean_abs", 2 / np.pi), ("rms", 1 / np.sqrt(2))]
)
def test_steady_state_error_of_residual_oscillation(statistic, factor):
    amplitude, freq = 2e-4, 2.5
    t = np.linspace(0.0, 10.0, 100_001)
    e = np.exp(-t / 0.1) + amplitude * np.sin(2 * np.pi * freq * t)  # transient dies by 9 s
    result = m.steady_state_error(t, e, 0.8, statistic=statistic)  # two periods
    assert_allclose(result, amplitude * factor, rtol=1e-6)


def test_steady_state_error_splits_zero_crossing_steps():
    # linear from +1 to -1: the exact mean |e| is 1/2, a plain trapezoid of |e_k| would give 1
    assert_allclose(m.steady_state_error([0.0, 1.0], [1.0, -1.0], 1.0), 0.5, rtol=1e-14)
    t = np.array([0.0, 1.0, 3.0])
    e = np.array([[3.0, 0.0], [-1.0, 2.0], [-1.0, -2.0]])
    # link 1: (9 + 1) / (2 * 4) over [0, 1] plus 1 * 2 over [1, 3] -> 3.25 / 3
    # link 2: 1 over [0, 1] (0 -> 2) plus 2 * 4 / (2 * 4) over [1, 3] -> 3 / 3
    assert_allclose(m.steady_state_error(t, e, 3.0), [3.25 / 3, 1.0], rtol=1e-14)


def test_steady_state_error_window_end():
    t = np.linspace(0.0, 10.0, 1001)
    e = np.column_stack((np.where(t < 5.0, 0.3, 1.0), -np.where(t < 5.0, 0.02, 5.0)))
    assert_allclose(m.steady_state_error(t, e, 1.5, t_stop=4.5), [0.3, 0.02], rtol=1e-13)


# --------------------------------------------------------------------------- maximum deviation


def test_maximum_deviation_of_gaussian_bumps():
    t = np.linspace(0.0, 10.0, 100_001)  # contains 6.0 and 6.2 exactly
    e = np.column_stack(
        (4e-5 * np.exp(-(((t - 6.0) / 0.1) ** 2)), -1.3e-4 * np.exp(-(((t - 6.2) / 0.2) ** 2)))
    )
    assert_allclose(m.maximum_deviation(t, e, 5.5, 7.5), [4e-5, 1.3e-4], rtol=1e-12)


def test_maximum_deviation_window_excluding_the_peak():
    t = np.linspace(0.0, 10.0, 100_001)
    e = np.exp(-(((t - 6.0) / 0.5) ** 2))
    t_stop = 5.72345  # between grid points, on the rising flank
    expected = np.exp(-(((t_stop - 6.0) / 0.5) ** 2))
    assert_allclose(m.maximum_deviation(t, e, 5.0, t_stop), expected, rtol=1e-7)


# --------------------------------------------------------------------------- chattering


@pytest.mark.parametrize(("amplitude", "freq"), [(1.0, 1.0), (0.3, 5.0), (12.0, 50.0)])
def test_total_variation_rate_of_sine(amplitude, freq):
    t = np.linspace(0.0, 1.0, 100_001)
    u = amplitude * np.sin(2 * np.pi * freq * t + 0.3)
    # Each of the 2f extrema lies within h/2 of a sample, so the sampled TV misses at most
    # 2 A (1 - cos(w h / 2)) <= A (w h)^2 / 4 per extremum: a relative loss <= (w h)^2 / 8.
    rtol = (2 * np.pi * freq * (t[1] - t[0])) ** 2 / 8
    assert_allclose(m.total_variation_rate(t, u), 4 * amplitude * freq, rtol=rtol)


def test_total_variation_rate_of_ramps_on_nonuniform_grid_and_window():
    t = _random_grid(0.0, 4.0, 300)
    u = np.column_stack((2.5 * t, -0.5 * t + 1.0))
    assert_allclose(m.total_variation_rate(t, u, 0.37, 3.1), [2.5, 0.5], rtol=1e-12)


def test_total_variation_rate_of_square_wave():
    # +-c switching 2f times per second: each switch is a jump of 2c -> 4 c f per second
    c, f = 0.2, 100.0
    t = np.linspace(0.0, 1.0, 1_000_001)
    u = c * np.sign(np.sin(2 * np.pi * f * t + 0.1))
    assert_allclose(m.total_variation_rate(t, u), 4 * c * f, rtol=1e-3)


@pytest.mark.parametrize(
    ("a1", "f1", "a2", "f2", "duration", "window", "tol"),
    [
        (1.0, 3.0, 0.1, 40.0, 1.0, "hann", 1e-9),  # whole periods: exact bins
        (5.0, 2.5, 0.5, 200.0, 2.0, "boxcar", 1e-9),
        (1.0, 2.5, 0.2, 150.0, 1.037, "hann", 1e-3),  # not whole periods: leakage, mean
        (10.0, 2.5, 1.0, 80.0, 3.3, "hann", 1e-3),
    ],
)
def test_high_frequency_power_share_two_sines(a1, f1, a2, f2, duration, window, tol):
    fs = 2000.0
    t = np.arange(int(round(duration * fs)) + 1) / fs
    u = 7.0 + a1 * np.sin(2 * np.pi * f1 * t + 0.4) + a2 * np.sin(2 * np.pi * f2 * t)
    share = m.high_frequency_power_share(t, u, 20.0, fs=fs, window=window)
    assert_allclose(share, a2**2 / (a1**2 + a2**2), atol=tol)


def test_high_frequency_power_share_per_column_and_nonuniform_grid():
    t = _random_grid(0.0, 1.0, 400_000)
    low, high = np.sin(2 * np.pi * 3 * t), np.sin(2 * np.pi * 60 * t)
    u = np.column_stack((low, high, low + 0.5 * high))
    share = m.high_frequency_power_share(t, u, 20.0, fs=1000.0)
    assert_allclose(share, [0.0, 1.0, 0.25 / 1.25], atol=1e-3)


def test_high_frequency_power_share_constant_signal_is_zero():
    t = np.linspace(0.0, 1.0, 1001)
    assert m.high_frequency_power_share(t, np.full(1001, 3.0), 50.0) == 0.0


def test_high_frequency_power_share_default_rate_uses_the_data_density():
    t = np.linspace(0.0, 1.0, 1001)  # 1000 Hz
    u = np.sin(2 * np.pi * 5 * t) + np.sin(2 * np.pi * 300 * t)
    assert_allclose(m.high_frequency_power_share(t, u, 100.0), 0.5, atol=1e-9)
    with pytest.raises(ValueError, match="Nyquist"):
        m.high_frequency_power_share(t, u, 600.0)


def test_chattering_measures_grow_with_switching_amplitude():
    t = np.linspace(0.0, 2.0, 400_001)
    smooth = 20.0 * np.sin(2 * np.pi * 2.5 * t)
    switching = np.sign(np.sin(2 * np.pi * 150.0 * t + 0.1))
    results = [m.chattering_measures(t, smooth + k * switching, 50.0) for k in (0.0, 0.5, 2.0)]
    tv = [r.total_variation_rate[0] for r in results]
    share = [r.high_frequency_power_share[0] for r in results]
    assert_allclose(tv[0], 4 * 20.0 * 2.5, rtol=1e-6)
    # a switching amplitude k adds a jump of 2k per switch, 300 switches per second
    assert_allclose(tv[1:], [tv[0] + 600 * 0.5, tv[0] + 600 * 2.0], rtol=2e-3)
    assert share[0] < 1e-6 < share[1] < share[2] < 1.0


# --------------------------------------------------------------------------- summarize


def test_summarize_synthetic_two_link_record():
    c, tau = np.array([0.05, -0.08]), np.array([0.1, 0.15])
    amp, dur = np.array([2e-3, -3e-3]), np.array([0.3, 0.5])
    t_d, band, t_end = 5.5, 1e-4, 10.0
    t = np.linspace(0.0, t_end, 200_001)
    e = np.column_stack(
        [c[i] * np.exp(-t / tau[i]) + _bump(t, t_d, dur[i], amp[i]) for i in range(2)]
    )
    s = m.summarize(
        t,
        e,
        band=band,
        t0=0.0,
        t_disturbance=t_d,
        recovery_stop=t_end,
        deviation_window=(t_d, 7.0),
        steady_window=1.0,
        steady_stop=5.0,
        rms_window=(0.0, t_end),
    )
    assert_allclose(s.adjusting_time, tau * np.log(np.abs(c) / band), atol=1e-5)
    assert_allclose(s.recovery_time, dur * (1 - np.arcsin(band / np.abs(amp)) / np.pi), atol=1e-5)
    assert_allclose(s.maximum_deviation, np.abs(amp), rtol=1e-6)
    # mean |c| exp(-t / tau) over [4, 5]
    steady = np.abs(c) * tau * (np.exp(-4 / tau) - np.exp(-5 / tau))
    assert_allclose(s.steady_state_error, steady, rtol=1e-3)
    # the transient and the bump do not overlap: integrals of c^2 e^(-2t/tau) and A^2 sin^2
    mean_sq = (c**2 * tau / 2 + amp**2 * dur / 2) / t_end
    assert_allclose(s.rms, np.sqrt(mean_sq), rtol=1e-5)
    assert_allclose(s.rms_norm, np.sqrt(mean_sq.sum()), rtol=1e-5)


# --------------------------------------------------------------------------- input validation

T = np.linspace(0.0, 1.0, 11)
E = np.zeros(11)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: m.rms(np.zeros((2, 11)), E), "t must be a 1-D array"),
        (lambda: m.rms([0.0], [0.0]), "at least 2 samples"),
        (lambda: m.rms(T[::-1], E), "strictly increasing"),
        (lambda: m.rms(np.r_[0.0, 0.0, T[2:]], E), "strictly increasing"),
        (lambda: m.rms(np.r_[np.nan, T[1:]], E), "t must be finite"),
        (lambda: m.rms(T, np.zeros(10)), r"e must have shape \(11,\)"),
        (lambda: m.rms(T, np.zeros((11, 2, 1))), "e must have shape"),
        (lambda: m.rms(T, np.r_[np.inf, E[1:]]), "e must be finite"),
        (lambda: m.rms(T, E, t_start=-0.5), "t_start must lie inside the data"),
        (lambda: m.rms(T, E, t_stop=1.5), "t_stop must lie inside the data"),
        (lambda: m.rms(T, E, 0.6, 0.4), "t_start must be less than t_stop"),
        (lambda: m.rms(T, E, np.nan, 0.4), "t_start must lie inside"),
        (lambda: m.adjusting_time(T, E, 0.0), "band must be finite and > 0"),
        (lambda: m.adjusting_time(T, E, -1e-3), "band must be finite and > 0"),
        (lambda: m.adjusting_time(T, E, 0.1, t0=2.0), "t0 must lie inside"),
        (lambda: m.adjusting_time(T, E, 1.5, relative=True), "relative band"),
        (lambda: m.adjusting_time(T, np.zeros((11, 2)), [0.1, 0.1, 0.1]), r"shape \(2,\)"),
        (lambda: m.recovery_time(T, E, 1.2, 0.1), "t_disturbance must lie inside"),
        (lambda: m.recovery_time(T, E, 0.5, np.nan), "band must be finite"),
        (lambda: m.steady_state_error(T, E, 0.0), "window must be finite and > 0"),
        (lambda: m.steady_state_error(T, E, 2.0), "t_stop - window must lie inside"),
        (lambda: m.steady_state_error(T, E, 0.5, statistic="max"), "statistic must be"),
        (lambda: m.maximum_deviation(T, E, 0.2, 1.1), "t_stop must lie inside"),
        (lambda: m.total_variation_rate(T, np.zeros((5, 2))), "u must have shape"),
        (lambda: m.high_frequency_power_share(T, E, 0.0), "cutoff_hz must be finite and > 0"),
        (lambda: m.high_frequency_power_share(T, E, 1.0, fs=-5.0), "fs must be finite and > 0"),
        (lambda: m.high_frequency_power_share(T, E, 1.0, fs=2.0), "fewer than 4 samples"),
        (lambda: m.high_frequency_power_share(T, E, 1.0, detrend="x"), "detrend must be"),
        (lambda: m.high_frequency_power_share(T, E, 1.0, window="x"), "window must be"),
    ],
)
def test_bad_input_raises(call, match):
    with pytest.raises(ValueError, match=match):
        call()


def test_window_bounds_off_by_rounding_are_clamped():
    t = np.linspace(0.0, 0.3, 4)
    e = np.ones(4)
    assert_allclose(m.rms(t, e, 0.0, 0.1 * 3), 1.0)  # 0.1 * 3 = 0.30000000000000004
    assert_allclose(m.maximum_deviation(t, e, -1e-15, 0.3), 1.0)
