r"""The paper's controller gains and its stability conditions (51), (57)-(59).

:class:`PaperGains` collects every number of the proposed controller, with
the values of Section 7 as defaults (:data:`PAPER_GAINS`); diagonal gains are
scalars (the same value on every joint) or length-``n`` arrays.

The stability conditions of Section 6 are functions of the diagonal gain
matrices, written with ``lambda_min`` (smallest eigenvalue) and ``sigma_max``
(largest singular value):

* (51), Theorem 2 (fast subsystem): ``D1 > 0``, i.e.
  ``2 lmin(B_f) lmin(A_f) - sigma_max(A_f)^2 / 4 > 0``;
* (57)-(59), Theorem 3 (whole system): ``D2, D3, D4 > 0``, i.e.
  ``lmin(B_s) lmin(B_f) lmin(A_f)^2 - sigma_max(M^-1)^2 > 0``,
  ``lmin(B_f)^2 - sigma_max(A_f)^2 / 4 > 0`` and
  ``3/4 lmin(B_f) lmin(A_f)^3 - sigma_max(B_f)^2 sigma_max(A_f)^2 > 0``.

Each ``condition_*`` function returns the left-hand side (the *margin*): the
condition holds when it is positive.  Each condition is the determinant of
the corresponding 2 x 2 matrix ``D1``-``D4``, whose diagonal is positive for
positive gains, so a positive margin is exactly positive definiteness.
(57) needs a bound on ``sigma_max(M(q)^-1)`` over the workspace;
:func:`inverse_mass_bound` takes the largest value over sampled
configurations.  :func:`stability_conditions` evaluates all four.

Notes
-----
The conditions involve ``A_f``, ``B_f``, ``B_s`` and ``M`` only; ``A_s``,
``eps_s``, the fast law's ``eps'``, ``K_p``, ``K_d`` and the RBF settings do not
enter them.  ``B_f`` does not appear in the fast control law (27) either: the
paper folds it into ``K_p`` and ``K_d`` (see :func:`printed_fast_gains`) and
then chooses ``K_p`` and ``K_d`` as constants (Remark 5).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_float, as_float_array, as_int, as_seed
from .rbf import PAPER_CENTRES, RBFConfig
from .robot import FlexibleJointRobot
from .saturation import saturation_code

__all__ = [
    "PAPER_GAINS",
    "PaperGains",
    "StabilityReport",
    "condition_51",
    "condition_57",
    "condition_58",
    "condition_59",
    "gain_names",
    "inverse_mass_bound",
    "printed_fast_gains",
    "stability_conditions",
]

FloatArray = NDArray[np.float64]

#: Numeric gains of :class:`PaperGains` (scalars or per-joint diagonals).
DIAGONAL_GAINS: tuple[str, ...] = (
    "A_s", "B_s", "eps_s", "A_f", "B_f", "K_p", "K_d", "eps_prime", "gamma_s", "gamma_f", "U",
    "saturation_factor",
)


def _positive(value: ArrayLike, name: str) -> FloatArray:
    """`value` as a read-only float array (scalar or 1-D), positive and finite.

    Strings, booleans and other non-numbers raise TypeError naming `name`.
    """
    arr = as_float_array(value, name, finite=False)
    if arr.ndim > 1 or arr.size == 0:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)) or np.any(~(arr > 0)):
        raise ValueError(f"{name} must be positive and finite, got {arr}")
    arr.setflags(write=False)
    return arr


def _paper_centres() -> FloatArray:
    return PAPER_CENTRES


@dataclass(frozen=True, eq=False)
class PaperGains:
    """Gains of the proposed controller (8), (36), (37), Section 7 defaults.

    Parameters
    ----------
    A_s, B_s, eps_s : float or array_like, shape (n,)
        Slow sliding surface (19) and reaching law (21): ``diag(7)``,
        ``diag(10)``, ``diag(10)``.
    A_f, B_f : float or array_like, shape (n,)
        Fast sliding surface (23) and reaching law (25): ``diag(400)``,
        ``diag(250)``.  ``B_f`` enters the stability conditions only.
    K_p, K_d, eps_prime : float or array_like, shape (n,)
        Fast control law (27): ``diag(1)``, ``diag(0.065)``, ``diag(1e-4)``.
    gamma_s, gamma_f : float or array_like, shape (n,)
        RBF adaptation gains (35): ``2000`` (slow), ``1`` (fast).
    centres : array_like, shape (2, m)
        RBF centre matrix ``T`` of (33), shared by both networks; default
        :data:`fjctl.rbf.PAPER_CENTRES`.
    U : float or array_like, shape (n,)
        RBF width of (33): ``3``.
    saturation : str
        Saturation function of (21) and (25), one of
        :data:`fjctl.saturation.SATURATION_KINDS`; ``"atan"``.
    saturation_factor : float or array_like, shape (n,)
        Saturation factor; ``1`` (the paper's plain ``atan(s)``).

    Raises
    ------
    ValueError
        If a gain is not positive and finite (the message names it), the
        centres are not a finite (2, m) array, or the saturation name is
        unknown (the message lists the valid names).

    Notes
    -----
    Values are stored as read-only float arrays (0-d for scalars).  Build
    variants with :meth:`replace`, e.g. ``PAPER_GAINS.replace(eps_s=40.0)``
    for the paper's high-gain "SMC" comparison.
    """

    # Annotated with what the constructor accepts; __post_init__ stores
    # read-only float arrays.
    A_s: ArrayLike = 7.0
    B_s: ArrayLike = 10.0
    eps_s: ArrayLike = 10.0
    A_f: ArrayLike = 400.0
    B_f: ArrayLike = 250.0
    K_p: ArrayLike = 1.0
    K_d: ArrayLike = 0.065
    eps_prime: ArrayLike = 1.0e-4
    gamma_s: ArrayLike = 2000.0
    gamma_f: ArrayLike = 1.0
    centres: ArrayLike = field(default_factory=_paper_centres)
    U: ArrayLike = 3.0
    saturation: str = "atan"
    saturation_factor: ArrayLike = 1.0

    def __post_init__(self) -> None:
        for name in DIAGONAL_GAINS:
            object.__setattr__(self, name, _positive(getattr(self, name), name))
        saturation_code(self.saturation)
        # RBFConfig validates the centres; keep its read-only copy.
        object.__setattr__(self, "centres", RBFConfig(self.centres, 1.0, 1.0).centres)

    def diagonal(self, name: str, n: int) -> FloatArray:
        """The diagonal of gain ``name`` for ``n`` joints.

        Parameters
        ----------
        name : str
            A numeric gain, e.g. ``"eps_s"``.
        n : int
            Number of joints.

        Returns
        -------
        ndarray, shape (n,)

        Raises
        ------
        ValueError
            If ``name`` is not a numeric gain or a per-joint gain does not have
            length ``n``.
        """
        if not isinstance(name, str) or name not in DIAGONAL_GAINS:
            raise ValueError(f"unknown gain {name!r}; gains are {', '.join(DIAGONAL_GAINS)}")
        n = as_int(n, "n", minimum=1)
        arr = np.asarray(getattr(self, name))
        if arr.ndim == 0:
            return np.full(n, float(arr))
        if arr.shape != (n,):
            raise ValueError(f"{name} must be a scalar or have length {n}, got shape {arr.shape}")
        return arr.copy()

    def declared_values(self, params: Any, n: int) -> dict[str, FloatArray]:
        """The diagonals of the declared gains ``params`` that are fields of these gains.

        A declared gain whose :attr:`fjctl.contract.Param.label` is no field
        here (a gain added to a law after these were written) is left out,
        so that the block takes its declared ``default``.

        Parameters
        ----------
        params : iterable of fjctl.contract.Param
            The declarations (:data:`fjctl.laws.SLOW_GAINS`, ...).
        n : int
            Number of joints.

        Returns
        -------
        dict
            ``{key: diagonal}``.
        """
        return {p.key: self.diagonal(p.label, n) for p in params if p.label in DIAGONAL_GAINS}

    def slow_rbf(self) -> RBFConfig:
        """The slow network (36): centres ``T``, width ``U``, gain ``gamma_s``.

        Returns
        -------
        RBFConfig
        """
        return RBFConfig(self.centres, self.U, self.gamma_s)

    def fast_rbf(self) -> RBFConfig:
        """The fast network (37): centres ``T``, width ``U``, gain ``gamma_f``.

        Returns
        -------
        RBFConfig
        """
        return RBFConfig(self.centres, self.U, self.gamma_f)

    def replace(self, **changes: Any) -> PaperGains:
        """A copy with some gains changed (validated).

        Parameters
        ----------
        **changes
            New values by field name, e.g. ``eps_s=40.0``.

        Returns
        -------
        PaperGains

        Raises
        ------
        TypeError
            For an unknown field name (the message lists the fields).
        ValueError
            For an invalid value.
        """
        names = [f.name for f in dataclasses.fields(self)]
        unknown = sorted(set(changes) - set(names))
        if unknown:
            raise TypeError(f"unknown gain(s) {', '.join(unknown)}; valid: {', '.join(names)}")
        return dataclasses.replace(self, **changes)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, PaperGains):
            return NotImplemented
        return self.saturation == other.saturation and all(
            np.array_equal(getattr(self, f), getattr(other, f))
            for f in (*DIAGONAL_GAINS, "centres")
        )

    def __hash__(self) -> int:
        arrays = [np.asarray(getattr(self, f)) for f in (*DIAGONAL_GAINS, "centres")]
        return hash((self.saturation, *((a.shape, a.tobytes()) for a in arrays)))


#: The gains of Section 7 of the paper.
PAPER_GAINS = PaperGains()


# -- stability conditions -----------------------------------------------------------


def _as_matrix(gain: ArrayLike, name: str) -> FloatArray:
    """A gain as a square matrix: scalars and 1-D arrays are diagonals."""
    arr = as_float_array(gain, name, finite=False)
    if arr.ndim <= 1:
        arr = np.diag(np.atleast_1d(arr))
    if arr.ndim != 2 or arr.shape[0] != arr.shape[1] or arr.size == 0:
        raise ValueError(f"{name} must be a scalar, a diagonal or a square matrix")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite")
    return arr


def _lambda_min(gain: ArrayLike, name: str) -> float:
    """Smallest eigenvalue (real part) of a gain matrix."""
    return float(np.min(np.linalg.eigvals(_as_matrix(gain, name)).real))


def _sigma_max(gain: ArrayLike, name: str) -> float:
    """Largest singular value of a gain matrix."""
    return float(np.linalg.norm(_as_matrix(gain, name), 2))


def condition_51(A_f: ArrayLike, B_f: ArrayLike) -> float:
    """Margin of (51), Theorem 2: ``2 lmin(B_f) lmin(A_f) - sigma_max(A_f)^2 / 4``.

    Parameters
    ----------
    A_f, B_f : float, array_like shape (n,) (diagonal) or (n, n)
        Fast sliding-surface (23) and reaching-law (25) gains.

    Returns
    -------
    float
        Positive when (51) holds (``D1`` of (54) is positive definite).
    """
    a_min, a_max = _lambda_min(A_f, "A_f"), _sigma_max(A_f, "A_f")
    return 2.0 * _lambda_min(B_f, "B_f") * a_min - 0.25 * a_max**2


def condition_57(
    B_s: ArrayLike, B_f: ArrayLike, A_f: ArrayLike, sigma_max_minv: float
) -> float:
    """Margin of (57), Theorem 3: ``lmin(B_s) lmin(B_f) lmin(A_f)^2 - sigma_max(M^-1)^2``.

    Parameters
    ----------
    B_s, B_f, A_f : float, array_like shape (n,) (diagonal) or (n, n)
        Slow reaching-law (21), fast reaching-law (25) and fast surface (23)
        gains.
    sigma_max_minv : float
        Bound on ``sigma_max(M(q)^-1)`` over the workspace (see
        :func:`inverse_mass_bound`).

    Returns
    -------
    float
        Positive when (57) holds (``D2`` of (61) is positive definite).
    """
    bound = as_float(sigma_max_minv, "sigma_max_minv", positive=True)
    a_min = _lambda_min(A_f, "A_f")
    return _lambda_min(B_s, "B_s") * _lambda_min(B_f, "B_f") * a_min**2 - bound**2


def condition_58(A_f: ArrayLike, B_f: ArrayLike) -> float:
    """Margin of (58), Theorem 3: ``lmin(B_f)^2 - sigma_max(A_f)^2 / 4``.

    Parameters
    ----------
    A_f, B_f : float, array_like shape (n,) (diagonal) or (n, n)
        Fast surface (23) and reaching-law (25) gains.

    Returns
    -------
    float
        Positive when (58) holds (``D3`` of (61) is positive definite).
    """
    return _lambda_min(B_f, "B_f") ** 2 - 0.25 * _sigma_max(A_f, "A_f") ** 2


def condition_59(A_f: ArrayLike, B_f: ArrayLike) -> float:
    """Margin of (59), Theorem 3: ``3/4 lmin(B_f) lmin(A_f)^3 - sigma_max(B_f)^2 sigma_max(A_f)^2``.

    Parameters
    ----------
    A_f, B_f : float, array_like shape (n,) (diagonal) or (n, n)
        Fast surface (23) and reaching-law (25) gains.

    Returns
    -------
    float
        Positive when (59) holds (``D4`` of (61) is positive definite).
    """
    a_min, a_max = _lambda_min(A_f, "A_f"), _sigma_max(A_f, "A_f")
    b_min, b_max = _lambda_min(B_f, "B_f"), _sigma_max(B_f, "B_f")
    return 0.75 * b_min * a_min**3 - b_max**2 * a_max**2


def inverse_mass_bound(
    robot: FlexibleJointRobot,
    q: ArrayLike | None = None,
    *,
    samples: int = 2048,
    seed: int = 0,
    bounds: tuple[float, float] = (-np.pi, np.pi),
) -> float:
    """``max_q sigma_max(M(q)^-1)`` over configurations, for (57).

    For the symmetric positive definite ``M``, ``sigma_max(M^-1) =
    1 / lambda_min(M)``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        Its ``M`` is used (the nominal model, or ``robot.perturbed(...)``).
    q : array_like, shape (N, n), optional
        Configurations to evaluate; default ``samples`` uniform draws in
        ``bounds`` for every joint.
    samples : int
        Number of random configurations when ``q`` is not given.
    seed : int
        Seed of the random draws.
    bounds : (float, float)
        Joint range of the random draws (rad).

    Returns
    -------
    float
        The largest ``sigma_max(M(q)^-1)`` found: over ``q`` as given, or,
        by default, over the random draws and ``q = 0``, refined by a
        bounded local search (L-BFGS-B) from the best few draws.  A lower
        estimate of the true supremum, as any search is; the local search
        makes it exact wherever the supremum is the local maximum next to
        the best draws.

    Raises
    ------
    TypeError
        If ``robot`` is not a :class:`~fjctl.robot.FlexibleJointRobot`.
    ValueError
        If ``q`` has the wrong shape.
    """
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    if q is None:
        count = as_int(samples, "samples", minimum=1)
        rng = np.random.default_rng(as_seed(seed))
        lo_hi = as_float_array(bounds, "bounds", shape=(2,))
        if not lo_hi[0] < lo_hi[1]:
            raise ValueError(f"bounds must be (low, high) with low < high, got {bounds!r}")
        configs = rng.uniform(lo_hi[0], lo_hi[1], size=(count, robot.n))
        if lo_hi[0] <= 0.0 <= lo_hi[1]:
            # the hanging configuration, where an arm's inertia is often
            # smallest (it is for the built-in arms)
            configs = np.vstack([np.zeros(robot.n), configs])
    else:
        configs = as_float_array(q, "q")
        if configs.ndim != 2 or configs.shape[1] != robot.n or configs.shape[0] == 0:
            raise ValueError(f"q must have shape (N, {robot.n}), got {configs.shape}")

    def smallest_eigenvalue(c: np.ndarray) -> float:
        return float(np.linalg.eigvalsh(robot.M(c))[0])

    values = np.array([smallest_eigenvalue(c) for c in configs])
    smallest = float(values.min())
    if q is None:
        # Random draws fall short of the supremum; a bounded local search
        # from the best few draws closes the gap (lambda_min is smooth away
        # from eigenvalue crossings).
        from scipy.optimize import minimize

        for start in configs[np.argsort(values)[:_REFINED_STARTS]]:
            result = minimize(smallest_eigenvalue, start, method="L-BFGS-B",
                              bounds=[(float(lo_hi[0]), float(lo_hi[1]))] * robot.n)
            smallest = min(smallest, float(result.fun))
    return 1.0 / smallest


#: Best random configurations that :func:`inverse_mass_bound` refines locally.
_REFINED_STARTS = 4


@dataclass(frozen=True)
class StabilityReport:
    """Margins of the stability conditions (51), (57), (58), (59).

    Parameters
    ----------
    margins : dict of str to float
        Left-hand side of each condition, keyed ``"51"``, ``"57"``, ``"58"``,
        ``"59"``; the condition holds when positive.
    sigma_max_minv : float
        The bound on ``sigma_max(M^-1)`` used for (57).
    """

    margins: dict[str, float]
    sigma_max_minv: float

    @property
    def holds(self) -> dict[str, bool]:
        """Whether each condition holds (margin > 0)."""
        return {k: v > 0.0 for k, v in self.margins.items()}

    @property
    def all_hold(self) -> bool:
        """Whether (51) and (57)-(59) all hold (Theorems 2 and 3)."""
        return all(self.holds.values())

    def __str__(self) -> str:
        rows = [f"sigma_max(M^-1) <= {self.sigma_max_minv:.6g}"]
        for key, margin in self.margins.items():
            rows.append(f"({key}) margin {margin: .6e}  {'holds' if margin > 0 else 'FAILS'}")
        return "\n".join(rows)


def stability_conditions(
    gains: PaperGains,
    robot: FlexibleJointRobot | None = None,
    *,
    sigma_max_minv: float | None = None,
    q: ArrayLike | None = None,
    samples: int = 2048,
    seed: int = 0,
) -> StabilityReport:
    """Evaluate (51), (57), (58) and (59) for a set of gains.

    Parameters
    ----------
    gains : PaperGains
        Controller gains (``A_f``, ``B_f``, ``B_s`` are used).
    robot : FlexibleJointRobot, optional
        Robot whose ``M(q)`` bounds ``sigma_max(M^-1)`` in (57) (via
        :func:`inverse_mass_bound` with ``q``, ``samples``, ``seed``).
    sigma_max_minv : float, optional
        The bound itself, instead of ``robot``.
    q : array_like, shape (N, n), optional
        Configurations for :func:`inverse_mass_bound`.
    samples, seed : int
        Random configurations for :func:`inverse_mass_bound`.

    Returns
    -------
    StabilityReport

    Raises
    ------
    ValueError
        If neither or both of ``robot`` and ``sigma_max_minv`` are given, or
        the bound is not positive and finite.
    """
    if not isinstance(gains, PaperGains):
        raise TypeError(f"gains must be a PaperGains, got {type(gains).__name__}")
    if (robot is None) == (sigma_max_minv is None):
        raise ValueError("give exactly one of robot and sigma_max_minv")
    if sigma_max_minv is None:
        assert robot is not None
        bound = inverse_mass_bound(robot, q, samples=samples, seed=seed)
    else:
        bound = as_float(sigma_max_minv, "sigma_max_minv", positive=True)
    margins = {
        "51": condition_51(gains.A_f, gains.B_f),
        "57": condition_57(gains.B_s, gains.B_f, gains.A_f, bound),
        "58": condition_58(gains.A_f, gains.B_f),
        "59": condition_59(gains.A_f, gains.B_f),
    }
    return StabilityReport(margins=margins, sigma_max_minv=bound)


def printed_fast_gains(
    robot: FlexibleJointRobot,
    q: ArrayLike,
    A_f: ArrayLike,
    B_f: ArrayLike,
    eps_f: ArrayLike,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The fast-law gains as (27) defines them from the reaching law (25).

    ``eps' = J mu eps_f``, ``K_p = J mu B_f A_f - J (M^-1 + J^-1)`` and
    ``K_d = J mu (A_f + B_f)``, with ``mu = K^-1``.  ``K_p`` depends on
    ``q`` through ``M``; the paper replaces it by a constant (Remark 5).

    Parameters
    ----------
    robot : FlexibleJointRobot
        Supplies ``M(q)``, ``K`` and ``J``.
    q : array_like, shape (n,)
        Configuration at which ``K_p`` is evaluated.
    A_f, B_f, eps_f : float or array_like, shape (n,)
        Diagonals of the fast surface and reaching-law gains.

    Returns
    -------
    eps_prime : ndarray, shape (n,)
    K_p : ndarray, shape (n, n)
    K_d : ndarray, shape (n,)

    Notes
    -----
    With the robot and gains of Section 7 (``J mu = 1e-5``, ``A_f B_f = 1e5``)
    the first term of ``K_p`` is the identity and ``K_p = -J M^-1``, negative
    definite, whereas the paper uses ``K_p = 1``; ``K_d`` comes out as
    ``0.0065`` against the paper's ``0.065``; ``eps' = 1e-4`` corresponds to
    ``eps_f = 10``.
    """
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    n = robot.n
    jmu = robot.J / robot.K
    a = _broadcast_positive(A_f, n, "A_f")
    b = _broadcast_positive(B_f, n, "B_f")
    eps = _broadcast_positive(eps_f, n, "eps_f")
    minv = np.linalg.inv(robot.M(q))
    k_p = np.diag(jmu * b * a) - robot.J[:, None] * (minv + np.diag(1.0 / robot.J))
    return jmu * eps, k_p, jmu * (a + b)


def _broadcast_positive(value: ArrayLike, n: int, name: str) -> FloatArray:
    arr = _positive(value, name)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have length {n}, got shape {arr.shape}")
    return np.array(arr)


def gain_names() -> Sequence[str]:
    """Field names of :class:`PaperGains` (for keyword overrides).

    Returns
    -------
    tuple of str
    """
    return tuple(f.name for f in dataclasses.fields(PaperGains))
