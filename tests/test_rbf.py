"""Tests for the RBF network (32)-(35) of the sliding-mode controllers."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from fjctl import rbf as R


def hand_activations(E: np.ndarray, centres: np.ndarray, width: np.ndarray) -> np.ndarray:
    """(33) by broadcasting: phi_ij = exp(-||E_i - T_j||^2 / (2 U_i^2))."""
    diff = E[:, :, None] - centres[None, :, :]  # (n, 2, m)
    return np.exp(-np.sum(diff**2, axis=1) / (2.0 * width[:, None] ** 2))


@pytest.fixture(scope="module")
def rng() -> np.random.Generator:
    return np.random.default_rng(32_35)


@pytest.mark.parametrize(("n", "m"), [(1, 1), (2, 5), (3, 7)])
def test_activations_equal_33(rng: np.random.Generator, n: int, m: int) -> None:
    E = rng.normal(scale=2.0, size=(n, 2))
    centres = rng.uniform(-1.5, 1.5, size=(2, m))
    width = rng.uniform(0.5, 3.0, size=n)
    expected = hand_activations(E, centres, width)
    assert_allclose(R.rbf_activations(E[:, 0].copy(), E[:, 1].copy(), centres, width),
                    expected, rtol=1e-14, atol=0)
    config = R.RBFConfig(centres, width, 1.0)
    assert_allclose(config.activations(E), expected, rtol=1e-14, atol=0)


def test_paper_centres_are_section_7() -> None:
    row = [-1.0, -0.5, 0.0, 0.5, 1.0]
    assert_array_equal(R.PAPER_CENTRES, [row, row])
    assert not R.PAPER_CENTRES.flags.writeable
    slow, fast = R.RBFConfig.paper_slow(), R.RBFConfig.paper_fast()
    assert slow.nodes == fast.nodes == 5
    assert float(slow.width) == float(fast.width) == 3.0
    assert float(slow.gain) == 2000.0
    assert float(fast.gain) == 1.0


def test_activation_at_a_centre_is_one() -> None:
    # E_i on node j's centre: phi_ij = 1, and the others follow (33) exactly.
    config = R.RBFConfig.paper_slow()
    phi = config.activations([[0.5, 0.5]])
    dist2 = 2.0 * (np.array([-1.0, -0.5, 0.0, 0.5, 1.0]) - 0.5) ** 2
    assert_allclose(phi[0], np.exp(-dist2 / 18.0), rtol=1e-15)
    assert phi[0, 3] == 1.0


@pytest.mark.parametrize(("n", "m"), [(1, 3), (2, 5), (4, 2)])
def test_output_34_and_weight_rate_35(rng: np.random.Generator, n: int, m: int) -> None:
    phi = rng.uniform(0.0, 1.0, size=(n, m))
    W = rng.normal(size=(n, m))
    s = rng.normal(size=n)
    gamma = rng.uniform(1.0, 10.0, size=n)
    # (34): delta_hat_i = W_i^T phi_i; weights are stored row-major.
    assert_allclose(R.rbf_output(W.reshape(-1), phi), np.einsum("ij,ij->i", W, phi), rtol=1e-14)
    # (35): dW_i/dt = gamma_i s_i phi_i.
    expected = (gamma * s)[:, None] * phi
    assert_allclose(R.rbf_weight_rate(s, phi, gamma), expected.reshape(-1), rtol=1e-15)


def test_no_nodes_give_zero_output() -> None:
    phi = R.rbf_activations(np.ones(2), np.ones(2), np.zeros((2, 0)), np.ones(2))
    assert phi.shape == (2, 0)
    assert_array_equal(R.rbf_output(np.zeros(0), phi), [0.0, 0.0])
    assert R.rbf_weight_rate(np.ones(2), phi, np.ones(2)).shape == (0,)


def test_weight_labels_are_row_major() -> None:
    assert R.weight_labels("W_s", 2, 3) == [
        "W_s[0,0]", "W_s[0,1]", "W_s[0,2]", "W_s[1,0]", "W_s[1,1]", "W_s[1,2]",
    ]


def test_vectors_broadcast_and_check_length() -> None:
    config = R.RBFConfig(R.PAPER_CENTRES, [1.0, 2.0], 5.0)
    assert_array_equal(config.width_vector(2), [1.0, 2.0])
    assert_array_equal(config.gain_vector(3), [5.0, 5.0, 5.0])
    with pytest.raises(ValueError, match="width must be a scalar or have length 3"):
        config.width_vector(3)


@pytest.mark.parametrize(
    ("centres", "width", "gain", "match"),
    [
        (np.zeros((3, 5)), 1.0, 1.0, r"centres must have shape \(2, m\)"),
        (np.zeros((2, 0)), 1.0, 1.0, r"centres must have shape \(2, m\) with m >= 1"),
        ([[0.0, np.nan], [0.0, 0.0]], 1.0, 1.0, "centres must be finite"),
        ("abc", 1.0, 1.0, "centres must be a finite"),
        (np.zeros((2, 5)), 0.0, 1.0, "width must be positive and finite"),
        (np.zeros((2, 5)), [[1.0]], 1.0, "width must be a scalar or a 1-D array"),
        (np.zeros((2, 5)), 1.0, -2.0, "gain must be positive and finite"),
        (np.zeros((2, 5)), 1.0, np.inf, "gain must be positive and finite"),
    ],
)
def test_config_rejects_bad_values(centres, width, gain, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        R.RBFConfig(centres, width, gain)


@pytest.mark.parametrize("E", [np.zeros(2), np.zeros((2, 3)), [[0.0, np.nan]]])
def test_activations_reject_bad_inputs(E) -> None:
    with pytest.raises(ValueError, match=r"E must be a finite \(n, 2\) array"):
        R.RBFConfig.paper_slow().activations(E)


def test_config_is_frozen_and_compares_by_value() -> None:
    a, b = R.RBFConfig.paper_slow(), R.RBFConfig(R.PAPER_CENTRES.copy(), 3, 2000)
    assert a == b
    assert hash(a) == hash(b)
    assert a != R.RBFConfig.paper_fast()
    assert not np.asarray(a.centres).flags.writeable
    with pytest.raises(AttributeError):
        a.gain = 3.0  # type: ignore[misc]
