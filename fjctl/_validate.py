"""Input validation shared by the public API (clear errors, no NaN leaks).

Every public factory converts its numeric arguments with these helpers, so
that bad input fails at the call that received it, with an exception naming
the argument and what was expected:

* :class:`TypeError` for values of the wrong kind: strings, ``None``,
  booleans, complex numbers, arbitrary objects;
* :class:`ValueError` for numbers of the wrong shape, sign or finiteness.

Booleans are rejected where numbers are expected, although Python treats
``True`` as ``1``: ``gain=True`` is almost always a mistake, and silently
reading it as a gain of one hides it.
"""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np

__all__ = [
    "as_float",
    "as_float_array",
    "as_int",
    "as_name",
    "as_period",
    "as_positive_vector",
    "as_seed",
    "as_timebase",
    "as_vector",
    "as_window",
    "as_window_pair",
    "check_bool",
]

#: Sequences longer than this are not scanned element by element for
#: booleans (numpy has already converted them; this only bounds the cost).
_SCAN_LIMIT = 10_000


def _describe(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _scan_kinds(value: Any, name: str, budget: list[int]) -> None:
    """TypeError for a bool, string, None or complex anywhere in nested lists/tuples."""
    if budget[0] <= 0:
        return
    budget[0] -= 1
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a real number or an array of them, got a boolean")
    if isinstance(value, (str, bytes)):
        raise TypeError(
            f"{name} must be a real number or an array of them, got the string {_describe(value)}"
        )
    if value is None:
        raise TypeError(f"{name} must be a real number or an array of them, got None")
    if isinstance(value, (complex, np.complexfloating)):
        raise TypeError(f"{name} must be real, got the complex number {value!r}")
    if isinstance(value, (list, tuple)):
        for item in value:
            _scan_kinds(item, name, budget)


def as_float_array(
    value: Any,
    name: str,
    *,
    shape: tuple[int, ...] | None = None,
    ndim: int | None = None,
    positive: bool = False,
    nonnegative: bool = False,
    finite: bool = True,
    allow_empty: bool = True,
) -> np.ndarray:
    """``value`` as a new float64 array, checked; errors name ``name``.

    Parameters
    ----------
    value : array_like
        A real number or a (nested) sequence or array of them.
    name : str
        The argument's name, used in error messages.
    shape : tuple of int, optional
        Required shape.
    ndim : int, optional
        Required number of dimensions (when ``shape`` is not given).
    positive, nonnegative : bool
        Require every entry ``> 0`` (or ``>= 0``).
    finite : bool
        Require every entry finite (no NaN or inf).
    allow_empty : bool
        Whether an array with no entries is acceptable.

    Returns
    -------
    ndarray
        A float64 copy of ``value``.

    Raises
    ------
    TypeError
        For strings, ``None``, booleans, complex numbers or objects that are
        not real numbers.
    ValueError
        For a ragged sequence, a wrong shape, an empty array (unless
        allowed), or entries that are not finite or of the wrong sign.
    """
    _scan_kinds(value, name, [_SCAN_LIMIT])
    if isinstance(value, np.ndarray):
        kind = value.dtype.kind
        if kind == "b":
            raise TypeError(f"{name} must be real numbers, got a boolean array")
        if kind == "c":
            raise TypeError(f"{name} must be real, got a complex array")
        if kind in "USV":
            raise TypeError(f"{name} must be real numbers, got an array of dtype {value.dtype}")
        if kind == "O":
            # numpy turns None into NaN in an object array: scan the entries.
            _scan_kinds(value.ravel().tolist(), name, [_SCAN_LIMIT])
    try:
        arr = np.array(value, dtype=float)
    except ValueError as exc:
        # numpy's ValueError here is a ragged nesting ("inhomogeneous shape")
        # or an element that converts to no float.
        raise ValueError(
            f"{name} must be a real number or a rectangular array of them, got "
            f"{_describe(value)}"
        ) from exc
    except TypeError as exc:
        raise TypeError(
            f"{name} must be a real number or an array of them, got {type(value).__name__} "
            f"{_describe(value)}"
        ) from exc
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got shape {arr.shape}")
    if shape is None and ndim is not None and arr.ndim != ndim:
        raise ValueError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    if not allow_empty and arr.size == 0:
        raise ValueError(f"{name} must not be empty")
    if finite and not np.all(np.isfinite(arr)):
        sign = "positive and " if positive else "non-negative and " if nonnegative else ""
        raise ValueError(f"{name} must be {sign}finite, got {arr}")
    if positive and np.any(~(arr > 0)):
        raise ValueError(f"{name} must be positive, got {arr}")
    if nonnegative and np.any(~(arr >= 0)):
        raise ValueError(f"{name} must be non-negative, got {arr}")
    return arr


def as_float(
    value: Any,
    name: str,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    finite: bool = True,
) -> float:
    """A real scalar as ``float``; TypeError/ValueError naming ``name`` otherwise.

    Parameters
    ----------
    value : float
        A real number (a 0-d or one-element array is not accepted: a scalar
        argument given an array is usually a mix-up of arguments).
    name : str
        The argument's name.
    positive, nonnegative, finite : bool
        As in :func:`as_float_array`.

    Returns
    -------
    float
    """
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if not isinstance(value, numbers.Real) or isinstance(value, (bool, np.bool_)):
        if isinstance(value, (complex, np.complexfloating)):
            raise TypeError(f"{name} must be real, got the complex number {value!r}")
        raise TypeError(f"{name} must be a real number, got {type(value).__name__} "
                        f"{_describe(value)}")
    return float(
        as_float_array(value, name, shape=(), positive=positive, nonnegative=nonnegative,
                       finite=finite)
    )


def as_int(value: Any, name: str, *, minimum: int | None = None) -> int:
    """An integer (not a bool, not a float), optionally ``>= minimum``.

    Parameters
    ----------
    value : int
        Python or numpy integer.
    name : str
        The argument's name.
    minimum : int, optional
        Smallest allowed value.

    Returns
    -------
    int
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} "
                        f"{_describe(value)}")
    out = int(value)
    if minimum is not None and out < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {out}")
    return out


def as_seed(value: Any, name: str = "seed") -> int:
    """A seed for :func:`numpy.random.default_rng`: a non-negative integer."""
    return as_int(value, name, minimum=0)


def as_name(value: Any, name: str) -> str:
    """A non-empty string without dots (block and signal names).

    Dots are reserved: parameter keys are ``"<block>.<key>"`` and signals
    ``"<block>.<signal>"``.
    """
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a string, got {type(value).__name__} {_describe(value)}")
    if not value or "." in value or value != value.strip():
        raise ValueError(f"{name} must be a non-empty string without dots or surrounding "
                         f"spaces, got {value!r}")
    return value


def check_bool(value: Any, name: str) -> bool:
    """``value`` if it is a bool (Python or numpy), else TypeError naming ``name``."""
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {type(value).__name__} "
                        f"{_describe(value)}")
    return bool(value)


def as_vector(value: Any, n: int, name: str, *, finite: bool = True) -> np.ndarray:
    """``value`` as a float array of shape ``(n,)``, or TypeError/ValueError naming ``name``."""
    return as_float_array(value, name, shape=(n,), finite=finite)


def as_positive_vector(value: Any, n: int, name: str) -> np.ndarray:
    """A scalar or length-``n`` array of positive finite floats, as shape ``(n,)``."""
    arr = as_float_array(value, name, finite=False)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have length {n}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(~(arr > 0)):
        raise ValueError(f"{name} must be positive and finite, got {arr}")
    return arr


#: The smallest sampling period accepted (s): the smallest normal float64,
#: whose inverse (the sampling rate) is still finite.
_MIN_PERIOD = float(np.finfo(float).tiny)


def as_period(value: Any, name: str = "Ts") -> float:
    """A sampling period (s): a real number ``> 0``, finite, with a finite inverse.

    The one check of every argument that *is* a period (a digital
    controller's, a sampled plant's, a study's or the reproduction's
    ``Ts``); a python-control *timebase*, where ``0`` means continuous
    time, is :func:`as_timebase`.

    Parameters
    ----------
    value : float
        The period.
    name : str
        The argument's name, used in error messages.

    Returns
    -------
    float

    Raises
    ------
    TypeError
        For a value that is not a real number (a string, ``None``, a bool,
        a complex number, an array).
    ValueError
        For ``value <= 0``, NaN, inf, or a period so small that its rate
        ``1 / value`` overflows.

    Examples
    --------
    >>> as_period(1e-4, "Ts")
    0.0001
    >>> as_period(0.0, "Ts")
    Traceback (most recent call last):
    ...
    ValueError: Ts must be a positive, finite sampling period in seconds, got 0.0
    """
    period = as_float(value, name, finite=False)
    if not (np.isfinite(period) and period >= _MIN_PERIOD):
        raise ValueError(f"{name} must be a positive, finite sampling period in seconds, "
                         f"got {_describe(value)}")
    return period


def as_window(start: Any, stop: Any, names: tuple[str, str] = ("t_on", "t_off"), *,
              what: str = "the window") -> tuple[float, float]:
    """A time window ``[start, stop)`` (s): two finite numbers with ``start < stop``.

    Parameters
    ----------
    start, stop : float
        Its ends.
    names : (str, str)
        The arguments' names, used in error messages.
    what : str
        What the window is ("the disturbance window", ...), used in error
        messages.

    Returns
    -------
    (float, float)

    Raises
    ------
    TypeError
        For an end that is not a real number.
    ValueError
        For a non-finite end, or a reversed (``start > stop``) or empty
        (``start == stop``) window.

    Examples
    --------
    >>> as_window(5.5, 6.5)
    (5.5, 6.5)
    >>> as_window(6.5, 5.5)
    Traceback (most recent call last):
    ...
    ValueError: the window: need t_on < t_off, got t_on = 6.5 and t_off = 5.5 (a reversed window)
    """
    a, b = as_float(start, names[0]), as_float(stop, names[1])
    if not a < b:
        kind = "an empty window" if a == b else "a reversed window"
        raise ValueError(f"{what}: need {names[0]} < {names[1]}, got {names[0]} = {a!r} and "
                         f"{names[1]} = {b!r} ({kind})")
    return a, b


def as_window_pair(value: Any, name: str, *, ends: tuple[str, str] = ("t_on", "t_off"),
                   what: str | None = None) -> tuple[float, float]:
    """A window given as one pair ``(start, stop)``: :func:`as_window` of its two entries.

    Parameters
    ----------
    value : sequence of two floats
        The window.
    name : str
        The argument's name, used in error messages.
    ends : (str, str)
        Names of its ends in error messages.
    what : str, optional
        As in :func:`as_window` (default: ``name``).

    Returns
    -------
    (float, float)
    """
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__"):
        raise TypeError(f"{name} must be a pair ({ends[0]}, {ends[1]}) of times in seconds, "
                        f"got {type(value).__name__} {_describe(value)}")
    if len(value) != 2:
        raise ValueError(f"{name} must be a pair ({ends[0]}, {ends[1]}) of times in seconds, "
                         f"got {len(value)} entries: {_describe(value)}")
    start = as_float(value[0], f"{name}[0] ({ends[0]})")
    stop = as_float(value[1], f"{name}[1] ({ends[1]})")
    return as_window(start, stop, ends, what=name if what is None else what)


def as_timebase(value: Any, name: str = "dt", *, unspecified: bool = False) -> Any:
    """A python-control timebase: ``0`` (continuous) or a sampling period ``> 0`` (s).

    ``0`` is python-control's mark of continuous time (the default of every
    fjctl block factory), not a period of zero; a positive value is checked
    as :func:`as_period` checks a period.

    Parameters
    ----------
    value : float
        The timebase.
    name : str
        Argument name used in error messages.
    unspecified : bool
        Also accept python-control's ``True`` (discrete, period unspecified)
        and ``None`` (either), for static blocks.

    Returns
    -------
    float, True or None
        ``value`` as a float (or the accepted ``True`` / ``None``).

    Raises
    ------
    ValueError
        For a negative, non-finite or non-numeric value, or a positive one
        whose rate ``1 / value`` overflows.
    """
    if unspecified and (value is None or value is True):
        return value
    accepted = "0, a positive sampling period, True or None" if unspecified else \
        "0 (continuous time) or a positive sampling period in seconds"
    if isinstance(value, (bool, np.bool_)) or not isinstance(
        value, (int, float, np.integer, np.floating)
    ) or not np.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be {accepted}, got {value!r}")
    if value == 0:
        return 0.0
    try:
        return as_period(value, name)
    except ValueError:
        raise ValueError(f"{name} must be {accepted} (one with a finite inverse), "
                         f"got {value!r}") from None
