r"""Analytic desired trajectories ``q_d(t)`` and their python-control block.

Section 3.1 of Cheng, Liu & Lu (2022) assumes that ``q_d(t)`` is twice
differentiable and that ``q_d``, ``dq_d`` and ``ddq_d`` are bounded; the slow
controller (22) uses all three. A :class:`Trajectory` is, per joint ``i``,

.. math::

    q_{d,i}(t) = o_i + \sum_k A_{ik} \sin(\omega_{ik} t + \phi_{ik})
               + \sum_p c_{ip} t^p ,

whose derivatives are evaluated in closed form (never sampled or
differenced). Sinusoids satisfy the boundedness assumption; polynomial
terms of degree ``>= 1`` do not, so use them on finite horizons only.

The numeric core is :func:`trajectory_kernel`, the interpreted twin of
the reference's C emitter; :class:`Trajectory` validates its
data and calls it. :func:`reference_system` wraps a trajectory as a
stateless, inputless :class:`control.NonlinearIOSystem`.
"""

from __future__ import annotations

from typing import Any

import control
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_float, as_float_array, as_name, as_timebase
from .contract import Contract, Param, block_factory

__all__ = [
    "Trajectory",
    "trajectory_kernel",
    "sinusoid",
    "polynomial",
    "paper_trajectory_74",
    "paper_trajectory_75",
    "reference_system",
    "trajectory_of",
]

FloatArray = NDArray[np.float64]

#: Parameters of :func:`reference_system`: the arrays of :func:`trajectory_kernel`.
REFERENCE_CONTRACT = Contract("reference", [
    Param("amplitudes", "sinusoid amplitudes A_ik (rad)", shape=("n", "k"), check="finite"),
    Param("omegas", "sinusoid angular frequencies w_ik (rad/s)", shape=("n", "k"),
          check="finite"),
    Param("phases", "sinusoid phases phi_ik (rad)", shape=("n", "k"), check="finite"),
    Param("offsets", "constant offsets o_i (rad)", check="finite"),
    Param("poly", "polynomial coefficients, poly[i, p] multiplies t**p",
          shape=("n", "P"), check="finite"),
])
# Positions in theta, from the declarations.
_AMPLITUDES, _OMEGAS, _PHASES, _OFFSETS, _POLY = (
    REFERENCE_CONTRACT.index(k) for k in ("amplitudes", "omegas", "phases", "offsets", "poly")
)
def trajectory_kernel(
    t: float,
    amplitudes: FloatArray,
    omegas: FloatArray,
    phases: FloatArray,
    offsets: FloatArray,
    poly: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Desired position, velocity and acceleration at time `t`.

    Numeric kernel: no validation (plain loops, in the order the C twin
    sums the terms).

    Parameters
    ----------
    t : float
        Time in seconds.
    amplitudes, omegas, phases : ndarray, shape (n, K)
        Sinusoid amplitudes ``A_ik`` (rad), angular frequencies ``w_ik``
        (rad/s) and phases ``phi_ik`` (rad).
    offsets : ndarray, shape (n,)
        Constant offsets ``o_i`` (rad).
    poly : ndarray, shape (n, P)
        Polynomial coefficients; ``poly[i, p]`` multiplies ``t**p``.

    Returns
    -------
    qd, dqd, ddqd : ndarray, shape (n,)
        ``q_d(t)``, its first and its second time derivative, as used by (22).
    """
    n = offsets.shape[0]
    qd = np.empty(n)
    dqd = np.empty(n)
    ddqd = np.empty(n)
    for i in range(n):
        q = offsets[i]
        dq = 0.0
        ddq = 0.0
        for k in range(amplitudes.shape[1]):
            arg = omegas[i, k] * t + phases[i, k]
            a_sin = amplitudes[i, k] * np.sin(arg)
            q += a_sin
            dq += amplitudes[i, k] * omegas[i, k] * np.cos(arg)
            ddq -= omegas[i, k] * omegas[i, k] * a_sin
        # Horner's scheme carrying the first two derivatives along.
        p0 = 0.0
        p1 = 0.0
        p2 = 0.0
        for p in range(poly.shape[1] - 1, -1, -1):
            p2 = p2 * t + 2.0 * p1
            p1 = p1 * t + p0
            p0 = p0 * t + poly[i, p]
        qd[i] = q + p0
        dqd[i] = dq + p1
        ddqd[i] = ddq + p2
    return qd, dqd, ddqd


def _finite_array(value: ArrayLike, name: str, ndim: int, shape: str = "") -> FloatArray:
    """Read-only float copy of `value`, checked for dimension and finiteness.

    Strings, booleans, complex numbers and other non-numbers raise TypeError
    (:func:`fjctl._validate.as_float_array`), ragged nestings ValueError.
    """
    arr = as_float_array(value, name, finite=False)
    if arr.ndim != ndim:
        shape = shape or ("(n,)" if ndim == 1 else "(n, K)")
        raise ValueError(f"{name} must have shape {shape}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must contain only finite values")
    arr.flags.writeable = False
    return arr


class Trajectory:
    """Immutable desired trajectory of ``n`` joints: sinusoids plus polynomial.

    ``q_d,i(t) = offsets[i] + sum_k amplitudes[i, k] sin(omegas[i, k] t +
    phases[i, k]) + sum_p poly[i, p] t**p``. It provides ``q_d``, ``dq_d``
    and ``ddq_d`` for the slow controller (22), e.g. the paper's (74), (75).

    Parameters
    ----------
    amplitudes : array_like, shape (n, K)
        Sinusoid amplitudes (rad). ``K`` may be 0.
    omegas : array_like, shape (n, K)
        Angular frequencies (rad/s).
    phases : array_like, shape (n, K), optional
        Phases (rad); zeros by default.
    offsets : array_like, shape (n,), optional
        Constant offsets (rad); zeros by default.
    poly : array_like, shape (n, P), optional
        Polynomial coefficients, column ``p`` multiplying ``t**p``; none by
        default (``P = 0``).

    Raises
    ------
    ValueError
        If an argument has the wrong shape or non-finite entries (the
        message names the argument).

    Notes
    -----
    All arrays are copied and stored read-only, so :meth:`kernel_args` can be
    handed to compiled code without defensive copies.
    """

    __slots__ = ("_amplitudes", "_omegas", "_phases", "_offsets", "_poly")
    _amplitudes: FloatArray
    _omegas: FloatArray
    _phases: FloatArray
    _offsets: FloatArray
    _poly: FloatArray

    def __init__(
        self,
        amplitudes: ArrayLike,
        omegas: ArrayLike,
        phases: ArrayLike | None = None,
        offsets: ArrayLike | None = None,
        poly: ArrayLike | None = None,
    ) -> None:
        amp = _finite_array(amplitudes, "amplitudes", 2)
        n, k = amp.shape
        if n == 0:
            raise ValueError("amplitudes must describe at least one joint (n >= 1)")
        om = _finite_array(omegas, "omegas", 2)
        ph = _finite_array(np.zeros((n, k)) if phases is None else phases, "phases", 2)
        off = _finite_array(np.zeros(n) if offsets is None else offsets, "offsets", 1)
        pc = _finite_array(np.zeros((n, 0)) if poly is None else poly, "poly", 2, "(n, P)")
        for name, arr in (("omegas", om), ("phases", ph)):
            if arr.shape != (n, k):
                raise ValueError(
                    f"{name} must have shape {(n, k)} like amplitudes, got {arr.shape}"
                )
        if off.shape != (n,):
            raise ValueError(f"offsets must have shape {(n,)}, got {off.shape}")
        if pc.shape[0] != n:
            raise ValueError(f"poly must have shape ({n}, P), got {pc.shape}")
        object.__setattr__(self, "_amplitudes", amp)
        object.__setattr__(self, "_omegas", om)
        object.__setattr__(self, "_phases", ph)
        object.__setattr__(self, "_offsets", off)
        object.__setattr__(self, "_poly", pc)

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("Trajectory is immutable")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("Trajectory is immutable")

    # Immutable, so copies may share the object; pickling goes through
    # __init__ because __setattr__ is disabled.
    def __copy__(self) -> Trajectory:
        return self

    def __deepcopy__(self, memo: dict[int, Any]) -> Trajectory:
        return self

    def __reduce__(self) -> tuple[type[Trajectory], tuple[FloatArray, ...]]:
        return (Trajectory, self.kernel_args())

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self._offsets.shape[0])

    @property
    def amplitudes(self) -> FloatArray:
        """Sinusoid amplitudes, shape (n, K), read-only."""
        return self._amplitudes

    @property
    def omegas(self) -> FloatArray:
        """Angular frequencies in rad/s, shape (n, K), read-only."""
        return self._omegas

    @property
    def phases(self) -> FloatArray:
        """Phases in rad, shape (n, K), read-only."""
        return self._phases

    @property
    def offsets(self) -> FloatArray:
        """Constant offsets, shape (n,), read-only."""
        return self._offsets

    @property
    def poly(self) -> FloatArray:
        """Polynomial coefficients, shape (n, P), column p for ``t**p``, read-only."""
        return self._poly

    def kernel_args(self) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
        """Arguments after `t` for :func:`trajectory_kernel`, in order.

        Returns
        -------
        tuple of ndarray
            ``(amplitudes, omegas, phases, offsets, poly)``.
        """
        return self._amplitudes, self._omegas, self._phases, self._offsets, self._poly

    def evaluate(self, t: float) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Desired position, velocity and acceleration at one time.

        Parameters
        ----------
        t : float
            Time (s).

        Returns
        -------
        qd, dqd, ddqd : ndarray, shape (n,)

        Raises
        ------
        TypeError
            If `t` is not a real number.
        ValueError
            If `t` is not a finite scalar.
        """
        if np.ndim(t) != 0:
            raise ValueError(f"t must be a scalar, got shape {np.shape(t)}")
        tf = as_float(t, "t", finite=False)
        if not np.isfinite(tf):
            raise ValueError(f"t must be finite, got {t!r}")
        return trajectory_kernel(tf, *self.kernel_args())

    def evaluate_many(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Desired position, velocity and acceleration at many times.

        Vectorised with numpy broadcasting (independent of the scalar kernel).

        Parameters
        ----------
        t : array_like, shape (N,)
            Times (s).

        Returns
        -------
        qd, dqd, ddqd : ndarray, shape (n, N)

        Raises
        ------
        ValueError
            If `t` is not one-dimensional or has non-finite entries.
        """
        ts = as_float_array(t, "t", finite=False)
        if ts.ndim != 1:
            raise ValueError(f"t must have shape (N,), got shape {ts.shape}")
        if not np.all(np.isfinite(ts)):
            raise ValueError("t must contain only finite values")
        # (n, K, N): one row of phase angles per sinusoid and time.
        w = self._omegas[:, :, None]
        arg = w * ts[None, None, :] + self._phases[:, :, None]
        a_sin = self._amplitudes[:, :, None] * np.sin(arg)
        qd = self._offsets[:, None] + a_sin.sum(axis=1)
        dqd = (self._amplitudes[:, :, None] * w * np.cos(arg)).sum(axis=1)
        ddqd = -(w * w * a_sin).sum(axis=1)
        powers = np.arange(self._poly.shape[1])
        if powers.size:
            tp = ts[None, :] ** powers[:, None]  # (P, N)
            qd = qd + self._poly @ tp
            if powers.size > 1:
                dqd = dqd + (self._poly[:, 1:] * powers[1:]) @ tp[:-1]
            if powers.size > 2:
                ddqd = ddqd + (self._poly[:, 2:] * powers[2:] * (powers[2:] - 1)) @ tp[:-2]
        return qd, dqd, ddqd

    def __add__(self, other: object) -> Trajectory:
        """Sum of two trajectories with the same number of joints."""
        if not isinstance(other, Trajectory):
            return NotImplemented
        if other.n != self.n:
            raise ValueError(f"other must have the same number of joints: {self.n} != {other.n}")
        p = max(self._poly.shape[1], other._poly.shape[1])
        poly = np.zeros((self.n, p))
        poly[:, : self._poly.shape[1]] += self._poly
        poly[:, : other._poly.shape[1]] += other._poly
        return Trajectory(
            np.hstack((self._amplitudes, other._amplitudes)),
            np.hstack((self._omegas, other._omegas)),
            np.hstack((self._phases, other._phases)),
            self._offsets + other._offsets,
            poly,
        )

    def __repr__(self) -> str:
        return (
            f"Trajectory(n={self.n}, sinusoids={self._amplitudes.shape[1]}, "
            f"poly_terms={self._poly.shape[1]})"
        )


def _joint_vector(value: ArrayLike, name: str, n: int) -> FloatArray:
    """`value` broadcast to shape (n,), checked for finiteness."""
    arr = _finite_array(np.ravel(value) if np.ndim(value) == 0 else value, name, 1)
    if arr.shape == (1,) and n != 1:
        arr = np.full(n, arr[0])
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got {arr.shape}")
    return arr


def sinusoid(
    amplitude: ArrayLike,
    frequency_hz: ArrayLike | None = None,
    phase: ArrayLike = 0.0,
    offset: ArrayLike = 0.0,
    *,
    omega: ArrayLike | None = None,
) -> Trajectory:
    """One sinusoid per joint: ``offset + amplitude * sin(omega * t + phase)``.

    Parameters
    ----------
    amplitude : array_like, shape (n,)
        Amplitudes (rad); defines the number of joints ``n``.
    frequency_hz : array_like, shape (n,) or scalar, optional
        Frequencies in Hz (``omega = 2 pi frequency_hz``).
    phase : array_like, shape (n,) or scalar, default 0.0
        Phases (rad).
    offset : array_like, shape (n,) or scalar, default 0.0
        Constant offsets (rad).
    omega : array_like, shape (n,) or scalar, optional
        Angular frequencies (rad/s). Give exactly one of `frequency_hz` and
        `omega`.

    Returns
    -------
    Trajectory

    Raises
    ------
    TypeError
        For values that are not real numbers (strings, booleans, ...).
    ValueError
        For wrong shapes, non-finite values, or not exactly one of
        `frequency_hz` and `omega`.
    """
    amp = _finite_array(amplitude, "amplitude", 1)
    n = amp.shape[0]
    if frequency_hz is not None and omega is None:
        w = 2.0 * np.pi * _joint_vector(frequency_hz, "frequency_hz", n)
    elif omega is not None and frequency_hz is None:
        w = _joint_vector(omega, "omega", n)
    else:
        raise ValueError("give exactly one of frequency_hz and omega")
    ph = _joint_vector(phase, "phase", n)
    off = _joint_vector(offset, "offset", n)
    return Trajectory(amp[:, None], w[:, None], ph[:, None], off)


def polynomial(coefficients: ArrayLike) -> Trajectory:
    """Polynomial trajectory ``q_d,i(t) = sum_p coefficients[i, p] t**p``.

    Polynomials of degree ``>= 1`` are unbounded, which Section 3.1 of the
    paper excludes for ``t -> inf``; use them on finite horizons or as a
    constant offset (``P = 1``).

    Parameters
    ----------
    coefficients : array_like, shape (n, P)
        Column ``p`` multiplies ``t**p`` (ascending powers).

    Returns
    -------
    Trajectory

    Raises
    ------
    TypeError
        For values that are not real numbers.
    ValueError
        For a wrong shape or non-finite values.
    """
    coef = _finite_array(coefficients, "coefficients", 2, "(n, P)")
    n = coef.shape[0]
    return Trajectory(np.zeros((n, 0)), np.zeros((n, 0)), poly=coef)


def paper_trajectory_74() -> Trajectory:
    """Desired link trajectory (74) of Section 7 (controller validation).

    ``q_d = 1 / (5 pi) [sin(5 pi t + pi / 6); sin(5 pi t + pi / 7)]`` rad.

    Returns
    -------
    Trajectory
        Two joints.
    """
    return sinusoid(
        np.full(2, 1.0 / (5.0 * np.pi)),
        omega=5.0 * np.pi,
        phase=[np.pi / 6.0, np.pi / 7.0],
    )


def paper_trajectory_75() -> Trajectory:
    """Link trajectory (75) of Section 7.2 (EKF validation).

    ``q_d = 1 / (10 pi) [sin(10 pi t); sin(10 pi t)]`` rad.

    Returns
    -------
    Trajectory
        Two joints.
    """
    return sinusoid(np.full(2, 1.0 / (10.0 * np.pi)), omega=10.0 * np.pi)


@block_factory
def reference_system(
    trajectory: Trajectory, name: str = "reference", *, dt: Any = 0
) -> control.NonlinearIOSystem:
    """python-control block emitting ``q_d``, ``dq_d`` and ``ddq_d`` of `trajectory`.

    The block has no states and no inputs; its output depends on time only.
    The output vector is ``[qd[0..n-1], dqd[0..n-1], ddqd[0..n-1]]`` with
    signal names ``qd[i]``, ``dqd[i]``, ``ddqd[i]``, ready to be wired by name
    into the slow controller (22).

    Parameters
    ----------
    trajectory : Trajectory
        Desired trajectory, e.g. :func:`paper_trajectory_74`.
    name : str, default "reference"
        System name.
    dt : float, True or None, default 0
        Timebase. ``0`` is continuous time; ``None`` leaves it unspecified so
        the block also fits sampled-data (discrete-time) diagrams.

    Returns
    -------
    control.NonlinearIOSystem
        The trajectory is attached as attribute ``trajectory`` (read it with
        :func:`trajectory_of`) so a fused closed loop can evaluate
        :func:`trajectory_kernel` directly.

    Raises
    ------
    TypeError
        If `trajectory` is not a :class:`Trajectory` or `name` not a string.
    ValueError
        For a `name` containing a dot, or a `dt` that is not 0, a positive
        period, True or None.

    Notes
    -----
    The output function has no side effects (python-control may call it
    several times per step).  The trajectory's arrays are the block's
    parameters ``<name>.amplitudes``, ``<name>.omegas``, ``<name>.phases``,
    ``<name>.offsets`` and ``<name>.poly``, so they can be overridden per
    simulation. When only some of the signals are wired,
    pass ``ignore_outputs=[...]`` or ``check_unused=False`` to
    :func:`control.interconnect` to silence its unused-output warning.
    Simulating this block alone gives a response
    whose ``states`` are ``None`` (python-control 0.10 raises on ``.states``
    for stateless systems; use ``.outputs``).
    """
    if not isinstance(trajectory, Trajectory):
        raise TypeError(f"trajectory must be a Trajectory, got {type(trajectory).__name__}")
    as_name(name, "name")
    dt = as_timebase(dt, "dt", unspecified=True)
    from .blocks import KernelBlock, KernelSystem

    n = trajectory.n
    outputs = [f"{sig}[{i}]" for sig in ("qd", "dqd", "ddqd") for i in range(n)]
    amplitudes, omegas, phases, offsets, poly = trajectory.kernel_args()
    key = ("reference",)
    block = KernelBlock(
        name=name,
        states=[],
        inputs=[],
        outputs=outputs,
        output=_reference_output,
        update=None,
        params=REFERENCE_CONTRACT.values(
            {"n": n, "k": amplitudes.shape[1], "P": poly.shape[1]},
            amplitudes=amplitudes, omegas=omegas, phases=phases, offsets=offsets, poly=poly,
        ),
        feedthrough=False,
        kernel_key=key,
        info={"trajectory": trajectory, "contract": REFERENCE_CONTRACT},
    )
    sys = KernelSystem(block, dt=dt)
    sys.trajectory = trajectory
    return sys


def _reference_output(t: float, x: Any, u: Any, theta: tuple[FloatArray, ...]) -> FloatArray:
    """Output kernel of :func:`reference_system`: ``[q_d, dq_d, ddq_d]`` at ``t``."""
    qd, dqd, ddqd = trajectory_kernel(t, theta[_AMPLITUDES], theta[_OMEGAS], theta[_PHASES],
                                      theta[_OFFSETS], theta[_POLY])
    return np.concatenate((qd, dqd, ddqd))


def trajectory_of(sys: control.InputOutputSystem) -> Trajectory:
    """The :class:`Trajectory` behind a block made by :func:`reference_system`.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A reference block (or a copy of one).

    Returns
    -------
    Trajectory

    Raises
    ------
    TypeError
        If `sys` carries no trajectory.
    """
    traj = getattr(sys, "trajectory", None)
    if not isinstance(traj, Trajectory):
        raise TypeError("sys was not created by reference_system (no trajectory attribute)")
    return traj
