r"""Straight-line programs for the rigid dynamics of a serial arm: RNEA and what follows from it.

A 7-joint arm's inverse dynamics built as one SymPy expression tree and
handed to ``cse`` does not finish; built as the recursive Newton-Euler
algorithm (RNEA), link by link, with one new symbol for every vector
component at every link, it is a few hundred assignments.  This module
builds that program (:func:`inverse_dynamics`) for a :class:`SerialChain`
of revolute joints with numeric geometry and inertias, and derives from it,
as programs too,

* ``G(q) = tau(q, 0, 0)``, ``M(q) e_j = tau(q, 0, e_j) - G(q)``,
  ``C(q, dq) dq = tau(q, dq, 0) - G(q)`` (:func:`specialize`);
* the partial derivatives of these by forward-mode differentiation of the
  straight-line code, one tangent symbol per temporary (:func:`tangent`),
  exact to rounding;
* the Coriolis matrix ``C = 1/2 d(C dq)/d(dq)``: ``C dq`` is a quadratic
  form in ``dq``, and half its Jacobian is the matrix of the Christoffel
  symbols of the first kind, for which ``dM/dt - 2 C`` is skew-symmetric
  (SMC+DO's momentum observer needs ``C^T dq``, so the matrix itself, not
  only ``C dq``, is provided);
* the potential ``V(q) = -sum_i m_i g^T r_ci(q)`` from the forward
  kinematics of the centres of mass.

The recursion, in the frame of each joint (``R_i`` the rotation of frame
``i`` in frame ``i - 1``, ``p_i`` its origin, ``z_i`` the joint axis, ``c_i``
the centre of mass, ``I_i`` the inertia about it):

.. math::

    \omega_i = R_i^T \omega_{i-1} + z_i \dot q_i, \quad
    \dot\omega_i = R_i^T \dot\omega_{i-1} + z_i \ddot q_i
        + (R_i^T \omega_{i-1}) \times z_i \dot q_i,

    a_i = R_i^T (a_{i-1} + \dot\omega_{i-1} \times p_i
        + \omega_{i-1} \times (\omega_{i-1} \times p_i)), \quad a_0 = -g,

    f_i = m_i (a_i + \dot\omega_i \times c_i + \omega_i \times (\omega_i \times c_i))
        + R_{i+1} f_{i+1},

    n_i = I_i \dot\omega_i + \omega_i \times I_i \omega_i + c_i \times m_i a_{ci}
        + R_{i+1} n_{i+1} + p_{i+1} \times R_{i+1} f_{i+1}, \quad
    \tau_i = z_i^T n_i.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import sympy as sp

__all__ = ["ChainLink", "Program", "ProgramArm", "SerialChain", "chain_arm",
           "inverse_dynamics", "live", "merge", "potential_energy", "specialize", "tangent"]


@dataclass(frozen=True)
class ChainLink:
    """One revolute joint of a serial chain and the rigid body it moves.

    Attributes
    ----------
    name : str
        The joint's name.
    rotation : ndarray, shape (3, 3)
        Orientation of the joint's frame in its parent's (at ``q = 0``).
    translation : ndarray, shape (3,)
        Origin of the joint's frame in its parent's (m).
    axis : ndarray, shape (3,)
        Unit joint axis, in the joint's frame.
    mass : float
        Mass of the body (kg), with the bodies fixed to it.
    com : ndarray, shape (3,)
        Its centre of mass in the joint's frame (m).
    inertia : ndarray, shape (3, 3)
        Its rotational inertia about the centre of mass, in the joint's frame (kg m^2).
    """

    name: str
    rotation: np.ndarray
    translation: np.ndarray
    axis: np.ndarray
    mass: float
    com: np.ndarray
    inertia: np.ndarray


@dataclass(frozen=True)
class SerialChain:
    """A serial chain of revolute joints with numeric geometry and inertias.

    Attributes
    ----------
    name : str
    links : tuple of ChainLink
        From the base outwards.
    gravity : ndarray, shape (3,)
        Gravitational acceleration in the base frame (m/s^2).
    """

    name: str
    links: tuple[ChainLink, ...]
    gravity: np.ndarray

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.links)

    def spec(self) -> str:
        """Canonical text of the chain's numbers (hashed into the generated code's header)."""
        lines = [f"serial chain {self.name}", f"gravity {_numbers(self.gravity)}"]
        for link in self.links:
            lines.append(" ".join([
                f"joint {link.name}", f"R {_numbers(link.rotation)}",
                f"p {_numbers(link.translation)}", f"axis {_numbers(link.axis)}",
                f"m {float(link.mass).hex()}", f"c {_numbers(link.com)}",
                f"I {_numbers(link.inertia)}"]))
        return "\n".join(lines)


def _numbers(values: np.ndarray) -> str:
    return ",".join(float(v).hex() for v in np.asarray(values, dtype=float).ravel())


@dataclass
class Program:
    """A straight-line program: assignments in order, then outputs.

    Attributes
    ----------
    assignments : list of (sympy.Symbol, sympy.Expr)
        Each temporary, defined from the inputs and earlier temporaries.
    outputs : list of sympy.Expr
        The results, in terms of the same.
    """

    assignments: list[tuple[sp.Symbol, sp.Expr]] = field(default_factory=list)
    outputs: list[sp.Expr] = field(default_factory=list)


class _Builder:
    """Emits assignments with fresh temporaries; numbers and symbols stay inline."""

    def __init__(self, prefix: str) -> None:
        self.assignments: list[tuple[sp.Symbol, sp.Expr]] = []
        self._names = sp.numbered_symbols(prefix, real=True)

    def __call__(self, expr: sp.Expr) -> sp.Expr:
        expr = sp.sympify(expr)
        if expr.is_Number or expr.is_Symbol or (expr.is_Mul and len(expr.args) == 2
                                                 and expr.args[0] == -1
                                                 and expr.args[1].is_Symbol):
            return expr
        sym = next(self._names)
        self.assignments.append((sym, expr))
        return sym

    def vector(self, exprs: Iterable[sp.Expr]) -> list[sp.Expr]:
        return [self(e) for e in exprs]


def _matvec(m: Sequence[Sequence[sp.Expr]], v: Sequence[sp.Expr]) -> list[sp.Expr]:
    return [sum((m[r][c] * v[c] for c in range(3)), sp.Integer(0)) for r in range(3)]


def _matTvec(m: Sequence[Sequence[sp.Expr]], v: Sequence[sp.Expr]) -> list[sp.Expr]:
    return [sum((m[c][r] * v[c] for c in range(3)), sp.Integer(0)) for r in range(3)]


def _cross(a: Sequence[sp.Expr], b: Sequence[sp.Expr]) -> list[sp.Expr]:
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _const(values: np.ndarray) -> list:
    """Numbers as SymPy Floats, exact zeros and ones as integers (so products with them vanish)."""
    def one(v: float) -> sp.Expr:
        return sp.Integer(int(v)) if v in (0.0, 1.0, -1.0) else sp.Float(float(v), 17)
    arr = np.asarray(values, dtype=float)
    if arr.ndim == 1:
        return [one(v) for v in arr]
    return [[one(v) for v in row] for row in arr]


def _joint_rotation(build: _Builder, chain_link: ChainLink, c: sp.Expr,
                    s: sp.Expr) -> list[list[sp.Expr]]:
    """``R_i = R_placement Rot(axis, q_i)``, each entry a temporary (Rodrigues' formula)."""
    k = np.asarray(chain_link.axis, dtype=float)
    kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    kk = np.outer(k, k)
    # Rot = c I + s [k]x + (1 - c) k k^T
    rot = [[c * (1 if r == col else 0) + s * _const(kx)[r][col]
            + (1 - c) * _const(kk)[r][col] for col in range(3)] for r in range(3)]
    placement = _const(chain_link.rotation)
    return [[build(sp.expand(sum((placement[r][m] * rot[m][col] for m in range(3)),
                                 sp.Integer(0))))
             for col in range(3)] for r in range(3)]


def inverse_dynamics(chain: SerialChain, q: Sequence[sp.Symbol], dq: Sequence[sp.Expr],
                     ddq: Sequence[sp.Expr], prefix: str = "_r") -> Program:
    """``tau(q, dq, ddq) = M(q) ddq + C(q, dq) dq + G(q)`` of ``chain`` by RNEA.

    Parameters
    ----------
    chain : SerialChain
    q : sequence of sympy.Symbol
        Joint angles.
    dq, ddq : sequence of sympy expressions
        Joint velocities and accelerations (symbols, or numbers such as 0).
    prefix : str
        Names of the temporaries.

    Returns
    -------
    Program
        Outputs ``tau_0 ... tau_{n-1}``.
    """
    build = _Builder(prefix)
    n = chain.n
    zero = [sp.Integer(0)] * 3
    omega, domega = zero, zero
    accel = [build(-v) for v in _const(chain.gravity)]
    frames = []
    for i, link in enumerate(chain.links):
        c, s = build(sp.cos(q[i])), build(sp.sin(q[i]))
        R = _joint_rotation(build, link, c, s)
        p = _const(link.translation)
        z = _const(link.axis)
        omega_in = build.vector(_matTvec(R, omega))
        omega_i = build.vector(o + zi * dq[i] for o, zi in zip(omega_in, z, strict=True))
        spin = _cross(omega_in, [zi * dq[i] for zi in z])
        domega_i = build.vector(v + zi * ddq[i] + w for v, zi, w in
                                zip(_matTvec(R, domega), z, spin, strict=True))
        transport = [a + b + d for a, b, d in zip(accel, _cross(domega, p),
                                                 _cross(omega, _cross(omega, p)), strict=True)]
        accel_i = build.vector(_matTvec(R, transport))
        com = _const(link.com)
        a_com = build.vector(a + b + d for a, b, d in zip(
            accel_i, _cross(domega_i, com), _cross(omega_i, _cross(omega_i, com)), strict=True))
        force = build.vector(sp.Float(float(link.mass), 17) * a for a in a_com)
        inertia = _const(link.inertia)
        i_omega = build.vector(_matvec(inertia, omega_i))
        moment = build.vector(a + b for a, b in zip(_matvec(inertia, domega_i),
                                                    _cross(omega_i, i_omega), strict=True))
        frames.append((R, p, z, com, force, moment))
        omega, domega, accel = omega_i, domega_i, accel_i
    taus: list[sp.Expr] = [sp.Integer(0)] * n
    f_next, n_next = zero, zero
    R_next: list[list[sp.Expr]] | None = None
    p_next: list[sp.Expr] = zero
    for i in reversed(range(n)):
        R, p, z, com, force, moment = frames[i]
        if R_next is None:
            f_child, n_child = zero, zero
        else:
            f_child = build.vector(_matvec(R_next, f_next))
            n_child = build.vector(_matvec(R_next, n_next))
        f_i = build.vector(a + b for a, b in zip(force, f_child, strict=True))
        n_i = build.vector(a + b + c_ + d for a, b, c_, d in zip(
            moment, _cross(com, force), n_child, _cross(p_next, f_child), strict=True))
        taus[i] = build(sum((zi * ni for zi, ni in zip(z, n_i, strict=True)), sp.Integer(0)))
        f_next, n_next, R_next, p_next = f_i, n_i, R, p
    return Program(build.assignments, taus)


def potential_energy(chain: SerialChain, q: Sequence[sp.Symbol], prefix: str = "_v") -> Program:
    """``V(q) = -sum_i m_i g^T r_ci(q)`` with ``G = dV/dq`` (forward kinematics of the centres).

    Parameters
    ----------
    chain : SerialChain
    q : sequence of sympy.Symbol
    prefix : str

    Returns
    -------
    Program
        One output.
    """
    build = _Builder(prefix)
    rotation = _const(np.eye(3))
    origin = [sp.Integer(0)] * 3
    total: sp.Expr = sp.Integer(0)
    g = _const(chain.gravity)
    for i, link in enumerate(chain.links):
        c, s = build(sp.cos(q[i])), build(sp.sin(q[i]))
        R = _joint_rotation(build, link, c, s)
        origin = build.vector(o + d for o, d in zip(origin, _matvec(rotation, _const(
            link.translation)), strict=True))
        rotation = [[build(sum((rotation[r][m] * R[m][col] for m in range(3)), sp.Integer(0)))
                     for col in range(3)] for r in range(3)]
        centre = [o + d for o, d in zip(origin, _matvec(rotation, _const(link.com)),
                                        strict=True)]
        total = build(total - sp.Float(float(link.mass), 17)
                      * sum((gi * ci for gi, ci in zip(g, centre, strict=True)), sp.Integer(0)))
    return Program(build.assignments, [total])


def specialize(program: Program, values: Mapping[sp.Symbol, sp.Expr], prefix: str) -> Program:
    """``program`` with inputs replaced by ``values`` (numbers fold, zeros vanish).

    Parameters
    ----------
    program : Program
    values : mapping
        Input symbol to value (a number, or another symbol).
    prefix : str
        Names of the new temporaries.

    Returns
    -------
    Program
    """
    build = _Builder(prefix)
    env: dict[sp.Symbol, sp.Expr] = dict(values)
    for sym, expr in program.assignments:
        env[sym] = build(expr.xreplace(env))
    return Program(build.assignments, [sp.sympify(o).xreplace(env) for o in program.outputs])


def tangent(program: Program, wrt: sp.Symbol, prefix: str) -> Program:
    """Forward-mode derivative: ``program`` followed by the derivative of its outputs by ``wrt``.

    Each temporary ``s = e(x, ...)`` gets a tangent ``ds = sum_x de/dx dx``,
    one new symbol where it is not zero; inputs other than ``wrt`` have a
    zero tangent.

    Parameters
    ----------
    program : Program
    wrt : sympy.Symbol
        An input of the program.
    prefix : str
        Names of the tangent temporaries.

    Returns
    -------
    Program
        The original assignments, then the tangents; outputs ``d out / d wrt``.
    """
    build = _Builder(prefix)
    dot: dict[sp.Symbol, sp.Expr] = {wrt: sp.Integer(1)}

    def derivative(expr: sp.Expr) -> sp.Expr:
        total: sp.Expr = sp.Integer(0)
        for x in sp.sympify(expr).free_symbols:
            dx = dot.get(x)
            if dx is not None and dx != 0:
                total += sp.diff(expr, x) * dx
        return total

    for sym, expr in program.assignments:
        d = derivative(expr)
        if d != 0:
            dot[sym] = build(d)
    outputs = [derivative(o) for o in program.outputs]
    return Program(list(program.assignments) + build.assignments, outputs)


def merge(*programs: Program) -> list[tuple[sp.Symbol, sp.Expr]]:
    """The assignments of several programs, each temporary once (they share prefixes' names).

    Parameters
    ----------
    *programs : Program

    Returns
    -------
    list of (sympy.Symbol, sympy.Expr)
    """
    seen: set[sp.Symbol] = set()
    out = []
    for program in programs:
        for sym, expr in program.assignments:
            if sym not in seen:
                seen.add(sym)
                out.append((sym, expr))
    return out


def live(assignments: Sequence[tuple[sp.Symbol, sp.Expr]],
         outputs: Sequence[sp.Expr]) -> list[tuple[sp.Symbol, sp.Expr]]:
    """The assignments the outputs need, in order (dead code removed).

    Parameters
    ----------
    assignments : sequence of (sympy.Symbol, sympy.Expr)
    outputs : sequence of sympy.Expr

    Returns
    -------
    list of (sympy.Symbol, sympy.Expr)
    """
    needed: set[sp.Basic] = set()
    for o in outputs:
        needed |= sp.sympify(o).free_symbols
    kept = []
    for sym, expr in reversed(list(assignments)):
        if sym in needed:
            kept.append((sym, expr))
            needed |= expr.free_symbols
    return kept[::-1]


@dataclass
class ProgramArm:
    """The rigid dynamics of a serial chain as straight-line programs, one per generated piece.

    The counterpart of :class:`fjctl.symbolic.SymbolicArm` for arms whose
    expressions are too large to build as trees (URDF arms): the code
    generators print each piece's program as it is
    (:func:`fjctl.symbolic.codegen.generate_module_source`,
    :func:`fjctl.symbolic.ccode.generate_c_source`).

    Attributes
    ----------
    name : str
    n : int
    spec : str
        Canonical text of the inputs (the chain's numbers).
    pieces : list of (str, str, list, list, list, tuple)
        ``(name, doc, args, assignments, outputs, shape)``: the piece's
        arguments ``[(arg, symbols)]``, its live assignments and its outputs
        (row-major for a matrix of ``shape``).
    parameters : tuple
        Always empty: the numbers are in the code.
    defaults : dict
    V : bool
        Whether ``potential_energy`` is among the pieces (it is).
    """

    name: str
    n: int
    spec: str
    pieces: list[tuple[str, str, list[tuple[str, list[sp.Symbol]]],
                       list[tuple[sp.Symbol, sp.Expr]], list[sp.Expr], tuple[int, ...]]]
    parameters: tuple[sp.Symbol, ...] = ()
    defaults: dict[str, float] = field(default_factory=dict)
    V: bool = True


def chain_arm(chain: SerialChain) -> ProgramArm:
    """The pieces the flexible-joint kernels compose (:mod:`fjctl.arm_kernels`), for a chain.

    Parameters
    ----------
    chain : SerialChain

    Returns
    -------
    ProgramArm
        ``mass_matrix``, ``coriolis_matrix``, ``gravity``, ``d_mass_a_dq``,
        ``d_coriolis_dq``, ``d_coriolis_ddq``, ``d_gravity_dq`` and
        ``potential_energy``, as :mod:`fjctl.symbolic.codegen` defines them,
        and ``coriolis_vector``, ``C dq`` straight from the recursion (the
        bias of the dynamics needs ``C dq``, not the matrix, whose ``n``
        columns take ``n`` tangent passes).
    """
    n = chain.n
    q = list(sp.symbols(f"_q0:{n}", real=True))
    dq = list(sp.symbols(f"_dq0:{n}", real=True))
    a = list(sp.symbols(f"_a0:{n}", real=True))
    ddq = list(sp.symbols(f"_ddq0:{n}", real=True))
    tau = inverse_dynamics(chain, q, dq, ddq, "_r")
    zeros = {s: sp.Integer(0) for s in dq + ddq}
    gravity = specialize(tau, zeros, "_g")
    bias = specialize(tau, {s: sp.Integer(0) for s in ddq}, "_b")
    coriolis = Program(merge(gravity, bias),
                       [b - g for b, g in zip(bias.outputs, gravity.outputs, strict=True)])
    columns = []
    for j in range(n):
        unit = {**zeros, **{ddq[k]: sp.Integer(int(k == j)) for k in range(n)}}
        columns.append(specialize(tau, unit, f"_m{j}_"))
    # M is symmetric; its columns from RNEA agree with its rows to rounding
    # only, so the upper triangle is mirrored (exactly symmetric, as the
    # Cholesky-based checks downstream expect).
    mass = [[columns[max(r, c)].outputs[min(r, c)] - gravity.outputs[min(r, c)]
             for c in range(n)] for r in range(n)]
    mass_assignments = merge(gravity, *columns)
    m_a = specialize(tau, {**{s: sp.Integer(0) for s in dq}, **dict(zip(ddq, a, strict=True))},
                     "_ma")
    mass_times_a = Program(merge(gravity, m_a),
                           [x - g for x, g in zip(m_a.outputs, gravity.outputs, strict=True)])

    def jacobian(program: Program, wrt: list[sp.Symbol],
                 tag: str) -> tuple[list[tuple[sp.Symbol, sp.Expr]], list[sp.Expr]]:
        parts = [tangent(program, w, f"_{tag}{j}_") for j, w in enumerate(wrt)]
        entries = [parts[c].outputs[r] for r in range(n) for c in range(n)]
        return merge(*parts), entries

    d_cdq_ddq = jacobian(coriolis, dq, "w")
    d_cdq_dq = jacobian(coriolis, q, "u")
    d_ma_dq = jacobian(mass_times_a, q, "h")
    d_g_dq = jacobian(gravity, q, "k")
    potential = potential_energy(chain, q, "_v")
    half = sp.Rational(1, 2)
    pieces = [
        ("mass_matrix", "Inertia matrix M(q) of (1), shape (n, n).", [("q", q)],
         mass_assignments, [mass[r][c] for r in range(n) for c in range(n)], (n, n)),
        ("coriolis_matrix", "Coriolis matrix C(q, dq) of (1), shape (n, n): 1/2 d(C dq)/d(dq).",
         [("q", q), ("dq", dq)], d_cdq_ddq[0], [half * e for e in d_cdq_ddq[1]], (n, n)),
        ("gravity", "Gravity torque G(q) of (1), shape (n,).", [("q", q)],
         gravity.assignments, list(gravity.outputs), (n,)),
        ("coriolis_vector", "C(q, dq) dq of (1), shape (n,): two Newton-Euler passes.",
         [("q", q), ("dq", dq)], coriolis.assignments, list(coriolis.outputs), (n,)),
        ("d_mass_a_dq", "d(M(q) a)/dq with a fixed, shape (n, n).", [("q", q), ("a", a)],
         d_ma_dq[0], d_ma_dq[1], (n, n)),
        ("d_coriolis_dq", "d(C(q, dq) dq)/dq, shape (n, n).", [("q", q), ("dq", dq)],
         d_cdq_dq[0], d_cdq_dq[1], (n, n)),
        ("d_coriolis_ddq", "d(C(q, dq) dq)/d(dq), shape (n, n).", [("q", q), ("dq", dq)],
         d_cdq_ddq[0], d_cdq_ddq[1], (n, n)),
        ("d_gravity_dq", "dG/dq, shape (n, n).", [("q", q)], d_g_dq[0], d_g_dq[1], (n, n)),
        ("potential_energy", "Potential energy V(q) with G = dV/dq, scalar.", [("q", q)],
         potential.assignments, list(potential.outputs), ()),
    ]
    pieces = [(name, doc, args, live(assign, outs), outs, shape)
              for name, doc, args, assign, outs, shape in pieces]
    return ProgramArm(chain.name, n, chain.spec(), pieces)
