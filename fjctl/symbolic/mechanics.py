"""Rigid-link dynamics of serial arms, derived symbolically.

The link side of the flexible-joint model (1) is the rigid-arm dynamics
``M(q) ddq + C(q, dq) dq + G(q)``.  This module builds ``M``, ``C`` and ``G``
either from the Lagrangian of a planar n-link arm with revolute joints, or
from matrices a user supplies, and wraps them in :class:`SymbolicArm`.

``C`` is always formed from the Christoffel symbols of ``M`` when it is
derived, so that ``dM/dt - 2 C`` is skew-symmetric (the passivity property
that every controller in the paper relies on).
"""

from __future__ import annotations

import hashlib
import keyword
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
import sympy as sp

from .._specs import planar_spec

__all__ = [
    "SymbolicArm",
    "christoffel_coriolis",
    "custom_arm",
    "gravity_from_potential",
    "planar_arm_symbolic",
    "potential_from_gravity",
    "sympy_matrix",
]


def _state_symbols(n: int) -> tuple[tuple[sp.Symbol, ...], tuple[sp.Symbol, ...]]:
    q = sp.symbols(f"q0:{n}", real=True)
    dq = sp.symbols(f"dq0:{n}", real=True)
    return tuple(q), tuple(dq)


def _sympy_entry(value: Any, name: str) -> sp.Expr:
    """One matrix entry as a SymPy expression, without evaluating any text.

    Only SymPy expressions and real numbers are accepted.  A string is
    refused: ``sympy.Matrix``, ``sympify`` and ``parse_expr`` evaluate text
    as Python code, so a string entry could run arbitrary commands.
    """
    if isinstance(value, (str, bytes)):
        raise TypeError(
            f"{name} entries must be SymPy expressions or numbers, got the string {value!r}; "
            "build expressions from symbols instead (for example "
            "q0 = sympy.Symbol('q0'); M = sympy.Matrix([[1 + sympy.cos(q0)]]))"
        )
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} entries must be SymPy expressions or numbers, got a boolean")
    if isinstance(value, sp.Basic):
        if not isinstance(value, sp.Expr):
            raise TypeError(
                f"{name} entries must be SymPy expressions, got {type(value).__name__} {value}"
            )
        if value.has(sp.I) or value.has(sp.zoo) or value.has(sp.nan) or value.has(sp.oo):
            raise ValueError(f"{name} entries must be real and finite, got {value}")
        return value
    if isinstance(value, (numbers.Integral, np.integer)):
        return sp.Integer(int(value))
    if isinstance(value, Fraction):
        return sp.Rational(value.numerator, value.denominator)
    if isinstance(value, (numbers.Real, np.floating)):
        if not np.isfinite(float(value)):
            raise ValueError(f"{name} entries must be finite, got {value!r}")
        return sp.Float(float(value))
    raise TypeError(
        f"{name} entries must be SymPy expressions or real numbers, got {type(value).__name__}"
    )


def sympy_matrix(value: Any, name: str) -> sp.Matrix:
    """A SymPy matrix from SymPy objects and numbers only (no text is parsed).

    Accepts a SymPy matrix, a SymPy expression or number (a 1 x 1 matrix),
    or a (nested) list, tuple or numpy array of them, at most two levels
    deep.  Every entry is checked before SymPy sees it, so ``sympy.Matrix``
    only ever receives SymPy objects.

    Parameters
    ----------
    value : sympy.MatrixBase, sympy.Expr, number, or nested sequence of them
        The matrix entries; strings are refused.
    name : str
        Name of the argument in error messages.

    Returns
    -------
    sympy.Matrix

    Raises
    ------
    TypeError
        For text or an entry that is neither a SymPy object nor a number.
    ValueError
        For more than two levels of nesting or ragged rows.
    """
    if isinstance(value, sp.MatrixBase):
        rows = [[value[i, j] for j in range(value.cols)] for i in range(value.rows)]
    elif isinstance(value, (str, bytes)):
        raise TypeError(
            f"{name} must be a SymPy matrix or a nested list of SymPy expressions and numbers, "
            f"got the string {value!r}; text is never parsed (it would be evaluated)"
        )
    elif isinstance(value, np.ndarray):
        if value.ndim > 2:
            raise ValueError(f"{name} must have at most 2 dimensions, got shape {value.shape}")
        rows = value.reshape(value.shape[0] if value.ndim else 1, -1).tolist()
    elif isinstance(value, (list, tuple)):
        if all(isinstance(r, (list, tuple, np.ndarray)) for r in value) and value:
            rows = [list(r) for r in value]
        elif any(isinstance(r, (list, tuple, np.ndarray, sp.MatrixBase)) for r in value):
            raise ValueError(f"{name} must be a rectangular nested list")
        else:
            rows = [[r] for r in value]
    else:
        rows = [[value]]
    if not rows or any(len(r) != len(rows[0]) for r in rows) or not rows[0]:
        raise ValueError(f"{name} must be a non-empty rectangular matrix")
    for r in rows:
        for entry in r:
            if isinstance(entry, (list, tuple, np.ndarray, sp.MatrixBase)):
                raise ValueError(f"{name} must have at most 2 dimensions")
    return sp.Matrix([[_sympy_entry(e, name) for e in r] for r in rows])


def _symbol_tuple(value: Any, name: str) -> tuple[sp.Symbol, ...]:
    """A tuple of distinct ``sympy.Symbol`` (strings refused: SymPy would parse them)."""
    if isinstance(value, (str, bytes, sp.Basic)) or not isinstance(value, (Sequence, np.ndarray)):
        raise TypeError(
            f"{name} must be a sequence of sympy.Symbol, got {type(value).__name__} {value!r}"
        )
    out = tuple(value)
    for s in out:
        if not isinstance(s, sp.Symbol):
            raise TypeError(
                f"{name} must contain sympy.Symbol objects (for example sympy.symbols('q0:2')), "
                f"got {type(s).__name__} {s!r}"
            )
    if len(set(out)) != len(out):
        raise ValueError(f"{name} must not repeat a symbol, got {out}")
    return out


def _check_identifier(value: Any, name: str) -> str:
    if not isinstance(value, str):
        raise TypeError(f"{name} must be a string, got {type(value).__name__}")
    if not value.isidentifier() or keyword.iskeyword(value):
        raise ValueError(f"{name} must be a Python identifier, got {value!r}")
    return value


@dataclass(frozen=True)
class SymbolicArm:
    """Symbolic rigid-link dynamics ``M(q) ddq + C(q, dq) dq + G(q)``.

    Parameters
    ----------
    name : str
        Identifier of the model (used for generated module names).
    q, dq : tuple of sympy.Symbol, length n
        Link positions and velocities.
    M : sympy.Matrix, shape (n, n)
        Inertia matrix of (1).
    C : sympy.Matrix, shape (n, n)
        Centripetal-Coriolis matrix of (1).
    G : sympy.Matrix, shape (n, 1)
        Gravity torque of (1).
    V : sympy.Expr or None
        Potential energy with ``G = dV/dq``; ``None`` if ``G`` is not a gradient.
    parameters : tuple of sympy.Symbol
        Physical parameters left symbolic (they become the ``p`` vector of the
        generated code, in this order).
    defaults : dict
        Default numeric values of ``parameters`` (may be empty).
    spec : str
        Canonical text of the derivation's inputs; hashed into generated headers.
    """

    name: str
    q: tuple[sp.Symbol, ...]
    dq: tuple[sp.Symbol, ...]
    M: sp.Matrix
    C: sp.Matrix
    G: sp.Matrix
    V: sp.Expr | None
    parameters: tuple[sp.Symbol, ...] = ()
    defaults: Mapping[str, float] = field(default_factory=dict)
    spec: str = ""

    @property
    def n(self) -> int:
        """Number of links."""
        return len(self.q)

    def inputs_hash(self) -> str:
        """SHA-256 of the derivation's inputs (the ``spec`` text)."""
        return hashlib.sha256(self.spec.encode()).hexdigest()

    def kinetic_energy(self) -> sp.Expr:
        """Link kinetic energy ``dq^T M dq / 2``."""
        dq = sp.Matrix(self.dq)
        return sp.expand((dq.T * self.M * dq)[0, 0] / 2)


def christoffel_coriolis(
    M: sp.Matrix, q: Sequence[sp.Symbol], dq: Sequence[sp.Symbol]
) -> sp.Matrix:
    """Coriolis matrix from the Christoffel symbols of the first kind.

    ``C_kj = sum_i c_ijk dq_i`` with
    ``c_ijk = (dM_kj/dq_i + dM_ki/dq_j - dM_ij/dq_k) / 2``; with this choice
    ``dM/dt - 2 C`` is skew-symmetric.

    Parameters
    ----------
    M : sympy.Matrix, shape (n, n)
        Symmetric inertia matrix.
    q, dq : sequence of sympy.Symbol, length n
        Generalised coordinates and their rates.

    Returns
    -------
    sympy.Matrix, shape (n, n)
    """
    q, dq = _symbol_tuple(q, "q"), _symbol_tuple(dq, "dq")
    M = sympy_matrix(M, "M")
    n = len(q)
    if M.shape != (n, n) or len(dq) != n:
        raise ValueError(f"M must be {n} x {n} and dq of length {n} for {n} coordinates q")
    C = sp.zeros(n, n)
    for k in range(n):
        for j in range(n):
            acc = sp.S.Zero
            for i in range(n):
                c_ijk = (
                    sp.diff(M[k, j], q[i]) + sp.diff(M[k, i], q[j]) - sp.diff(M[i, j], q[k])
                ) / 2
                acc += c_ijk * dq[i]
            # expand, not simplify: exact, and cheap enough for n = 6
            C[k, j] = sp.expand(acc)
    return C


def gravity_from_potential(V: sp.Expr, q: Sequence[sp.Symbol]) -> sp.Matrix:
    """Gravity torque ``G = dV/dq`` of (1) as a column vector.

    Parameters
    ----------
    V : sympy.Expr
        Potential energy ``V(q)``.
    q : sequence of sympy.Symbol
        Joint coordinates.

    Returns
    -------
    sympy.Matrix, shape (n, 1)
        ``G[i] = dV/dq[i]``.
    """
    q = _symbol_tuple(q, "q")
    V = _sympy_entry(V, "V")
    return sp.Matrix([sp.diff(V, qi) for qi in q])


def potential_from_gravity(G: sp.Matrix, q: Sequence[sp.Symbol]) -> sp.Expr | None:
    """Potential ``V`` with ``dV/dq = G`` and ``V(0) = 0``, or ``None``.

    ``G`` is a gradient exactly when its Jacobian is symmetric; then
    ``V(q) = int_0^1 G(s q) . q ds`` (the line integral along the ray).

    Parameters
    ----------
    G : sympy.Matrix, shape (n, 1)
        Gravity torque of (1) as a function of ``q``.
    q : sequence of sympy.Symbol
        Joint coordinates.

    Returns
    -------
    sympy.Expr or None
        The potential, or None when ``G`` is not a gradient (its Jacobian
        is not symmetric) or SymPy cannot integrate it in closed form.
    """
    q = _symbol_tuple(q, "q")
    G = sympy_matrix(G, "G")
    n = len(q)
    if G.shape not in ((n, 1), (1, n)):
        raise ValueError(f"G must have length {n}, got shape {G.shape}")
    G = G.reshape(n, 1)
    jac = G.jacobian(sp.Matrix(q))
    for i in range(n):
        for j in range(i + 1, n):
            if sp.simplify(jac[i, j] - jac[j, i]) != 0:
                return None
    s = sp.Symbol("s_line", real=True)
    ray = {qi: s * qi for qi in q}
    integrand = sum((G[i].subs(ray, simultaneous=True) * q[i] for i in range(n)), sp.S.Zero)
    V = sp.integrate(sp.expand(integrand), (s, 0, 1), conds="none")
    V = sp.simplify(V)
    if any(isinstance(a, sp.Integral) for a in sp.preorder_traversal(V)):
        return None
    return V


def planar_arm_symbolic(n: int) -> SymbolicArm:
    """Lagrangian model of a planar n-link arm with revolute joints.

    Link ``i`` has mass ``m_i``, length ``l_i``, centre of mass at distance
    ``lc_i`` from joint ``i`` along the link, and inertia ``I_i`` about its
    centre of mass (perpendicular to the plane).  Joint angles are relative;
    ``q_0`` is measured from the downward vertical, and gravity ``g`` acts
    in the plane (so the hanging configuration ``q = 0`` is the minimum of
    the potential, the convention of the paper's Section 7 where
    ``G_1 = 79.38 sin q_1 + ...``).

    Parameters
    ----------
    n : int
        Number of links, ``n >= 1``.

    Returns
    -------
    SymbolicArm
        With parameters ``(m0.., l0.., lc0.., I0.., g)`` in that order.
    """
    if not isinstance(n, int) or isinstance(n, bool) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    q, dq = _state_symbols(n)
    m = sp.symbols(f"m0:{n}", positive=True)
    ln = sp.symbols(f"l0:{n}", positive=True)
    lc = sp.symbols(f"lc0:{n}", positive=True)
    inertia = sp.symbols(f"I0:{n}", positive=True)
    g = sp.Symbol("g", positive=True)

    # Kinetic energy written with cos(phi_a - phi_b) = cos(q_{b+1} + ... + q_a)
    # directly, where phi_a = q_0 + ... + q_a is the absolute angle of link a.
    # This is the Lagrangian T exactly, and it needs no trigonometric
    # simplification (which dominates the cost of a naive derivation).
    omega = [sum(dq[: a + 1], sp.S.Zero) for a in range(n)]

    def cos_rel(a: int, b: int) -> sp.Expr:
        lo, hi = min(a, b), max(a, b)
        return sp.cos(sum(q[lo + 1 : hi + 1], sp.S.Zero))

    T = sp.S.Zero
    V = sp.S.Zero
    for k in range(n):
        radii = [ln[a] for a in range(k)] + [lc[k]]
        v2 = sum(
            (
                radii[a] * radii[b] * cos_rel(a, b) * omega[a] * omega[b]
                for a in range(k + 1)
                for b in range(k + 1)
            ),
            sp.S.Zero,
        )
        T += (m[k] * v2 + inertia[k] * omega[k] ** 2) / 2
        height = -sum(
            (radii[a] * sp.cos(sum(q[: a + 1], sp.S.Zero)) for a in range(k + 1)), sp.S.Zero
        )
        V += m[k] * g * height

    M = sp.hessian(T, dq).applyfunc(sp.expand)
    C = christoffel_coriolis(M, q, dq)
    G = gravity_from_potential(V, q).applyfunc(sp.expand)
    params = (*m, *ln, *lc, *inertia, g)
    spec = planar_spec(n)
    return SymbolicArm(
        name=f"planar_{n}",
        q=q,
        dq=dq,
        M=M,
        C=C,
        G=G,
        V=sp.expand(V),
        parameters=params,
        spec=spec,
    )


def custom_arm(
    M,
    G,
    q: Sequence[sp.Symbol],
    dq: Sequence[sp.Symbol],
    C=None,
    *,
    name: str = "custom",
    parameters: Sequence[sp.Symbol] = (),
    defaults: Mapping[str, float] | None = None,
) -> SymbolicArm:
    """A model from user-supplied symbolic ``M``, ``G`` and (optionally) ``C``.

    Parameters
    ----------
    M : sympy.Matrix or nested sequence, shape (n, n)
        Symmetric inertia matrix in ``q`` (and ``parameters``): a SymPy
        matrix, or nested lists/tuples/arrays of SymPy expressions and real
        numbers.  Strings are refused (TypeError): SymPy's text parsers
        evaluate their input as Python code.
    G : sympy.Matrix or sequence, length n
        Gravity torque in ``q``, of the same kinds as ``M``.
    q, dq : sequence of sympy.Symbol, length n
        The coordinates and rates used in ``M``, ``C``, ``G``.  They are
        renamed to the canonical ``q0.., dq0..`` internally.
    C : sympy.Matrix or nested sequence, shape (n, n), optional
        Coriolis matrix, of the same kinds as ``M``; derived from the
        Christoffel symbols of ``M`` if omitted.  A given ``C`` is used as
        is (the printed model of the paper's Section 7 is built this way).
    name : str
        A Python identifier naming the model.
    parameters : sequence of sympy.Symbol
        Symbols (other than ``q``, ``dq``) left free; they form ``p``.
    defaults : mapping, optional
        Default values of the parameters, by symbol name.

    Returns
    -------
    SymbolicArm

    Raises
    ------
    TypeError
        For entries that are not SymPy expressions or real numbers -- in
        particular strings, which are never parsed (SymPy's parsers evaluate
        text as Python code) -- and for ``q``, ``dq``, ``parameters`` that
        are not ``sympy.Symbol`` objects.
    ValueError
        For non-square or non-symmetric ``M``, wrong shapes, or free symbols
        other than ``q``, ``dq`` and ``parameters``.
    """
    # Every user input is checked for type before SymPy sees it: strings
    # are never passed on, because sympy.Matrix, sympify and subs would
    # evaluate them as Python code.
    _check_identifier(name, "name")
    q_in, dq_in = _symbol_tuple(q, "q"), _symbol_tuple(dq, "dq")
    n = len(q_in)
    if n < 1 or len(dq_in) != n:
        raise ValueError(
            f"q and dq must be sequences of the same length >= 1, got {n} and {len(dq_in)}"
        )
    if set(q_in) & set(dq_in):
        raise ValueError("q and dq must be different symbols")
    params_in = _symbol_tuple(parameters, "parameters")
    if set(params_in) & (set(q_in) | set(dq_in)):
        raise ValueError("parameters must not include symbols of q or dq")
    if defaults is not None:
        if not isinstance(defaults, Mapping):
            raise TypeError(f"defaults must be a mapping, got {type(defaults).__name__}")
        for key, val in defaults.items():
            if not isinstance(key, str):
                raise TypeError(f"defaults keys must be parameter names (str), got {key!r}")
            if isinstance(val, (bool, np.bool_)) or not isinstance(val, numbers.Real):
                raise TypeError(f"defaults[{key!r}] must be a real number, got {val!r}")
    Mm = sympy_matrix(M, "M")
    G_raw = sympy_matrix(G, "G")
    Gm = G_raw.reshape(n, 1) if G_raw.shape in ((n, 1), (1, n)) else None
    if Mm.shape != (n, n):
        raise ValueError(f"M must have shape ({n}, {n}), got {Mm.shape}")
    if Gm is None:
        raise ValueError(f"G must have length {n}, got shape {G_raw.shape}")
    qc, dqc = _state_symbols(n)
    rename = {**dict(zip(q_in, qc, strict=True)), **dict(zip(dq_in, dqc, strict=True))}
    Mm = Mm.subs(rename, simultaneous=True)
    Gm = Gm.subs(rename, simultaneous=True)
    if any(sp.simplify(Mm[i, j] - Mm[j, i]) != 0 for i in range(n) for j in range(i + 1, n)):
        raise ValueError("M must be symmetric")
    if C is None:
        Cm = christoffel_coriolis(Mm, qc, dqc)
    else:
        Cm = sympy_matrix(C, "C")
        if Cm.shape != (n, n):
            raise ValueError(f"C must have shape ({n}, {n}), got {Cm.shape}")
        Cm = Cm.subs(rename, simultaneous=True)
    params = params_in
    allowed = set(qc) | set(dqc) | set(params)
    for label, mat in (("M", Mm), ("C", Cm), ("G", Gm)):
        extra = mat.free_symbols - allowed
        if extra:
            names = ", ".join(sorted(str(s) for s in extra))
            raise ValueError(f"{label} has free symbols not in q, dq or parameters: {names}")
    if Mm.free_symbols & set(dqc) or Gm.free_symbols & set(dqc):
        raise ValueError("M and G must not depend on dq")
    V = potential_from_gravity(Gm, qc)
    spec = (
        f"custom-arm;name={name};n={n};params={[str(p) for p in params]};"
        f"M={sp.srepr(Mm)};C={sp.srepr(Cm) if C is not None else 'christoffel'};G={sp.srepr(Gm)}"
    )
    return SymbolicArm(
        name=name,
        q=qc,
        dq=dqc,
        M=Mm,
        C=Cm,
        G=Gm,
        V=V,
        parameters=params,
        defaults=dict(defaults or {}),
        spec=spec,
    )
