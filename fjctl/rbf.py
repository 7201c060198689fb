r"""Radial-basis-function compensation of the sliding-mode controllers, (32)-(35).

Per joint ``i`` the network has a two-dimensional input ``E_i`` (32), the
tracking error and its rate (``[e_i, de_i]`` for the slow controller,
``[eta_i, deta_i]`` for the fast one), ``m`` Gaussian hidden nodes (33)

.. math::

    \phi_{ij} = \exp\left(-\frac{\|E_i - T_j\|^2}{2 U_i^2}\right),

an output (34) ``delta_hat_i = W_i^T phi_i`` and the adaptation law (35)
``dW_i/dt = gamma_i s_i phi_i`` driven by the sliding variable ``s_i``.

Robust adaptation (beyond the paper)
------------------------------------
(35) is a pure integrator of ``gamma_i s_i phi_i``: nothing pulls the weights
back.  The Lyapunov argument (48)-(50) shows only that ``V_1`` does not grow
when ``s`` is driven by the modelled uncertainty alone; with measurement
noise, unmodelled dynamics or a disturbance outside the span of the
network, ``s`` keeps a small residual whose correlation with ``phi`` does not
average to zero, and without persistent excitation nothing identifies the
weights, so they drift (Ioannou & Sun, *Robust Adaptive Control*, 1996,
Ch. 8).  :class:`RobustAdaptation` adds the three classical remedies, all
off by default (the paper's law then holds bit for bit), per joint ``i``:

* sigma-modification (leakage; Ioannou & Kokotovic 1983, Ioannou & Sun
  Ch. 8): ``dW_i = gamma_i s_i phi_i - sigma_i W_i``;
* e-modification: ``dW_i = gamma_i s_i phi_i
  - sigma_e_i |s_i| W_i``, a leakage that fades as the sliding variable
  does, so the ideal weights are not biased towards zero at perfect
  tracking (Narendra & Annaswamy, IEEE TAC 32(2), 1987);
* projection onto the ball ``||W_i|| <= W_max_i`` (parameter projection,
  Ioannou & Sun Ch. 8), applied to the (possibly leaky) law ``rho_i``: the
  *discontinuous* projection, which removes the outward radial component
  ``(W_i^T rho_i / ||W_i||^2) W_i`` when ``||W_i|| >= W_max_i`` and
  ``W_i^T rho_i > 0``, and leaves ``rho_i`` unchanged otherwise.  In
  continuous time the ball is then invariant; a numerical integrator can
  step at most one step's radial increment beyond it, and the removal of
  the outward component keeps it there.

Each bound is per joint (row ``W_i``), matching the per-joint terms
``W~_i^T W~_i / (2 gamma_i)`` of (48): projecting each row in the Euclidean
norm keeps ``W~_i^T (Proj(rho_i) - rho_i) <= 0`` whenever the ideal row lies
in its ball, so (50) becomes an inequality instead of being lost.

The weights ``W`` are *states* of the controller block that owns the network
(labels ``W_s[i,j]`` or ``W_f[i,j]``), stored row-major as a flat vector:
``W[i, j]`` is element ``i * m + j``.  Nothing here keeps hidden state, so the
functions are safe in python-control output functions, which may be evaluated
several times per step.

Two layers are provided:

* kernels :func:`rbf_activations`, :func:`rbf_output` and
  :func:`rbf_weight_rate` (all joints at once, plain loops), the
  interpreted twins of the C laws' networks;
* :class:`RBFConfig`, the validated network description (centres ``T``,
  width ``U``, adaptation gain ``gamma``), with the paper's Section 7 values in
  :meth:`RBFConfig.paper_slow` and :meth:`RBFConfig.paper_fast`;
* :func:`rbf_leakage`, :func:`rbf_projection` (kernels) and
  :class:`RobustAdaptation` (their validated options), the robust
  modifications above.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "PAPER_CENTRES",
    "RBFConfig",
    "RobustAdaptation",
    "rbf_activations",
    "rbf_leakage",
    "rbf_output",
    "rbf_projection",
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
def rbf_activations(
    x1: FloatArray, x2: FloatArray, centres: FloatArray, width: FloatArray
) -> FloatArray:
    """Gaussian activations (33) of all joints.

    Numeric kernel: no validation.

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
def rbf_leakage(
    rate: FloatArray, weights: FloatArray, s: FloatArray, sigma: FloatArray, sigma_e: FloatArray
) -> FloatArray:
    """Sigma- and e-modification of an adaptation law, in place (beyond the paper).

    ``rate_i <- rate_i - (sigma_i + sigma_e_i |s_i|) W_i`` for every joint
    ``i`` with a non-zero leakage; joints whose leakage is zero are not
    touched, so with ``sigma = sigma_e = 0`` the law (35) is returned bit for
    bit.

    Numeric kernel: no validation.

    Parameters
    ----------
    rate : ndarray, shape (n * m,)
        ``dW/dt`` of (35) from :func:`rbf_weight_rate`; overwritten.
    weights : ndarray, shape (n * m,)
        Current weights ``W`` (row-major).
    s : ndarray, shape (n,)
        Sliding variable of the subsystem, (19) or (23).
    sigma : ndarray, shape (n,) or (0,)
        Leakage rates of the sigma-modification (1/s); empty: none.
    sigma_e : ndarray, shape (n,) or (0,)
        Gains of the e-modification (per unit of ``|s_i|``, 1/s); empty: none.

    Returns
    -------
    ndarray, shape (n * m,)
        ``rate``, modified.
    """
    n = sigma.shape[0]
    if n == 0 or rate.shape[0] == 0:
        return rate
    m = rate.shape[0] // n
    for i in range(n):
        leak = sigma[i] + sigma_e[i] * abs(s[i])
        if leak != 0.0:
            for j in range(m):
                rate[i * m + j] -= leak * weights[i * m + j]
    return rate
def rbf_projection(rate: FloatArray, weights: FloatArray, bound: FloatArray) -> FloatArray:
    """Projection of an adaptation law onto ``||W_i|| <= W_max_i``, in place (beyond the paper).

    The discontinuous parameter projection (Ioannou & Sun, Ch. 8) per joint:
    where ``||W_i|| >= W_max_i`` and the law points outward
    (``W_i^T rate_i > 0``), the radial component is removed,
    ``rate_i <- rate_i - (W_i^T rate_i / ||W_i||^2) W_i``; elsewhere the law
    is left as it is.

    Numeric kernel: no validation.

    Parameters
    ----------
    rate : ndarray, shape (n * m,)
        Adaptation law (35), possibly with :func:`rbf_leakage`; overwritten.
    weights : ndarray, shape (n * m,)
        Current weights ``W`` (row-major).
    bound : ndarray, shape (n,) or (0,)
        Positive bounds ``W_max_i`` on the row norms; empty: no projection.

    Returns
    -------
    ndarray, shape (n * m,)
        ``rate``, projected.
    """
    n = bound.shape[0]
    if n == 0 or rate.shape[0] == 0:
        return rate
    m = rate.shape[0] // n
    for i in range(n):
        norm2 = 0.0
        radial = 0.0
        for j in range(m):
            w = weights[i * m + j]
            norm2 += w * w
            radial += w * rate[i * m + j]
        # bound > 0, so norm2 > 0 here: no division by zero.
        if norm2 >= bound[i] * bound[i] and radial > 0.0:
            c = radial / norm2
            for j in range(m):
                rate[i * m + j] -= c * weights[i * m + j]
    return rate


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


def _positive(value: ArrayLike, name: str, *, allow_zero: bool = False) -> FloatArray:
    """`value` as a read-only float array (scalar or 1-D), positive (or >= 0) and finite."""
    sign = "non-negative" if allow_zero else "positive"
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a {sign} finite scalar or 1-D array") from None
    if arr.ndim > 1 or arr.size == 0:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0 if allow_zero else arr <= 0):
        raise ValueError(f"{name} must be {sign} and finite, got {arr}")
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


@dataclass(frozen=True, eq=False)
class RobustAdaptation:
    """Robust modifications of the adaptation law (35), beyond the paper.

    With every option at its default the law is the paper's (35) exactly;
    see the module notes for the theory and :func:`rbf_leakage`,
    :func:`rbf_projection` for the arithmetic.  Per joint ``i``, with
    ``rho_i = gamma_i s_i phi_i - (sigma_i + sigma_e_i |s_i|) W_i``, the
    weights follow ``dW_i/dt = rho_i``, projected onto ``||W_i|| <= W_max_i``
    if a bound is given.

    Parameters
    ----------
    sigma : float or array_like, shape (n,)
        Sigma-modification leakage rate (1/s), non-negative; default 0 (off).
        ``1 / sigma`` is the time over which unexcited weights are forgotten.
    sigma_e : float or array_like, shape (n,)
        e-modification gain (1/s per unit of ``|s_i|``), non-negative;
        default 0 (off).
    weight_bound : float or array_like, shape (n,), optional
        Bound ``W_max_i`` (positive) on the norm of each joint's weight row;
        None (default): no projection.  Choose it above the norm of the
        weights the law is expected to need, since the projection only
        guarantees boundedness if the ideal weights lie inside the ball.

    Raises
    ------
    ValueError
        If ``sigma`` or ``sigma_e`` is negative or not finite, or
        ``weight_bound`` is not positive and finite (each error names the
        option).

    Notes
    -----
    In a controller block the options become parameters
    (``<name>.sigma_s``, ``.sigma_e_s``, ``.W_max_s`` and the ``_f``
    counterparts of the fast network), so ``params=`` overrides change them
    without rebuilding; whether a bound exists at all is structural (the
    block has a ``W_max`` parameter only when built with one).

    Examples
    --------
    >>> from fjctl.rbf import RobustAdaptation
    >>> RobustAdaptation(sigma_e=0.05).active
    True
    >>> RobustAdaptation().active
    False
    """

    sigma: ArrayLike = 0.0
    sigma_e: ArrayLike = 0.0
    weight_bound: ArrayLike | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "sigma", _positive(self.sigma, "sigma", allow_zero=True))
        object.__setattr__(self, "sigma_e", _positive(self.sigma_e, "sigma_e", allow_zero=True))
        if self.weight_bound is not None:
            object.__setattr__(
                self, "weight_bound", _positive(self.weight_bound, "weight_bound")
            )

    @property
    def bounded(self) -> bool:
        """Whether the weights are projected onto a bound."""
        return self.weight_bound is not None

    @property
    def active(self) -> bool:
        """Whether the law differs from the paper's (35) at all."""
        return bool(
            self.bounded or np.any(np.asarray(self.sigma) > 0)
            or np.any(np.asarray(self.sigma_e) > 0)
        )

    def vectors(self, n: int) -> dict[str, FloatArray]:
        """The options broadcast to ``n`` joints.

        Parameters
        ----------
        n : int
            Number of joints.

        Returns
        -------
        dict
            ``"sigma"``, ``"sigma_e"`` and, with a bound, ``"W_max"``, each of
            shape (n,).

        Raises
        ------
        ValueError
            If a per-joint option does not have length ``n``.
        """
        out = {
            "sigma": _broadcast(np.asarray(self.sigma), n, "sigma"),
            "sigma_e": _broadcast(np.asarray(self.sigma_e), n, "sigma_e"),
        }
        if self.weight_bound is not None:
            out["W_max"] = _broadcast(np.asarray(self.weight_bound), n, "weight_bound")
        return out

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, RobustAdaptation):
            return NotImplemented
        if self.bounded != other.bounded:
            return False
        pairs: list[tuple[Any, Any]] = [(self.sigma, other.sigma), (self.sigma_e, other.sigma_e)]
        if self.bounded:
            pairs.append((self.weight_bound, other.weight_bound))
        return all(np.array_equal(np.asarray(a), np.asarray(b)) for a, b in pairs)

    def __hash__(self) -> int:
        arrays = [np.asarray(self.sigma), np.asarray(self.sigma_e)]
        if self.weight_bound is not None:
            arrays.append(np.asarray(self.weight_bound))
        return hash(tuple((a.shape, a.tobytes()) for a in arrays))
