r"""Radial-basis-function compensation of the sliding-mode controllers, (32)-(35).

Per joint ``i`` the network has a two-dimensional input ``E_i`` (32), the
tracking error and its rate (``[e_i, de_i]`` for the slow controller,
``[eta_i, deta_i]`` for the fast one), ``m`` Gaussian hidden nodes (33)

.. math::

    \phi_{ij} = \exp\left(-\frac{\|E_i - T_j\|^2}{2 U_i^2}\right),

an output (34) ``delta_hat_i = W_i^T phi_i`` and the adaptation law (35)
``dW_i/dt = gamma_i s_i phi_i`` driven by the sliding variable ``s_i``.

The weights ``W`` are *states* of the controller block that owns the network
(labels ``W_s[i,j]`` or ``W_f[i,j]``), stored row-major as a flat vector:
``W[i, j]`` is element ``i * m + j``.  Nothing here keeps hidden state, so the
functions are safe in python-control output functions, which may be evaluated
several times per step.

Two layers are provided:

* kernels :func:`rbf_activations`, :func:`rbf_output` and
  :func:`rbf_weight_rate` (all joints at once, plain loops), numba
  nopython-compatible and registered with
  ``numba.extending.register_jitable`` so compiled controller kernels inline
  them, yet callable as ordinary Python;
* :class:`RBFConfig`, the validated network description (centres ``T``,
  width ``U``, adaptation gain ``gamma``), with the paper's Section 7 values in
  :meth:`RBFConfig.paper_slow` and :meth:`RBFConfig.paper_fast`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

_F = TypeVar("_F", bound=Callable[..., Any])


def _plain(fn: _F) -> _F:
    return fn


_jitable: Callable[[_F], _F]
try:  # numba is a dependency, but the kernels must also run without it.
    from numba.extending import register_jitable

    _jitable = register_jitable
except ImportError:  # pragma: no cover - exercised only without numba
    _jitable = _plain

__all__ = [
    "PAPER_CENTRES",
    "RBFConfig",
    "rbf_activations",
    "rbf_output",
    "rbf_weight_rate",
    "weight_labels",
]

FloatArray = NDArray[np.float64]

#: Centre matrix ``T`` of Section 7, shape (2, 5): column ``j`` is the centre
#: ``T_j = [t_j, t_j]`` of node ``j`` in the ``(error, error rate)`` plane.
PAPER_CENTRES: FloatArray = np.array(
    [[-1.0, -0.5, 0.0, 0.5, 1.0], [-1.0, -0.5, 0.0, 0.5, 1.0]]
)
PAPER_CENTRES.setflags(write=False)


@_jitable
def rbf_activations(
    x1: FloatArray, x2: FloatArray, centres: FloatArray, width: FloatArray
) -> FloatArray:
    """Gaussian activations (33) of all joints.

    Numeric kernel: no validation, numba nopython compatible.

    Parameters
    ----------
    x1, x2 : ndarray, shape (n,)
        The two components of the network inputs (32): ``E_i = [x1_i, x2_i]``
        (``e, de`` for the slow network, ``eta, deta`` for the fast one).
    centres : ndarray, shape (2, m)
        Centre matrix ``T``; column ``j`` is the centre vector of node ``j``.
    width : ndarray, shape (n,)
        Base width ``U_i`` of each joint, positive.

    Returns
    -------
    ndarray, shape (n, m)
        ``phi[i, j] = exp(-||E_i - T_j||^2 / (2 U_i^2))``.
    """
    n = x1.shape[0]
    m = centres.shape[1]
    phi = np.empty((n, m))
    for i in range(n):
        scale = -0.5 / (width[i] * width[i])
        for j in range(m):
            d1 = x1[i] - centres[0, j]
            d2 = x2[i] - centres[1, j]
            phi[i, j] = math.exp(scale * (d1 * d1 + d2 * d2))
    return phi


@_jitable
def rbf_output(weights: FloatArray, phi: FloatArray) -> FloatArray:
    """Network output (34), ``delta_hat_i = W_i^T phi_i``, of all joints.

    Parameters
    ----------
    weights : ndarray, shape (n * m,)
        Weights, row-major: ``W[i, j]`` at index ``i * m + j``.
    phi : ndarray, shape (n, m)
        Activations from :func:`rbf_activations`.

    Returns
    -------
    ndarray, shape (n,)
        ``delta_hat``.
    """
    n, m = phi.shape
    out = np.zeros(n)
    for i in range(n):
        acc = 0.0
        for j in range(m):
            acc += weights[i * m + j] * phi[i, j]
        out[i] = acc
    return out


@_jitable
def rbf_weight_rate(s: FloatArray, phi: FloatArray, gain: FloatArray) -> FloatArray:
    """Adaptation law (35), ``dW_i/dt = gamma_i s_i phi_i``, of all joints.

    Parameters
    ----------
    s : ndarray, shape (n,)
        Sliding variable of the subsystem, (19) or (23).
    phi : ndarray, shape (n, m)
        Activations from :func:`rbf_activations`.
    gain : ndarray, shape (n,)
        Adaptation gains ``gamma_i``.

    Returns
    -------
    ndarray, shape (n * m,)
        ``dW/dt`` in the row-major layout of the weight states.
    """
    n, m = phi.shape
    out = np.empty(n * m)
    for i in range(n):
        g = gain[i] * s[i]
        for j in range(m):
            out[i * m + j] = g * phi[i, j]
    return out


def weight_labels(base: str, n: int, m: int) -> list[str]:
    """State labels ``base[i,j]`` of an ``n`` x ``m`` weight matrix, row-major.

    Parameters
    ----------
    base : str
        Label stem, ``"W_s"`` or ``"W_f"``.
    n, m : int
        Joints and hidden nodes.

    Returns
    -------
    list of str
        ``["base[0,0]", "base[0,1]", ..., "base[n-1,m-1]"]``.
    """
    return [f"{base}[{i},{j}]" for i in range(n) for j in range(m)]


def _positive(value: ArrayLike, name: str) -> FloatArray:
    """`value` as a read-only float array (scalar or 1-D), positive and finite."""
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive finite scalar or 1-D array") from None
    if arr.ndim > 1 or arr.size == 0:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ValueError(f"{name} must be positive and finite, got {arr}")
    arr.setflags(write=False)
    return arr


def _broadcast(arr: FloatArray, n: int, name: str) -> FloatArray:
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have length {n}, got shape {arr.shape}")
    return arr.copy()


@dataclass(frozen=True, eq=False)
class RBFConfig:
    """An RBF network of Section 4: centres ``T``, width ``U``, gain ``gamma``.

    Parameters
    ----------
    centres : array_like, shape (2, m)
        Centre matrix ``T`` of (33); column ``j`` is the centre of node ``j``
        in the plane of the network input ``E_i`` (32).  The same centres
        serve every joint.
    width : float or array_like, shape (n,)
        Base width ``U_i`` of (33), positive; a scalar for all joints.
    gain : float or array_like, shape (n,)
        Adaptation gain ``gamma_i`` of (35), positive; a scalar for all joints.

    Raises
    ------
    ValueError
        If ``centres`` is not a finite (2, m) array with ``m >= 1``, or
        ``width`` or ``gain`` is not positive and finite (scalar or 1-D).

    Notes
    -----
    The arrays are stored read-only.  Equality compares values.  The paper
    starts the weights at an unspecified value; fjctl starts them at zero
    (no compensation before any adaptation), overridable through ``x0``.
    """

    # Annotated with what the constructor accepts; __post_init__ stores
    # read-only float arrays.
    centres: ArrayLike
    width: ArrayLike
    gain: ArrayLike

    def __post_init__(self) -> None:
        try:
            centres = np.array(self.centres, dtype=float)
        except (TypeError, ValueError):
            raise ValueError("centres must be a finite (2, m) array") from None
        if centres.ndim != 2 or centres.shape[0] != 2 or centres.shape[1] < 1:
            raise ValueError(f"centres must have shape (2, m) with m >= 1, got {centres.shape}")
        if not np.all(np.isfinite(centres)):
            raise ValueError("centres must be finite")
        centres.setflags(write=False)
        # frozen dataclass: normalise the fields once, here.
        object.__setattr__(self, "centres", centres)
        object.__setattr__(self, "width", _positive(self.width, "width"))
        object.__setattr__(self, "gain", _positive(self.gain, "gain"))

    @classmethod
    def paper_slow(cls) -> RBFConfig:
        """Section 7's slow-subsystem network: ``T`` of :data:`PAPER_CENTRES`, ``U = 3``,
        ``gamma_s = 2000``.

        Returns
        -------
        RBFConfig
        """
        return cls(PAPER_CENTRES, 3.0, 2000.0)

    @classmethod
    def paper_fast(cls) -> RBFConfig:
        """Section 7's fast-subsystem network: ``T`` of :data:`PAPER_CENTRES`, ``U = 3``,
        ``gamma_f = 1``.

        Returns
        -------
        RBFConfig
        """
        return cls(PAPER_CENTRES, 3.0, 1.0)

    @property
    def nodes(self) -> int:
        """Number ``m`` of hidden nodes."""
        return int(np.shape(self.centres)[1])

    def width_vector(self, n: int) -> FloatArray:
        """Widths ``U_i`` broadcast to ``n`` joints.

        Parameters
        ----------
        n : int
            Number of joints.

        Returns
        -------
        ndarray, shape (n,)

        Raises
        ------
        ValueError
            If a per-joint ``width`` does not have length ``n``.
        """
        return _broadcast(np.asarray(self.width), n, "width")

    def gain_vector(self, n: int) -> FloatArray:
        """Gains ``gamma_i`` broadcast to ``n`` joints.

        Parameters
        ----------
        n : int
            Number of joints.

        Returns
        -------
        ndarray, shape (n,)

        Raises
        ------
        ValueError
            If a per-joint ``gain`` does not have length ``n``.
        """
        return _broadcast(np.asarray(self.gain), n, "gain")

    def activations(self, E: ArrayLike) -> FloatArray:
        """Activations (33) for network inputs ``E`` (32) of all joints.

        Parameters
        ----------
        E : array_like, shape (n, 2)
            Row ``i`` is ``E_i``: ``[e_i, de_i]`` or ``[eta_i, deta_i]``.

        Returns
        -------
        ndarray, shape (n, m)

        Raises
        ------
        ValueError
            If ``E`` is not a finite (n, 2) array.
        """
        arr = np.asarray(E, dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 2 or not np.all(np.isfinite(arr)):
            raise ValueError(f"E must be a finite (n, 2) array, got shape {arr.shape}")
        width = self.width_vector(arr.shape[0])
        centres = np.asarray(self.centres)
        return rbf_activations(arr[:, 0].copy(), arr[:, 1].copy(), centres, width)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RBFConfig):
            return NotImplemented
        return all(
            np.array_equal(getattr(self, f), getattr(other, f))
            for f in ("centres", "width", "gain")
        )

    def __hash__(self) -> int:
        arrays = (np.asarray(self.centres), np.asarray(self.width), np.asarray(self.gain))
        return hash(tuple((a.shape, a.tobytes()) for a in arrays))
