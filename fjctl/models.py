"""Built-in robots and builders for your own.

* :func:`paper_two_link` -- the two-link arm of the paper's Section 7.
* :func:`paper_two_link_payload` -- that arm with a point-mass payload at its tip.
* :func:`three_link_arm` -- a realistic planar three-link arm.
* :func:`planar_arm` -- any planar n-link arm from physical link parameters.
* :func:`custom_robot` -- a robot from your own symbolic ``M``, ``C``, ``G``.

Built-in arms (``n = 2, 3`` planar, the paper's, with or without payload) use code generated in
advance; other arms are derived with SymPy on first use and cached (see
:func:`fjctl.derive.cache_dir`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ._specs import planar_spec
from ._validate import as_float, as_float_array, as_positive_vector
from .derive import BUILTIN_MODELS, derive_and_load, load_generated, load_or_derive
from .robot import FlexibleJointRobot

__all__ = [
    "custom_robot",
    "paper_two_link",
    "paper_two_link_payload",
    "planar_arm",
    "three_link_arm",
]

#: Standard gravity (m/s^2).
STANDARD_GRAVITY = 9.80665


def paper_two_link(K: Any = 1.0e4, J: Any = 0.1) -> FlexibleJointRobot:
    """The paper's two-link flexible-joint arm (Section 7).

    ``M``, ``C`` and ``G`` exactly as printed (see
    :func:`fjctl.symbolic.paper_two_link_symbolic`), ``K = diag(1e4, 1e4)``
    and ``J = diag(0.1, 0.1)``.

    Parameters
    ----------
    K : float or array_like, shape (2,)
        Joint stiffness (N m/rad).
    J : float or array_like, shape (2,)
        Motor inertia (kg m^2).

    Returns
    -------
    FlexibleJointRobot

    Examples
    --------
    >>> import fjctl
    >>> robot = fjctl.models.paper_two_link()
    >>> robot.M([0.0, 0.0])
    array([[11.79,  2.27],
           [ 2.27,  1.12]])
    """
    return FlexibleJointRobot(load_generated("paper_two_link"), K, J, name="paper_two_link")


def paper_two_link_payload(payload: Any = 0.0, K: Any = 1.0e4, J: Any = 0.1) -> FlexibleJointRobot:
    """The paper's two-link arm carrying a point mass at the tip of link 2.

    ``M``, ``C``, ``G`` of (1) are the printed ones of Section 7 plus the
    payload's: ``M + m_p Jt^T Jt``, ``C`` plus the Christoffel symbols of
    ``m_p Jt^T Jt`` (so ``dM/dt - 2 C`` stays skew-symmetric), and
    ``G + dV_p/dq`` with ``V_p = -m_p g (l1 cos q0 + l2 cos(q0 + q1))``,
    where ``Jt`` is the Jacobian of the tip position.  The paper gives no
    link lengths; they are read off its coefficients with
    ``g`` = :data:`STANDARD_GRAVITY` (see
    :func:`fjctl.symbolic.paper_link_lengths`): ``m2 lc2 = 11.074 / g``,
    ``l1 = 1.01 / (m2 lc2)`` (about 0.894 m) and, for a uniform link 2,
    ``l2 = 3 * 1.12 / (2 m2 lc2)`` (about 1.488 m).

    The payload is a parameter of one generated module, so every payload
    shares the same compiled kernels; ``payload=0`` is
    :func:`paper_two_link`.

    Parameters
    ----------
    payload : float
        Payload mass ``m_p`` (kg), finite and non-negative.
    K : float or array_like, shape (2,)
        Joint stiffness (N m/rad).
    J : float or array_like, shape (2,)
        Motor inertia (kg m^2).

    Returns
    -------
    FlexibleJointRobot
        With ``parameters = [payload]``.

    Raises
    ------
    TypeError
        For a payload that is not a real number.
    ValueError
        For a negative, infinite or NaN payload.

    Examples
    --------
    >>> import fjctl
    >>> robot = fjctl.models.paper_two_link_payload(1.0)
    >>> robot.parameters
    array([1.])
    >>> bool(robot.M([0.0, 0.0])[1, 1] > fjctl.models.paper_two_link().M([0.0, 0.0])[1, 1])
    True
    """
    m_p = as_float(payload, "payload", nonnegative=True)
    return FlexibleJointRobot(
        load_generated("paper_two_link_payload"), K, J, [m_p], name="paper_two_link_payload"
    )


def _link_parameters(
    masses: Any, lengths: Any, com_distances: Any, inertias: Any
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    m = np.atleast_1d(as_float_array(masses, "masses", finite=False))
    if m.ndim != 1 or m.size < 1:
        raise ValueError(f"masses must be a 1-D array of length n >= 1, got shape {m.shape}")
    n = m.size
    m = as_positive_vector(m, n, "masses")
    length = as_positive_vector(lengths, n, "lengths")
    lc = (
        length / 2
        if com_distances is None
        else as_float_array(com_distances, "com_distances", finite=False)
    )
    if lc.ndim == 0:
        lc = np.full(n, float(lc))
    if lc.shape != (n,) or not np.all(np.isfinite(lc)):
        raise ValueError(f"com_distances must be finite with length {n}, got {lc}")
    if np.any(lc < 0) or np.any(lc > length):
        raise ValueError(
            f"com_distances must lie on the links, 0 <= com_distances <= lengths; "
            f"got com_distances={lc}, lengths={length}"
        )
    inertia = (
        m * length**2 / 12 if inertias is None else as_positive_vector(inertias, n, "inertias")
    )
    return m, length, lc, inertia


def planar_arm(
    masses: Any,
    lengths: Any,
    com_distances: Any = None,
    inertias: Any = None,
    *,
    gravity: float = STANDARD_GRAVITY,
    stiffness: Any = 1.0e4,
    motor_inertia: Any = 0.1,
    name: str | None = None,
) -> FlexibleJointRobot:
    """A planar n-link flexible-joint arm with revolute joints.

    Joint angles are relative, ``q[0]`` from the downward vertical; gravity
    acts in the plane.  ``n`` is the length of ``masses``.

    Parameters
    ----------
    masses : array_like, shape (n,)
        Link masses (kg), positive.
    lengths : float or array_like, shape (n,)
        Link lengths, joint to joint (m), positive.
    com_distances : float or array_like, shape (n,), optional
        Distance of each link's centre of mass from its proximal joint (m),
        ``0 <= com_distances <= lengths``; default ``lengths / 2``.
    inertias : float or array_like, shape (n,), optional
        Inertia of each link about its centre of mass, perpendicular to the
        plane (kg m^2), positive; default ``m l^2 / 12`` (slender rod).
    gravity : float
        Gravitational acceleration (m/s^2), non-negative and finite.
    stiffness : float or array_like, shape (n,)
        Joint stiffness ``K`` (N m/rad).
    motor_inertia : float or array_like, shape (n,)
        Motor inertia ``J`` (kg m^2).
    name : str, optional
        Display name.

    Returns
    -------
    FlexibleJointRobot

    Notes
    -----
    For ``n`` in {2, 3} the generated code shipped with fjctl is used; other
    ``n`` are derived with SymPy on first use and cached.
    """
    m, length, lc, inertia = _link_parameters(masses, lengths, com_distances, inertias)
    g = as_float(gravity, "gravity", nonnegative=True)
    if name is not None and not isinstance(name, str):
        raise TypeError(f"name must be a string or None, got {type(name).__name__}")
    n = m.size
    module_name = f"planar_{n}"
    if module_name in BUILTIN_MODELS:
        module = load_generated(module_name)
    else:

        def build() -> Any:
            from .symbolic import planar_arm_symbolic

            return planar_arm_symbolic(n)

        module = load_or_derive(module_name, planar_spec(n), build)
    params = np.concatenate([m, length, lc, inertia, [g]])
    stiffness = as_positive_vector(stiffness, n, "stiffness")
    motor_inertia = as_positive_vector(motor_inertia, n, "motor_inertia")
    return FlexibleJointRobot(
        module, stiffness, motor_inertia, params, name=name or f"planar {n}-link arm"
    )


def three_link_arm() -> FlexibleJointRobot:
    """A realistic planar three-link flexible-joint arm in a vertical plane.

    Links are uniform solid aluminium bars (density 2700 kg/m^3) of lengths
    0.45, 0.35, 0.25 m and square sections 50, 40, 30 mm, so
    ``m = rho a^2 l`` = 3.04, 1.51, 0.61 kg, ``lc = l/2`` and
    ``I = m (l^2 + a^2) / 12`` about the centre of mass.  Joint stiffness
    ``K = 1e4`` N m/rad, the order of a harmonic-drive joint and of the
    paper's Remark 2.  Motor inertias are reflected rotor inertias
    ``J = N^2 J_m`` for a gear ratio ``N = 50`` and rotor inertias 3e-5,
    2e-5, 1e-5 kg m^2: ``J = 0.075, 0.05, 0.025`` kg m^2.

    Returns
    -------
    FlexibleJointRobot
    """
    rho = 2700.0
    lengths = np.array([0.45, 0.35, 0.25])
    sections = np.array([0.05, 0.04, 0.03])
    masses = rho * sections**2 * lengths
    inertias = masses * (lengths**2 + sections**2) / 12
    return planar_arm(
        masses,
        lengths,
        lengths / 2,
        inertias,
        stiffness=1.0e4,
        motor_inertia=50.0**2 * np.array([3e-5, 2e-5, 1e-5]),
        name="three_link_arm",
    )


def custom_robot(
    M: Any,
    G: Any,
    q: Sequence[Any],
    dq: Sequence[Any],
    C: Any = None,
    *,
    K: Any,
    J: Any,
    parameters: Mapping[Any, float] | None = None,
    name: str = "custom",
) -> FlexibleJointRobot:
    """A flexible-joint robot from your own symbolic ``M``, ``G`` (and ``C``).

    Parameters
    ----------
    M, G, C : sympy matrices
        As in :func:`fjctl.symbolic.custom_arm` (``C`` from the Christoffel
        symbols of ``M`` if omitted): SymPy matrices, or nested lists of
        SymPy expressions and numbers.  Text is never parsed: a string
        entry raises TypeError (SymPy's parsers would run it as code).
    q, dq : sequence of sympy.Symbol
        The coordinates used in ``M``, ``C``, ``G``.
    K, J : float or array_like, shape (n,)
        Joint stiffness and motor inertia.
    parameters : mapping of sympy.Symbol to float, optional
        Values of the free parameters of ``M``, ``C``, ``G``.
    name : str
        A Python identifier; cached code is keyed by it and the inputs hash.

    Returns
    -------
    FlexibleJointRobot

    Raises
    ------
    TypeError
        For strings or other non-SymPy, non-numeric entries, symbols that
        are not ``sympy.Symbol``, or non-numeric parameter values.
    ValueError
        For wrong shapes, an asymmetric ``M``, unknown free symbols, or an
        ``M(q)`` that is not positive definite at the sampled configurations
        (see :class:`fjctl.robot.FlexibleJointRobot`).
    """
    import sympy as sp

    from .symbolic import custom_arm

    if parameters is None:
        parameters = {}
    if not isinstance(parameters, Mapping):
        raise TypeError(
            "parameters must be a mapping of sympy.Symbol to float, got "
            f"{type(parameters).__name__}"
        )
    params: dict[Any, float] = {}
    for sym, value in parameters.items():
        if not isinstance(sym, sp.Symbol):
            # A string key would reach SymPy's parser (which evaluates text).
            raise TypeError(f"parameters keys must be sympy.Symbol objects, got {sym!r}")
        if isinstance(value, sp.Basic) and value.is_number and value.is_real:
            value = float(value)  # a SymPy constant such as sympy.pi
        params[sym] = as_float(value, f"parameters[{sym}]")
    arm = custom_arm(M, G, q, dq, C, name=name, parameters=tuple(params))
    # Joint parameters are checked before the (slow) code generation.
    as_positive_vector(K, arm.n, "K")
    as_positive_vector(J, arm.n, "J")
    module = derive_and_load(arm)
    return FlexibleJointRobot(module, K, J, list(params.values()), name=name)
