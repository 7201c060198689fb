"""Input validation shared by the numeric modules (clear errors, no NaN leaks)."""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["as_positive_vector", "as_vector"]


def as_vector(value: Any, n: int, name: str, *, finite: bool = True) -> np.ndarray:
    """``value`` as a float array of shape ``(n,)``, or ValueError naming ``name``."""
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have shape ({n},), got shape {arr.shape}")
    if finite and not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    return arr


def as_positive_vector(value: Any, n: int, name: str) -> np.ndarray:
    """A scalar or length-``n`` array of positive finite floats, as shape ``(n,)``."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have length {n}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be positive and finite, got {arr}")
    return arr
