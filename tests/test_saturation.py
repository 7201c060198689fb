"""Tests for the smooth saturation functions of the reaching laws (21), (25)."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from fjctl import saturation as S

SMOOTH = ("atan", "tanh", "sat", "sigmoid")
FACTORS = (0.5, 1.0, 7.0, 250.0)

# Limits as s -> +inf, and slopes at s = 0 divided by the factor.
LIMIT = {"atan": np.pi / 2, "tanh": 1.0, "sat": 1.0, "sigmoid": 1.0, "sign": 1.0}
SLOPE_PER_FACTOR = {"atan": 1.0, "tanh": 1.0, "sat": 1.0, "sigmoid": 0.5}


def reference_value(name: str, s: np.ndarray, factor: float) -> np.ndarray:
    """Formulas as written in the module docs, evaluated independently."""
    x = factor * s
    if name == "atan":
        return np.arctan(x)
    if name == "tanh":
        return np.tanh(x)
    if name == "sat":
        return np.clip(x, -1.0, 1.0)
    if name == "sigmoid":
        with np.errstate(over="ignore"):  # exp(-x) = inf gives the right limit -1
            return 2.0 / (1.0 + np.exp(-x)) - 1.0
    return np.sign(s)


def reference_derivative(name: str, s: np.ndarray, factor: float) -> np.ndarray:
    """Analytic d/ds of each smooth saturation function."""
    x = factor * s
    if name == "atan":
        return factor / (1.0 + x**2)
    if name == "tanh":
        return factor * (1.0 - np.tanh(x) ** 2)
    if name == "sat":
        return np.where(np.abs(x) < 1.0, factor, 0.0)
    e = np.exp(-x)  # sigmoid; only called on moderate x
    return 2.0 * factor * e / (1.0 + e) ** 2


@pytest.fixture(scope="module")
def grid() -> np.ndarray:
    rng = np.random.default_rng(20220321)
    return np.sort(np.concatenate([rng.uniform(-3.0, 3.0, 400), [-1.0, 0.0, 1.0]]))


def test_registry_codes_roundtrip():
    assert S.SATURATION_KINDS == ("atan", "tanh", "sat", "sigmoid", "sign")
    codes = [S.saturation_code(name) for name in S.SATURATION_KINDS]
    assert codes == list(range(5))
    assert codes == [S.KIND_ATAN, S.KIND_TANH, S.KIND_SAT, S.KIND_SIGMOID, S.KIND_SIGN]
    for name in S.SATURATION_KINDS:
        assert S.get_saturation(name) is getattr(S, name)


@pytest.mark.parametrize("bad", ["arctan", "ATAN", "", None, 0])
def test_unknown_name_lists_valid_names(bad):
    with pytest.raises(ValueError, match="atan, tanh, sat, sigmoid, sign"):
        S.saturation_code(bad)
    with pytest.raises(ValueError, match="unknown saturation function"):
        S.get_saturation(bad)


@pytest.mark.parametrize("name", S.SATURATION_KINDS)
@pytest.mark.parametrize("factor", FACTORS)
def test_values_match_formulas(name, factor, grid):
    assert_allclose(
        S.get_saturation(name)(grid, factor),
        reference_value(name, grid, factor),
        rtol=1e-13,
        atol=1e-15,
    )


@pytest.mark.parametrize("name", S.SATURATION_KINDS)
@pytest.mark.parametrize("factor", FACTORS)
def test_odd_zero_at_origin_and_monotone(name, factor, grid):
    f = S.get_saturation(name)
    assert_array_equal(f(-grid, factor), -f(grid, factor))
    assert f(0.0, factor) == 0.0
    assert np.all(np.diff(f(grid, factor)) >= 0.0)


@pytest.mark.parametrize("name", SMOOTH)
@pytest.mark.parametrize("factor", FACTORS)
def test_slope_at_origin(name, factor):
    f = S.get_saturation(name)
    # Step well inside the boundary layer of `sat` (|s| < 1 / factor).
    h = 1e-6 / factor
    fd = (f(h, factor) - f(-h, factor)) / (2.0 * h)
    expected = SLOPE_PER_FACTOR[name] * factor
    assert_allclose(fd, expected, rtol=1e-8)
    assert_allclose(reference_derivative(name, np.array(0.0), factor), expected, rtol=1e-15)


@pytest.mark.parametrize("name", SMOOTH)
@pytest.mark.parametrize("factor", (0.5, 1.0, 7.0))
def test_derivative_matches_central_differences(name, factor, grid):
    f = S.get_saturation(name)
    s = grid
    if name == "sat":
        # The clip has kinks at |s| = 1 / factor: stay away from them.
        s = s[np.abs(np.abs(factor * s) - 1.0) > 1e-3]
    h = 1e-6
    fd = (f(s + h, factor) - f(s - h, factor)) / (2.0 * h)
    assert_allclose(fd, reference_derivative(name, s, factor), rtol=1e-6, atol=1e-8)


@pytest.mark.parametrize("name", S.SATURATION_KINDS)
def test_limits_at_infinity(name):
    f = S.get_saturation(name)
    big = np.array([-np.inf, -1e300, -1e6, 1e6, 1e300, np.inf])
    expected = LIMIT[name] * np.sign(big)
    assert_allclose(f(big, 3.0), expected, rtol=1e-6)
    assert_allclose(f(big[[0, -1]], 3.0), expected[[0, -1]], rtol=0, atol=0)


@pytest.mark.parametrize("name", SMOOTH)
def test_converges_to_sign_as_factor_grows(name):
    s = np.concatenate([-np.geomspace(1.0, 1e-2, 50), np.geomspace(1e-2, 1.0, 50)])
    f = S.get_saturation(name)
    errors = [
        np.max(np.abs(f(s, factor) / LIMIT[name] - np.sign(s)))
        for factor in (1.0, 10.0, 1e2, 1e3, 1e4, 1e5)
    ]
    assert np.all(np.diff(errors) <= 0.0)
    assert errors[0] > 0.1
    # Worst case at |s| = 1e-2, i.e. x = 1e3: atan leaves (2/pi) / 1e3.
    assert errors[-1] < 1e-3


def test_no_overflow_warnings_for_huge_arguments():
    s = np.array([-np.inf, -1.7e308, -1e5, 0.0, 1e5, 1.7e308, np.inf])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for name in S.SATURATION_KINDS:
            out = S.get_saturation(name)(s, 1e3)
            assert np.all(np.isfinite(out))
            assert_allclose(np.abs(out[[0, 1, 5, 6]]), LIMIT[name], rtol=1e-15)


@pytest.mark.parametrize("name", S.SATURATION_KINDS)
@pytest.mark.parametrize(
    "factor", [0.0, -1.0, np.nan, np.inf, -np.inf, "2", None, [1.0], np.ones(2), True]
)
def test_bad_factor_raises(name, factor):
    with pytest.raises(ValueError, match="factor"):
        S.get_saturation(name)(np.ones(3), factor)


@pytest.mark.parametrize("factor", [2, np.float32(2.0), np.array(2.0)])
def test_factor_accepts_real_scalars(factor):
    assert_allclose(S.tanh(0.25, factor), np.tanh(0.5), rtol=1e-15)


def test_shapes_and_scalars_preserved():
    s = np.linspace(-1.0, 1.0, 12).reshape(3, 4)
    for name in S.SATURATION_KINDS:
        f = S.get_saturation(name)
        assert f(s, 2.0).shape == (3, 4)
        assert np.ndim(f(0.3, 2.0)) == 0
        assert_allclose(f([0.3, -0.2], 2.0), f(np.array([0.3, -0.2]), 2.0), rtol=0)


def test_kernel_rejects_unknown_code():
    with pytest.raises(ValueError, match="unknown saturation kind"):
        S.saturate(np.ones(2), 99, 1.0)


