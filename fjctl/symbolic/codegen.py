"""Turn a :class:`SymbolicArm` into a numpy-only Python module.

The generated module holds the *pieces* of the flexible-joint dynamics that
depend on the arm (``M``, ``C``, ``G``, the potential, and the partial
derivatives the exact EKF Jacobians need), each with common-subexpression
elimination.  :meth:`fjctl.robot.FlexibleJointRobot.kernels` composes them into (39), (40), (46),
(47) and the exact new-state Jacobian with linear solves, so ``M^{-1}`` is
never expanded symbolically (its size explodes with ``n``) -- the same split
PyDy makes between mass matrix and forcing.

The derivative pieces are exact partial derivatives of the inverse dynamics
``tau(q, dq, a) = M(q) a + C(q, dq) dq + G(q)``:

* ``d_mass_a_dq(q, a, p) = d(M(q) a)/dq`` with ``a`` held fixed,
* ``d_coriolis_dq(q, dq, p) = d(C(q, dq) dq)/dq``,
* ``d_coriolis_ddq(q, dq, p) = d(C(q, dq) dq)/d dq``,
* ``d_gravity_dq(q, p) = dG/dq``.

Implicit differentiation of ``M ddq + C dq + G + Z = 0`` then gives
``d ddq/dq = -M^{-1} [d(M a)/dq + d(C dq)/dq + dG/dq]`` at ``a = ddq``.

Every file starts with a ``DO NOT EDIT`` header recording the sympy version
and the SHA-256 of the derivation's inputs (:func:`inputs_hash`).  Code is
plain Python on ``math`` and ``numpy``: the interpreted twin of the C
printed from the same expressions (:mod:`fjctl.symbolic.ccode`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import sympy as sp
from sympy.printing.pycode import PythonCodePrinter

from .._specs import CODEGEN_VERSION
from .._specs import inputs_hash as _spec_hash
from .mechanics import SymbolicArm
from .rnea import ProgramArm

__all__ = ["CODEGEN_VERSION", "generate_module_source", "inputs_hash", "write_module"]



def _composition_tail(optional: Sequence[str] = ()) -> str:
    """The end of every generated module: the shared kernels bound to its pieces.

    ``optional`` names the optional pieces the module has (``coriolis_vector``
    of a Newton-Euler arm), passed to :func:`fjctl.arm_kernels.compose` by name.
    """
    from ..arm_kernels import COMPOSED, PIECES

    lines = [
        "# The linear algebra and the composition kernels (fjctl.arm_kernels), bound to",
        "# the pieces above.",
        "from fjctl.arm_kernels import KERNEL_NAMES  # noqa: E402",
        "from fjctl.arm_kernels import compose as _compose  # noqa: E402",
        "from fjctl.arm_kernels import (  # noqa: E402",
        "    inverse_owned, lu_factor, lu_factor_in_place, lu_solve_columns_in_place,",
        "    lu_solve_vector, matvec, solve, solve_owned,",
        ")",
        "",
        f"_composed = _compose({', '.join([*PIECES, *(f'{o}={o}' for o in optional)])})",
    ]
    lines += [f"{name} = _composed.{name}" for name in COMPOSED]
    return "\n".join(lines) + "\n"


def inputs_hash(arm: SymbolicArm | ProgramArm) -> str:
    """SHA-256 of the derivation's inputs (see :func:`fjctl._specs.inputs_hash`).

    Parameters
    ----------
    arm : SymbolicArm
        The symbolic arm (its ``spec`` text enters the hash, with the code
        generator's version and sources).

    Returns
    -------
    str
        Hexadecimal digest, as recorded in a generated module's header.
    """
    return _spec_hash(arm.spec)


class _Printer(PythonCodePrinter):
    """Python printer that writes ``math.cos`` etc. and float literals."""

    def __init__(self) -> None:
        super().__init__({"fully_qualified_modules": True, "standard": "python3"})

    def _print_Rational(self, expr: sp.Rational) -> str:
        # Always a float literal: exact decimal for the paper's coefficients
        # and no reliance on true division semantics in compiled code.
        return repr(float(expr.p) / float(expr.q))

    def _print_Integer(self, expr: sp.Integer) -> str:
        return repr(float(expr))


def _emit(
    name: str,
    doc: str,
    args: Sequence[tuple[str, Sequence[sp.Symbol]]],
    params: Sequence[sp.Symbol],
    value: sp.Matrix | sp.Expr,
    vector: bool = False,
) -> str:
    printer = _Printer()
    lines = [f"def {name}({', '.join(a for a, _ in args)}, p):", f'    """{doc}"""']
    # Every input symbol is renamed to a private local (_q0, _p3, ...), so a
    # user's parameter names can never shadow an argument, a module or a
    # keyword in the generated code.
    rename: dict[sp.Symbol, sp.Symbol] = {}
    for arg, syms in args:
        for i, sym in enumerate(syms):
            local = sp.Symbol(f"_{arg}{i}", real=True)
            rename[sym] = local
            lines.append(f"    {local} = {arg}[{i}]")
    for i, sym in enumerate(params):
        local = sp.Symbol(f"_p{i}", real=True)
        rename[sym] = local
        lines.append(f"    {local} = p[{i}]")
    value = value.xreplace(rename)
    if isinstance(value, sp.MatrixBase):
        entries = list(value)
        shape = value.shape
    else:
        entries = [value]
        shape = ()
    subexprs, reduced = sp.cse(entries, symbols=sp.numbered_symbols("_x"), order="canonical")
    for sym, sub in subexprs:
        lines.append(f"    {sym} = {printer.doprint(sub)}")
    if shape == ():
        lines.append(f"    return {printer.doprint(reduced[0])}")
    else:
        rows, cols = shape
        is_vector = vector
        lines.append(
            f"    out = np.zeros(({rows},))"
            if is_vector
            else f"    out = np.zeros(({rows}, {cols}))"
        )
        for idx, expr in enumerate(reduced):
            if expr == 0:
                continue
            r, c = divmod(idx, cols)
            target = f"out[{r}]" if is_vector else f"out[{r}, {c}]"
            lines.append(f"    {target} = {printer.doprint(expr)}")
        lines.append("    return out")
    return "\n".join(lines) + "\n"


def _pieces(
    arm: SymbolicArm,
) -> list[tuple[str, str, list[tuple[str, Sequence[sp.Symbol]]], sp.Basic]]:
    n = arm.n
    q, dq = list(arm.q), list(arm.dq)
    a = list(sp.symbols(f"a0:{n}", real=True))
    qv, dqv, av = sp.Matrix(q), sp.Matrix(dq), sp.Matrix(a)
    Cdq = (arm.C * dqv).applyfunc(sp.expand)
    pieces: list[tuple[str, str, list[tuple[str, Sequence[sp.Symbol]]], sp.Basic]] = [
        ("mass_matrix", "Inertia matrix M(q) of (1), shape (n, n).", [("q", q)], arm.M),
        (
            "coriolis_matrix",
            "Coriolis matrix C(q, dq) of (1), shape (n, n).",
            [("q", q), ("dq", dq)],
            arm.C,
        ),
        ("gravity", "Gravity torque G(q) of (1), shape (n,).", [("q", q)], arm.G),  # vector
        (
            "d_mass_a_dq",
            "d(M(q) a)/dq with a fixed, shape (n, n).",
            [("q", q), ("a", a)],
            (arm.M * av).jacobian(qv),
        ),
        (
            "d_coriolis_dq",
            "d(C(q, dq) dq)/dq, shape (n, n).",
            [("q", q), ("dq", dq)],
            Cdq.jacobian(qv),
        ),
        (
            "d_coriolis_ddq",
            "d(C(q, dq) dq)/d(dq), shape (n, n).",
            [("q", q), ("dq", dq)],
            Cdq.jacobian(dqv),
        ),
        ("d_gravity_dq", "dG/dq, shape (n, n).", [("q", q)], arm.G.jacobian(qv)),
    ]
    if arm.V is not None:
        pieces.append(
            ("potential_energy", "Potential energy V(q) with G = dV/dq, scalar.", [("q", q)], arm.V)
        )
    return pieces


def _emit_program(name: str, doc: str, args: Sequence[tuple[str, Sequence[sp.Symbol]]],
                  assignments: Sequence[tuple[sp.Symbol, sp.Expr]], outputs: Sequence[sp.Expr],
                  shape: tuple[int, ...]) -> str:
    """A piece of a :class:`fjctl.symbolic.rnea.ProgramArm`: its straight-line program as is."""
    printer = _Printer()
    lines = [f"def {name}({', '.join(a for a, _ in args)}, p):", f'    """{doc}"""']
    used: set[sp.Basic] = set()
    for expr in [*(e for _, e in assignments), *outputs]:
        used |= sp.sympify(expr).free_symbols
    for arg, syms in args:
        for i, sym in enumerate(syms):
            if sym in used:
                lines.append(f"    {sym} = {arg}[{i}]")
    for sym, expr in assignments:
        lines.append(f"    {sym} = {printer.doprint(expr)}")
    if shape == ():
        lines.append(f"    return {printer.doprint(sp.sympify(outputs[0]))}")
        return "\n".join(lines) + "\n"
    lines.append(f"    out = np.zeros({shape!r})")
    cols = shape[1] if len(shape) == 2 else 1
    for idx, expr in enumerate(outputs):
        if sp.sympify(expr) == 0:
            continue
        target = f"out[{idx}]" if len(shape) == 1 else f"out[{idx // cols}, {idx % cols}]"
        lines.append(f"    {target} = {printer.doprint(sp.sympify(expr))}")
    lines.append("    return out")
    return "\n".join(lines) + "\n"


def generate_module_source(arm: SymbolicArm | ProgramArm) -> str:
    """Source text of the generated module for ``arm``.

    Parameters
    ----------
    arm : SymbolicArm

    Returns
    -------
    str
        A complete Python module (numpy and math only).
    """
    digest = inputs_hash(arm)
    header = [
        f"# GENERATED by fjctl.symbolic.codegen from model {arm.name!r} - DO NOT EDIT.",
        f"# sympy {sp.__version__}; codegen version {CODEGEN_VERSION}",
        f"# inputs-sha256: {digest}",
        f"# Regenerate with: fjctl derive {arm.name}",
        "# ruff: noqa",
        f'"""Numeric kernels of the {arm.name!r} arm (generated; see fjctl.symbolic.codegen)."""',
        "",
        "import math",
        "",
        "import numpy as np",
        "",
        f"MODEL_NAME = {arm.name!r}",
        f"N = {arm.n}",
        f"PARAMETERS = {tuple(str(p) for p in arm.parameters)!r}",
        f"DEFAULTS = {dict(arm.defaults)!r}",
        f"INPUTS_SHA256 = {digest!r}",
        f"SYMPY_VERSION = {sp.__version__!r}",
        f"CODEGEN_VERSION = {CODEGEN_VERSION!r}",
        f"HAS_POTENTIAL = {arm.V is not None and arm.V is not False!r}",
        "",
    ]
    if isinstance(arm, ProgramArm):
        body = [_emit_program(*piece) for piece in arm.pieces]
    else:
        body = [
            _emit(name, doc, args, arm.parameters, value, vector=(name == "gravity"))
            for name, doc, args, value in _pieces(arm)
        ]
    from ..arm_kernels import OPTIONAL_PIECES

    optional = [piece[0] for piece in getattr(arm, "pieces", ()) if piece[0] in OPTIONAL_PIECES]
    return ("\n".join(header) + "\n\n" + "\n\n".join(body) + "\n\n"
            + _composition_tail(optional))


def write_module(arm: SymbolicArm | ProgramArm, path: str | Path) -> Path:
    """Write the generated module for ``arm`` to ``path`` and return the path.

    Parameters
    ----------
    arm : SymbolicArm
        The symbolic arm.
    path : str or pathlib.Path
        Destination file; missing parent directories are created.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(generate_module_source(arm))
    return path
