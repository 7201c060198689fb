"""Turn a :class:`SymbolicArm` into C99: the compiled twin of its generated module.

:func:`generate_c_source` prints the same pieces as
:mod:`fjctl.symbolic.codegen` (``mass_matrix``, ``coriolis_matrix``,
``gravity``, the partial derivatives and the potential), each as
straight-line C with common-subexpression elimination, and appends the
hand-written composition of ``templates/robot_kernels.c`` -- the C twin of
:mod:`fjctl.arm_kernels`, function for function.

The C is one block of ``static`` functions on ``<math.h>`` only: no
allocation, no globals, fixed sizes.  Every name is prefixed with a C
identifier derived from the model (:func:`c_prefix`), so several models can
be pasted into one translation unit.  Arrays are ``const double *`` inputs
and a caller-owned ``double *out`` output (row-major for matrices) that must
not overlap an input; :data:`C_INTERFACE` lists every function's arguments
and their lengths.

The header carries the same ``inputs-sha256`` as the Python module of the
model (:func:`fjctl.symbolic.codegen.inputs_hash`), so one hash says whether
both are fresh.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from pathlib import Path

import sympy as sp
from sympy.printing.c import C99CodePrinter
from sympy.printing.precedence import PRECEDENCE

from .._c_interface import C_INTERFACE, c_parameters
from .._specs import CODEGEN_VERSION
from .codegen import _pieces, inputs_hash
from .mechanics import SymbolicArm
from .rnea import ProgramArm

__all__ = [
    "C_INTERFACE",
    "c_prefix",
    "generate_c_source",
    "size_macro",
    "write_c_source",
]

_TEMPLATE = Path(__file__).parent / "templates" / "robot_kernels.c"

#: The template's stand-in for the prefix; ``FJPFX_N`` becomes :func:`size_macro`.
_TEMPLATE_PREFIX = "FJPFX_"

#: Powers with an integer exponent up to this size are printed as products.
_MAX_EXPANDED_POWER = 4

def c_prefix(name: str, tag: str = "") -> str:
    """The C prefix of model ``name``: ``fj_<name>_`` (``fj_<name>_<tag>_`` with a tag).

    Parameters
    ----------
    name : str
        Model name; characters outside ``[A-Za-z0-9_]`` become ``_``.
    tag : str
        Optional distinguishing text (a derived model's digest), so models
        of one name but different dynamics can share a translation unit.

    Returns
    -------
    str
        A C identifier prefix ending in ``_``.

    Examples
    --------
    >>> c_prefix("paper_two_link")
    'fj_paper_two_link_'
    """
    parts = [re.sub(r"[^A-Za-z0-9_]", "_", part) for part in (name, tag) if part]
    return "fj_" + "_".join(parts) + "_"


def size_macro(prefix: str) -> str:
    """Name of the ``#define`` holding ``n``: the upper-cased prefix and ``N``.

    Parameters
    ----------
    prefix : str
        As from :func:`c_prefix`.

    Returns
    -------
    str

    Examples
    --------
    >>> size_macro("fj_planar_2_")
    'FJ_PLANAR_2_N'
    """
    return prefix.upper() + "N"


class _Printer(C99CodePrinter):
    """C99 printer: double literals for every number, small powers as products."""

    def _print_Float(self, expr: sp.Float) -> str:
        return self._literal(float(expr))

    def _print_Rational(self, expr: sp.Rational) -> str:
        # One literal, rounded as the Python module's float(p) / float(q).
        return self._literal(float(expr.p) / float(expr.q))

    def _print_Integer(self, expr: sp.Integer) -> str:
        return self._literal(float(expr))

    def _print_NumberSymbol(self, expr: sp.Expr) -> str:
        # M_PI and friends are not part of strict C99's <math.h>.
        return self._literal(float(expr))

    _print_Pi = _print_NumberSymbol
    _print_Exp1 = _print_NumberSymbol
    _print_EulerGamma = _print_NumberSymbol
    _print_GoldenRatio = _print_NumberSymbol
    _print_Catalan = _print_NumberSymbol

    @staticmethod
    def _literal(value: float) -> str:
        if not math.isfinite(value):
            raise ValueError(f"a generated expression holds the non-finite number {value}")
        text = repr(value)
        if "." not in text and "e" not in text:
            text += ".0"
        return f"({text})" if value < 0 else text

    def _print_Symbol(self, expr: sp.Symbol) -> str:
        name = expr.name
        match = re.fullmatch(r"_x(\d+)", name)
        if match:
            return f"t{match.group(1)}"
        if name.startswith("_"):
            return "v" + name
        raise ValueError(f"unexpected symbol {name!r} in a generated expression")

    def _print_Pow(self, expr: sp.Pow) -> str:
        base, exp = expr.base, expr.exp
        if exp.is_Integer and 1 < abs(int(exp)) <= _MAX_EXPANDED_POWER:
            factor = self.parenthesize(base, PRECEDENCE["Mul"], strict=True)
            product = "(" + "*".join([factor] * abs(int(exp))) + ")"
            return product if exp > 0 else f"(1.0/{product})"
        if exp.is_Integer:
            return f"pow({self._print(base)}, {self._literal(float(exp))})"
        return str(super()._print_Pow(expr))


def _emit(
    prefix: str,
    name: str,
    doc: str,
    args: Sequence[tuple[str, Sequence[sp.Symbol]]],
    params: Sequence[sp.Symbol],
    value: sp.Basic,
) -> str:
    printer = _Printer()
    signature = c_parameters(name)
    lines = [f"/* {doc} */", f"static void {prefix}{name}({signature})", "{"]
    # The symbols are renamed exactly as fjctl.symbolic.codegen does (_q0,
    # _p3, subexpressions _x0, ...), so cse and the order of every sum and
    # product are the Python module's and the two round alike; the printer
    # writes them as the C locals v_q0, v_p3 and t0.
    rename: dict[sp.Symbol, sp.Symbol] = {}
    loads: list[tuple[sp.Symbol, str]] = []
    for arg, syms in (*args, ("p", params)):
        for i, sym in enumerate(syms):
            local = sp.Symbol(f"_{arg}{i}", real=True)
            rename[sym] = local
            loads.append((local, f"{arg}[{i}]"))
    value = value.xreplace(rename)
    entries = list(value) if isinstance(value, sp.MatrixBase) else [value]
    subexprs, reduced = sp.cse(entries, symbols=sp.numbered_symbols("_x"), order="canonical")
    used: set[sp.Basic] = set()
    for expr in [*(sub for _, sub in subexprs), *reduced]:
        used |= sp.sympify(expr).free_symbols
    used_arrays = set()
    for local, source in loads:
        if local in used:
            lines.append(f"    const double {printer.doprint(local)} = {source};")
            used_arrays.add(source.split("[")[0])
    for arg, _ in (*args, ("p", params)):
        if arg not in used_arrays:
            lines.append(f"    (void){arg};")
    for sym, sub in subexprs:
        lines.append(f"    const double {printer.doprint(sym)} = {printer.doprint(sub)};")
    for idx, expr in enumerate(reduced):
        lines.append(f"    out[{idx}] = {printer.doprint(sp.sympify(expr))};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _emit_program(prefix: str, name: str, doc: str,
                  args: Sequence[tuple[str, Sequence[sp.Symbol]]],
                  assignments: Sequence[tuple[sp.Symbol, sp.Expr]], outputs: Sequence[sp.Expr],
                  shape: tuple[int, ...]) -> str:
    """A piece of a :class:`fjctl.symbolic.rnea.ProgramArm`: its straight-line program as is."""
    del shape  # outputs are row-major already
    printer = _Printer()
    lines = [f"/* {doc} */", f"static void {prefix}{name}({c_parameters(name)})", "{"]
    used: set[sp.Basic] = set()
    for expr in [*(e for _, e in assignments), *outputs]:
        used |= sp.sympify(expr).free_symbols
    used_arrays = set()
    for arg, syms in args:
        for i, sym in enumerate(syms):
            if sym in used:
                lines.append(f"    const double {printer.doprint(sym)} = {arg}[{i}];")
                used_arrays.add(arg)
    for arg in [a for a, _ in args] + ["p"]:
        if arg not in used_arrays:
            lines.append(f"    (void){arg};")
    for sym, expr in assignments:
        lines.append(f"    const double {printer.doprint(sym)} = {printer.doprint(expr)};")
    for idx, expr in enumerate(outputs):
        lines.append(f"    out[{idx}] = {printer.doprint(sp.sympify(expr))};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def _template_text(prefix: str) -> str:
    text = _TEMPLATE.read_text()
    return text.replace(_TEMPLATE_PREFIX + "N", size_macro(prefix)).replace(
        _TEMPLATE_PREFIX, prefix
    )


def generate_c_source(arm: SymbolicArm | ProgramArm, prefix: str | None = None) -> str:
    """C99 source of the model ``arm``: its pieces and the composition kernels.

    Parameters
    ----------
    arm : SymbolicArm
    prefix : str, optional
        Prefix of every name; default :func:`c_prefix` of ``arm.name``.

    Returns
    -------
    str
        A block of ``static`` functions with its ``#include`` and
        ``#define`` lines, to paste into a translation unit (on its own it
        defines nothing visible outside it).

    Examples
    --------
    >>> from fjctl.symbolic import planar_arm_symbolic
    >>> source = generate_c_source(planar_arm_symbolic(1))
    >>> "static void fj_planar_1_dynamics_new(" in source
    True
    """
    if prefix is None:
        prefix = c_prefix(arm.name)
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", prefix):
        raise ValueError(f"prefix must be a C identifier, got {prefix!r}")
    digest = inputs_hash(arm)
    macro = size_macro(prefix)
    has_potential = arm.V is not None and arm.V is not False
    # C dq itself, where the derivation gives it (the template's bias uses it)
    has_coriolis_vector = any(piece[0] == "coriolis_vector" for piece in getattr(arm, "pieces", ()))
    header = [
        f"// GENERATED by fjctl.symbolic.ccode from model {arm.name!r} - DO NOT EDIT.",
        f"// sympy {sp.__version__}; codegen version {CODEGEN_VERSION}",
        f"// inputs-sha256: {digest}",
        f"// Regenerate with: fjctl derive {arm.name}",
        f"// prefix: {prefix}",
        f"// C twin of the Python module of {arm.name!r}: static functions named by",
        "// the prefix; arrays row-major; outputs must not overlap inputs.",
        f"// Parameters p: {', '.join(str(s) for s in arm.parameters) or '(none)'}.",
        "",
        "#include <math.h>",
        "",
        f"#define {macro} {arm.n}",
        f"#define {prefix.upper()}NP {len(arm.parameters)}",
        f"#define {prefix.upper()}HAS_POTENTIAL {int(has_potential)}",
        f"#define {prefix}HAS_CORIOLIS_VECTOR {int(has_coriolis_vector)}",
        "",
    ]
    if isinstance(arm, ProgramArm):
        body = [_emit_program(prefix, *piece) for piece in arm.pieces]
    else:
        body = [
            _emit(prefix, name, doc, args, arm.parameters, value)
            for name, doc, args, value in _pieces(arm)
        ]
    return "\n".join(header) + "\n" + "\n".join(body) + "\n" + _template_text(prefix)


def write_c_source(arm: SymbolicArm | ProgramArm, path: str | Path,
                   prefix: str | None = None) -> Path:
    """Write :func:`generate_c_source` of ``arm`` to ``path`` and return the path.

    Parameters
    ----------
    arm : SymbolicArm
    path : str or pathlib.Path
        Destination file; missing parent directories are created.
    prefix : str, optional
        As for :func:`generate_c_source`.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(generate_c_source(arm, prefix))
    return path
