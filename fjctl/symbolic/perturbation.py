"""Singular-perturbation decomposition of Section 2, symbolically.

With ``Z = K (q - theta)`` the full model reads (4)-(5).  Setting ``mu -> 0``
gives the slow manifold ``Z = h_s`` of (11) and the slow subsystem (12);
the deviation ``eta = Z - h_s`` of (13) obeys the fast subsystem (15).

Note on (14)-(15): the paper prints first derivatives ``mu dh_s/dt`` and
``mu deta/dt``; comparing with (5) and (29) they are second derivatives,
``mu d^2 h_s/dt^2`` and ``mu d^2 eta/dt^2``.  The right-hand side of (14)
vanishes identically by (11), which is why subtracting (14) from (5) leaves
(15) with no slow terms.
"""

from __future__ import annotations

import sympy as sp

from .flexible import FlexibleJointModel
from .mechanics import sympy_matrix

__all__ = [
    "elastic_rhs",
    "fast_subsystem_rhs",
    "slow_manifold",
    "slow_subsystem_acceleration",
]


def _check_model(model: object) -> None:
    if not isinstance(model, FlexibleJointModel):
        raise TypeError(f"model must be a FlexibleJointModel, got {type(model).__name__}")


def _column(value: object, n: int, name: str) -> sp.Matrix:
    """A user vector as an ``(n, 1)`` SymPy column, never parsing text."""
    col = sympy_matrix(value, name)
    if col.shape not in ((n, 1), (1, n)):
        raise ValueError(f"{name} must have length {n}, got shape {col.shape}")
    return col.reshape(n, 1)


def _u_s(model: FlexibleJointModel) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"u_s0:{model.n}", real=True))


def _u_f(model: FlexibleJointModel) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"u_f0:{model.n}", real=True))


def _eta(model: FlexibleJointModel) -> sp.Matrix:
    return sp.Matrix(sp.symbols(f"eta0:{model.n}", real=True))


def slow_manifold(model: FlexibleJointModel, u_s: sp.Matrix | None = None) -> sp.Matrix:
    """``h_s`` of (11): ``-(M^{-1} + J^{-1})^{-1} [M^{-1} (C dq + G) + J^{-1} u_s]``.

    Parameters
    ----------
    model : FlexibleJointModel
    u_s : sympy.Matrix, shape (n, 1), optional
        Slow control; symbols ``u_s0..`` by default.

    Returns
    -------
    sympy.Matrix, shape (n, 1)
        In ``q``, ``dq``, ``u_s`` and the parameters.
    """
    _check_model(model)
    arm = model.arm
    u_s = _u_s(model) if u_s is None else _column(u_s, model.n, "u_s")
    Minv = arm.M.inv()
    Jinv = model.J.inv()
    A = Minv + Jinv
    return -A.LUsolve(Minv * (arm.C * model.dq + arm.G) + Jinv * u_s)


def slow_subsystem_acceleration(model: FlexibleJointModel) -> tuple[sp.Matrix, sp.Matrix]:
    """Link acceleration on the slow manifold, two ways.

    Parameters
    ----------
    model : FlexibleJointModel

    Returns
    -------
    from_10_11 : sympy.Matrix
        ``ddq = -M^{-1} (C dq + G + h_s)`` of (10) with ``h_s`` of (11).
    from_12 : sympy.Matrix
        ``ddq = (M + J)^{-1} (u_s - C dq - G)`` of (12).

    Their difference simplifies to zero (for any invertible ``J``; see
    ``tests/test_symbolic.py``).
    """
    _check_model(model)
    arm = model.arm
    h_s = slow_manifold(model)
    from_10_11 = -arm.M.LUsolve(arm.C * model.dq + arm.G + h_s)
    from_12 = (arm.M + model.J).LUsolve(_u_s(model) - arm.C * model.dq - arm.G)
    return from_10_11, from_12


def elastic_rhs(model: FlexibleJointModel, Z: sp.Matrix, u: sp.Matrix) -> sp.Matrix:
    """Right-hand side of (5): ``mu ddZ = -(M^{-1}+J^{-1}) Z - M^{-1}(C dq + G) - J^{-1} u``.

    Parameters
    ----------
    model : FlexibleJointModel
    Z, u : sympy.Matrix, shape (n, 1)
        Elastic torque and motor torque.

    Returns
    -------
    sympy.Matrix, shape (n, 1)
    """
    _check_model(model)
    Z, u = _column(Z, model.n, "Z"), _column(u, model.n, "u")
    arm = model.arm
    Minv = arm.M.inv()
    Jinv = model.J.inv()
    return -(Minv + Jinv) * Z - Minv * (arm.C * model.dq + arm.G) - Jinv * u


def fast_subsystem_rhs(model: FlexibleJointModel) -> tuple[sp.Matrix, sp.Matrix]:
    """The fast subsystem (15) and the exact elastic dynamics it approximates.

    Parameters
    ----------
    model : FlexibleJointModel

    Returns
    -------
    exact : sympy.Matrix
        ``mu ddZ`` of (5) evaluated at ``Z = h_s + eta``, ``u = u_s + u_f``,
        minus the right-hand side of (14) (which is identically zero).
    fast : sympy.Matrix
        ``-(M^{-1} + J^{-1}) eta - J^{-1} u_f`` of (15).

    ``exact - fast`` simplifies to zero; the neglected term of the exact
    ``mu d^2 eta/dt^2`` is ``-mu d^2 h_s/dt^2``, of order ``mu``.
    """
    _check_model(model)
    h_s = slow_manifold(model)
    eta, u_s, u_f = _eta(model), _u_s(model), _u_f(model)
    exact = elastic_rhs(model, h_s + eta, u_s + u_f) - elastic_rhs(model, h_s, u_s)
    Minv = model.arm.M.inv()
    fast = -(Minv + model.J.inv()) * eta - model.J.inv() * u_f
    return exact, fast
