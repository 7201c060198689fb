r"""Smooth saturation functions for the sliding-mode reaching laws.

The reaching laws (21) and (25) of Cheng, Liu & Lu (2022),

.. math::

    \dot s_s = -\epsilon_s \,\mathrm{sat}(s_s) - B_s s_s, \qquad
    \dot s_f = -\epsilon_f \,\mathrm{sat}(s_f) - B_f s_f,

use a monotone, odd, smooth saturation function with an adjustable
saturation factor in place of ``sign``. As the factor grows the function
approaches (a multiple of) ``sign(s)`` while staying continuous. Section 7
selects ``sat(.) = atan(.)``.

Five kinds are provided, all elementwise in ``x = factor * s`` with
saturation factor ``factor > 0``:

- ``atan``: ``arctan(x)``; range ``(-pi/2, pi/2)``; slope ``factor`` at 0.
- ``tanh``: ``tanh(x)``; range ``(-1, 1)``; slope ``factor`` at 0.
- ``sat``: ``clip(x, -1, 1)``; range ``[-1, 1]``; slope ``factor`` at 0.
- ``sigmoid``: ``2 / (1 + exp(-x)) - 1``; range ``(-1, 1)``; slope
  ``factor / 2`` at 0.
- ``sign``: ``sign(s)``, the discontinuous switching function (factor
  ignored).

``atan`` is kept exactly as the paper prints it, so its range is
``+-pi/2`` rather than ``+-1``: with it, the effective switching gain of
(21) is ``(pi/2) * epsilon_s`` for large ``|s|``. ``sat`` is the classical
boundary layer of width ``1 / factor``; it is continuous but not
differentiable at ``|s| = 1 / factor``.

Two layers are offered:

* the kernel :func:`saturate` (integer dispatch via :func:`saturation_code`,
  the same codes the C laws switch on);
* validated public functions :func:`atan`, :func:`tanh`, :func:`sat`,
  :func:`sigmoid`, :func:`sign`, and :func:`get_saturation`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_float_array

__all__ = [
    "SATURATION_KINDS",
    "KIND_ATAN",
    "KIND_TANH",
    "KIND_SAT",
    "KIND_SIGMOID",
    "KIND_SIGN",
    "saturation_code",
    "saturate",
    "get_saturation",
    "atan",
    "tanh",
    "sat",
    "sigmoid",
    "sign",
]

#: Names of the available saturation functions; the position of a name is
#: its integer code for :func:`saturate`.
SATURATION_KINDS: tuple[str, ...] = ("atan", "tanh", "sat", "sigmoid", "sign")

#: Code of ``atan`` for :func:`saturate`.
KIND_ATAN = 0
#: Code of ``tanh`` for :func:`saturate`.
KIND_TANH = 1
#: Code of ``sat`` (boundary layer) for :func:`saturate`.
KIND_SAT = 2
#: Code of ``sigmoid`` for :func:`saturate`.
KIND_SIGMOID = 3
#: Code of ``sign`` for :func:`saturate`.
KIND_SIGN = 4

SaturationFunction = Callable[..., Any]


def saturation_code(name: str) -> int:
    """Integer code of a saturation function, for the :func:`saturate` kernel.

    Parameters
    ----------
    name : str
        One of :data:`SATURATION_KINDS`: ``"atan"``, ``"tanh"``, ``"sat"``,
        ``"sigmoid"`` or ``"sign"``.

    Returns
    -------
    int
        Index of `name` in :data:`SATURATION_KINDS`.

    Raises
    ------
    ValueError
        If `name` is not a known saturation function.
    """
    if isinstance(name, str) and name in SATURATION_KINDS:
        return SATURATION_KINDS.index(name)
    raise ValueError(
        f"unknown saturation function {name!r}; valid names are {', '.join(SATURATION_KINDS)}"
    )
def saturate(s: Any, kind: int, factor: float) -> Any:
    """Elementwise smooth saturation used in the reaching laws (21) and (25).

    Numeric kernel: no validation. Use the
    public functions (:func:`atan`, ...) or :func:`get_saturation` for
    checked arguments.

    Parameters
    ----------
    s : float or ndarray
        Sliding variable, e.g. ``s_s`` of (19) or ``s_f`` of (23).
    kind : int
        Code from :func:`saturation_code` (``KIND_ATAN`` ... ``KIND_SIGN``).
    factor : float
        Saturation factor, ``> 0`` (not checked here). Ignored by ``sign``.

    Returns
    -------
    float or ndarray
        Same shape as `s`.

    Raises
    ------
    ValueError
        If `kind` is not a valid code.

    Notes
    -----
    ``sigmoid`` is evaluated through the identity
    ``2 / (1 + exp(-x)) - 1 = tanh(x / 2)``, which never overflows and has
    no cancellation near ``x = 0``. If ``factor * s`` overflows to ``+-inf``
    the result is still the correct limit; the public wrappers silence
    numpy's overflow warning for that reason.
    """
    if kind == KIND_ATAN:
        return np.arctan(factor * s)
    if kind == KIND_TANH:
        return np.tanh(factor * s)
    if kind == KIND_SAT:
        return np.minimum(np.maximum(factor * s, -1.0), 1.0)
    if kind == KIND_SIGMOID:
        return np.tanh(0.5 * factor * s)
    if kind == KIND_SIGN:
        return np.sign(s)
    raise ValueError("unknown saturation kind code")


def _check_factor(factor: Any) -> float:
    """Return `factor` as a float, or raise if it is not a finite positive scalar."""
    # float() would accept "2" and True; neither is a meaningful factor.
    if np.ndim(factor) != 0 or isinstance(factor, (bool, np.bool_, str, bytes)):
        raise ValueError(f"factor must be a positive finite scalar, got {factor!r}")
    try:
        value = float(factor)
    except (TypeError, ValueError):
        raise ValueError(f"factor must be a positive finite scalar, got {factor!r}") from None
    if not (np.isfinite(value) and value > 0.0):
        raise ValueError(f"factor must be a positive finite scalar, got {factor!r}")
    return value


def _apply(s: ArrayLike, kind: int, factor: Any) -> Any:
    value = _check_factor(factor)
    # Strings, booleans and complex values raise TypeError naming `s`
    # (NaN is allowed through: saturation of NaN is NaN, as numpy's).
    arr = as_float_array(s, "s", finite=False)
    # factor * s may overflow to +-inf for huge |s|; every kind saturates,
    # so the inf maps to the correct limit and the warning is noise.
    with np.errstate(over="ignore"):
        return saturate(arr, kind, value)


def atan(s: ArrayLike, factor: float = 1.0) -> Any:
    """Arc-tangent saturation ``arctan(factor * s)``, as chosen in Section 7.

    This is the paper's ``sat(.) = atan(.)`` exactly as printed: its range is
    ``(-pi/2, pi/2)``, not ``(-1, 1)``.

    Parameters
    ----------
    s : array_like
        Sliding variable of (21) or (25).
    factor : float, default 1.0
        Saturation factor ``> 0``; the zero-crossing slope. ``1.0`` gives
        the paper's ``atan(s)``.

    Returns
    -------
    ndarray or float
        ``arctan(factor * s)``, same shape as `s`.

    Raises
    ------
    ValueError
        If `factor` is not a positive finite scalar.
    """
    return _apply(s, KIND_ATAN, factor)


def tanh(s: ArrayLike, factor: float = 1.0) -> Any:
    """Hyperbolic-tangent saturation ``tanh(factor * s)`` for (21), (25).

    Parameters
    ----------
    s : array_like
        Sliding variable.
    factor : float, default 1.0
        Saturation factor ``> 0``; the zero-crossing slope.

    Returns
    -------
    ndarray or float
        Values in ``(-1, 1)``, same shape as `s`.

    Raises
    ------
    ValueError
        If `factor` is not a positive finite scalar.
    """
    return _apply(s, KIND_TANH, factor)


def sat(s: ArrayLike, factor: float = 1.0) -> Any:
    """Boundary-layer saturation ``clip(factor * s, -1, 1)`` for (21), (25).

    Continuous, piecewise linear; the boundary layer is ``|s| < 1 / factor``.

    Parameters
    ----------
    s : array_like
        Sliding variable.
    factor : float, default 1.0
        Saturation factor ``> 0``; the slope inside the boundary layer.

    Returns
    -------
    ndarray or float
        Values in ``[-1, 1]``, same shape as `s`.

    Raises
    ------
    ValueError
        If `factor` is not a positive finite scalar.
    """
    return _apply(s, KIND_SAT, factor)


def sigmoid(s: ArrayLike, factor: float = 1.0) -> Any:
    """Bipolar sigmoid ``2 / (1 + exp(-factor * s)) - 1`` for (21), (25).

    Evaluated as ``tanh(factor * s / 2)`` (the same function), which is
    free of overflow for any `s`. Its zero-crossing slope is ``factor / 2``.

    Parameters
    ----------
    s : array_like
        Sliding variable.
    factor : float, default 1.0
        Saturation factor ``> 0``.

    Returns
    -------
    ndarray or float
        Values in ``(-1, 1)``, same shape as `s`.

    Raises
    ------
    ValueError
        If `factor` is not a positive finite scalar.
    """
    return _apply(s, KIND_SIGMOID, factor)


def sign(s: ArrayLike, factor: float = 1.0) -> Any:
    """Discontinuous switching function ``sign(s)`` (classical SMC baseline).

    Parameters
    ----------
    s : array_like
        Sliding variable.
    factor : float, default 1.0
        Accepted (and validated) for a uniform signature; not used.

    Returns
    -------
    ndarray or float
        ``-1``, ``0`` or ``1``, same shape as `s`.

    Raises
    ------
    ValueError
        If `factor` is not a positive finite scalar.
    """
    return _apply(s, KIND_SIGN, factor)


_PUBLIC: dict[str, SaturationFunction] = {
    "atan": atan,
    "tanh": tanh,
    "sat": sat,
    "sigmoid": sigmoid,
    "sign": sign,
}


def get_saturation(name: str) -> SaturationFunction:
    """Validated saturation function by name.

    Parameters
    ----------
    name : str
        One of :data:`SATURATION_KINDS`.

    Returns
    -------
    callable
        ``f(s, factor=1.0)`` returning the saturated `s`.

    Raises
    ------
    ValueError
        If `name` is not a known saturation function.
    """
    return _PUBLIC[SATURATION_KINDS[saturation_code(name)]]
