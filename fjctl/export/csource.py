"""The C text of an export: ``NAME.h`` (the interface) and ``NAME.c`` (the unit).

The blocks' C comes from the C core's emitters (:mod:`fjctl.ccore.emitters`,
the code the compiled simulations run), wired by
:func:`fjctl.ccore.diagram.diagram_core`; this module adds the interface of
the export: the params and state structs with named fields, defaults,
validation and the step function.  Every array has a size fixed at export,
nothing is allocated, and nothing outside ``<math.h>``, ``<stdint.h>`` and
``<stddef.h>`` is used.

Single precision is the same text with ``float`` for ``double``, the
``f`` forms of the ``<math.h>`` functions and ``f``-suffixed literals, so
that nothing is computed in double (the build checks it with
``-Wdouble-promotion``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..ccore.diagram import diagram_core, diagram_layout
from ..ccore.emitters import params_struct, runtime_source
from ..contract import Contract
from .unit import ExportError, Signal, Unit

__all__ = ["FieldDoc", "Sources", "c_identifier", "export_sources", "to_single"]

_C_KEYWORDS = frozenset(
    "auto break case char const continue default do double else enum extern float for goto "
    "if inline int long register restrict return short signed sizeof static struct switch "
    "typedef union unsigned void volatile while _Bool _Complex _Imaginary".split())

_MATH_FUNCTIONS = ("sin", "cos", "tan", "asin", "acos", "atan", "atan2", "sinh", "cosh", "tanh",
                   "exp", "expm1", "log", "log1p", "log2", "log10", "pow", "sqrt", "cbrt",
                   "fabs", "floor", "ceil", "rint", "round", "trunc", "fmod", "ldexp", "hypot",
                   "copysign", "fmin", "fmax", "nextafter")
_MATH_RE = re.compile(r"\b(" + "|".join(_MATH_FUNCTIONS) + r")\s*\(")
_LITERAL_RE = re.compile(
    r"(?<![\w.])(\d+\.\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?|\d+[eE][+-]?\d+)(?![\w.])")
_FIELD_RE = re.compile(r"^    double (\w+)\[(\d+)\];$", re.MULTILINE)


def c_identifier(name: Any, what: str = "name") -> str:
    """``name`` if it is a C identifier fit to prefix an export's symbols.

    Parameters
    ----------
    name : str
    what : str
        The parameter's name, for the error.

    Returns
    -------
    str

    Raises
    ------
    ExportError
        For anything but letters, digits and underscores not starting with a
        digit, a C keyword, or a name longer than 40 characters.
    """
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]{0,39}", name) \
            or name in _C_KEYWORDS:
        raise ExportError(f"{what} must be a C identifier of at most 40 letters, digits and "
                          f"underscores, not starting with a digit, got {name!r}")
    return name


def to_single(text: str) -> str:
    """C text in single precision: ``float``, ``sinf``-style functions, ``f`` literals.

    Parameters
    ----------
    text : str
        C written in double precision.

    Returns
    -------
    str
    """
    text = re.sub(r"\bdouble\b", "float", text)
    text = _MATH_RE.sub(lambda m: f"{m.group(1)}f(", text)
    return _LITERAL_RE.sub(lambda m: m.group(1) + "f", text)


@dataclass(frozen=True)
class FieldDoc:
    """One field of the exported params struct.

    Attributes
    ----------
    path : str
        Its member path, e.g. ``"smc.c.eps_s"``.
    size : int
        Entries.
    default : ndarray
        The value :func:`fjctl.export.export_c`'s blocks carry.
    doc : str
        Meaning (from the block's declaration).
    check : str
        The declared check (:data:`fjctl.contract.CHECKS`).
    code : int
        What ``NAME_init`` returns when it fails (negative).
    """

    path: str
    size: int
    default: np.ndarray
    doc: str
    check: str
    code: int


@dataclass
class Sources:
    """The generated text of an export and what its header documents.

    Attributes
    ----------
    header, source : str
        ``NAME.h`` and ``NAME.c``.
    fields : list of FieldDoc
        The params struct's fields, in memory order.
    nx : int
        States of the unit.
    state_labels : list of str
        Their names, in order.
    """

    header: str
    source: str
    fields: list[FieldDoc]
    nx: int
    state_labels: list[str]


def _type(sys: Any) -> str:
    """The block type of an fjctl block (the head of its kernel key)."""
    key = sys.block.kernel_key
    return str(key[0]) if key else ""


def _contract_of(block: Any) -> Contract | None:
    contract = block.info.get("contract")
    return contract if isinstance(contract, Contract) else None


def _fields(unit: Unit, params: dict[str, Any]) -> list[FieldDoc]:
    """Every parameter field of the unit, in memory order, with its doc and error code.

    The defaults are the blocks' values with ``params`` (prefixed keys,
    checked by the blocks' validators) over them.
    """
    out: list[FieldDoc] = []
    for sys in unit.blocks:
        block = sys.block
        values = dict(zip(block.params, block.pack(params), strict=True))
        wrapped = block.info.get("continuous") if _type(sys) == "digital_controller" else None
        inner = set(wrapped.block.params) if wrapped is not None else set()
        contracts = [c for c in (_contract_of(block),
                                 _contract_of(wrapped.block) if wrapped is not None else None)
                     if c is not None]
        for key in block.params:
            value = values[key]
            param = next((c.param(key) for c in contracts if key in c), None)
            path = f"{sys.name}.c.{key}" if key in inner else f"{sys.name}.{key}"
            out.append(FieldDoc(path, max(int(np.size(value)), 1),
                                np.asarray(value, dtype=float).reshape(-1),
                                param.doc if param is not None else key,
                                param.check if param is not None else "finite",
                                -(len(out) + 1)))
    return out


def _annotated_structs(unit: Unit, name: str, fields: list[FieldDoc]) -> str:
    """The blocks' params struct types for the header, each field with its meaning."""
    by_path = {f.path: f for f in fields}
    parts = []
    for sys in unit.blocks:
        text = params_struct(sys.block, f"{name}_{sys.name}_")

        def comment(match: re.Match[str], block: str = sys.name) -> str:
            key = match.group(1)
            doc = by_path.get(f"{block}.{key}") or by_path.get(f"{block}.c.{key}")
            note = f"  /* {doc.doc}; default {_short(doc.default)} */" if doc else ""
            return match.group(0) + note
        parts.append(_FIELD_RE.sub(comment, text))
    return "\n".join(parts)


def _short(values: np.ndarray) -> str:
    if values.size == 1:
        return f"{values[0]:.6g}"
    if values.size <= 4:
        return "[" + ", ".join(f"{v:.6g}" for v in values) + "]"
    return f"{values.size} values"


def _signal_table(title: str, signals: list[Signal]) -> str:
    lines = [f" * {title}:"]
    lines += [f" *   [{i:2d}] {s.label:<12} {s.meaning} ({s.unit})" for i, s in enumerate(signals)]
    return "\n".join(lines)


def _checks(fields: list[FieldDoc], precision: str) -> tuple[str, list[str]]:
    """The validation helpers and ``NAME_init``'s statements (one per field)."""
    spd = [f for f in fields if f.check == "spd"]
    largest = max([int(round(np.sqrt(f.size))) for f in spd] + [1])
    helpers = f"""
static int fjx_positive(const double *v, int count) {{
    for (int i = 0; i < count; ++i)
        if (!(v[i] > 0.0) || !isfinite(v[i])) return 0;
    return 1;
}}

static int fjx_nonnegative(const double *v, int count) {{
    for (int i = 0; i < count; ++i)
        if (!(v[i] >= 0.0) || !isfinite(v[i])) return 0;
    return 1;
}}

static int fjx_finite(const double *v, int count) {{
    for (int i = 0; i < count; ++i)
        if (!isfinite(v[i])) return 0;
    return 1;
}}

static int fjx_window(const double *v) {{
    return isfinite(v[0]) && isfinite(v[1]) && v[0] < v[1];
}}

/* Symmetric (to 1e-12 of its largest entry) with a Cholesky factor, as
 * fjctl.contract.spd_problem asks of a covariance. */
static int fjx_spd(const double *a, int m) {{
    double l[{largest * largest}], big = 1.0;
    if (!fjx_finite(a, m * m)) return 0;
    for (int i = 0; i < m * m; ++i)
        if (fabs(a[i]) > big) big = fabs(a[i]);
    for (int r = 0; r < m; ++r)
        for (int c = 0; c < m; ++c)
            if (fabs(a[r * m + c] - a[c * m + r]) > 1e-12 * big) return 0;
    for (int j = 0; j < m; ++j) {{
        double d = a[j * m + j];
        for (int k = 0; k < j; ++k) d -= l[j * m + k] * l[j * m + k];
        if (!(d > 0.0)) return 0;
        l[j * m + j] = sqrt(d);
        for (int i = j + 1; i < m; ++i) {{
            double s = a[i * m + j];
            for (int k = 0; k < j; ++k) s -= l[i * m + k] * l[j * m + k];
            l[i * m + j] = s / l[j * m + j];
        }}
    }}
    return 1;
}}
"""
    if not spd:
        helpers = helpers[:helpers.index("/* Symmetric")]
    statements = []
    for f in fields:
        ref = f"p->{f.path}"
        if f.check == "spd":
            test = f"fjx_spd({ref}, {int(round(np.sqrt(f.size)))})"
        elif f.check == "window":
            test = f"fjx_window({ref})"
        else:
            test = f"fjx_{f.check}({ref}, {f.size})"
        if f.path.endswith(".substeps"):
            # an integer number of RK4 steps; single precision has no
            # adaptive prediction (its tolerances are below float resolution)
            minimum = "1.0" if precision == "single" else "0.0"
            test += f" && {ref}[0] == floor({ref}[0]) && {ref}[0] >= {minimum}"
        statements.append(f"    if (!({test})) return {f.code};  /* {f.path} */")
    ts = [f for f in fields if f.path.split(".")[-1] == "Ts"]
    for f in ts[1:]:
        statements.append(f"    if (p->{f.path}[0] != p->{ts[0].path}[0]) return {f.code};"
                          "  /* one period for the whole unit */")
    return helpers, statements


def _with_initialization(body: list[str], unit: Unit, layout: Any, prefixes: list[str],
                         emitted: list[Any]) -> list[str]:
    """The evaluation's statements, each controller's initialization before its evaluation."""
    out = []
    for line in body:
        for b, (prefix, c) in enumerate(zip(prefixes, emitted, strict=True)):
            if "SELF_initialize(" in c.source and f"{prefix}eval(" in line:
                x = f"x + {layout.state_offsets[b]}"
                u = f"us + {layout.input_offsets[b]}"
                out.append(f"    if (first) {prefix}initialize(t, {x}, {u}, "
                           f"&P->{unit.blocks[b].name});")
        out.append(line)
    return out


def _defaults(fields: list[FieldDoc]) -> list[str]:
    return [f"    p->{f.path}[{i}] = {float(v)!r};" for f in fields
            for i, v in enumerate(f.default)]


def export_sources(unit: Unit, name: str, precision: str = "double",
                   params: Any = None) -> Sources:
    """``NAME.h`` and ``NAME.c`` of a unit (:mod:`fjctl.export.unit`).

    Parameters
    ----------
    unit : Unit
    name : str
        The prefix of every exported symbol (a C identifier).
    precision : {"double", "single"}
    params : mapping, optional
        Parameter values over the blocks' (prefixed keys, ``"smc.eps_s"``),
        checked as ``fjctl.simulate(..., params=)`` checks them.

    Returns
    -------
    Sources

    Raises
    ------
    ExportError
        For a name that is no C identifier, another precision, or single
        precision where the unit integrates adaptively (a plant, an EKF
        without fixed substeps).
    """
    name = c_identifier(name)
    if precision not in ("double", "single"):
        raise ExportError(f"precision must be 'double' or 'single', got {precision!r}")
    from ..closedloop.wiring import checked_params

    macro = name.upper()
    try:
        merged = checked_params(unit.system, params)
    except (TypeError, ValueError) as exc:
        raise ExportError(f"params: {exc}") from exc
    fields = _fields(unit, merged)
    if precision == "single":
        if unit.kind == "plant":
            raise ExportError("precision='single' is not offered for a plant: its adaptive "
                              "integration's tolerances are below float resolution")
        adaptive = [f for f in fields if f.path.endswith(".substeps") and f.default[0] == 0]
        if adaptive:
            raise ExportError(f"precision='single' needs a fixed-cost state prediction: "
                              f"build the EKF with substeps=N (N RK4 steps per period); "
                              f"{adaptive[0].path} is 0 (adaptive, with tolerances below "
                              "float resolution)")
    layout = diagram_layout(unit.system)
    blocks = layout.blocks
    prefixes = [f"{name}_{sys.name}_" for sys in unit.blocks]
    core = diagram_core(unit.system, prefixes, [sys.name for sys in unit.blocks], layout=layout)
    nx = int(unit.system.nstates)
    ny_unit = int(unit.system.noutputs)
    nr, ny, nu = len(unit.r), len(unit.y), len(unit.u)
    first_ts = next(f.path for f in fields if f.path.split(".")[-1] == "Ts")
    helpers, checks = _checks(fields, precision)
    real = "double"
    codes = "\n".join(f"#define {macro}_EPARAM_{f.path.replace('.', '_').upper()} ({f.code})"
                      for f in fields)
    field_docs = "\n".join(f" *   p.{f.path:<24} {f.check:<11} {f.doc}" for f in fields)
    state_labels = list(unit.system.state_labels)
    kind = unit.kind
    if kind == "controller":
        signals = "\n".join([_signal_table("r, the reference (NR entries)", unit.r),
                             _signal_table("y, the measurements (NY entries)", unit.y),
                             _signal_table("u, the torques (NU entries)", unit.u)])
        prototypes = f"""/* One period: the torques u_k from the reference r_k and the measurements
 * y_k of sample k, and the unit's states advanced to sample k + 1. */
void {name}_step({name}_state *s, const {name}_params *p, const {real} r[{macro}_NR],
                 const {real} y[{macro}_NY], {real} u[{macro}_NU]);"""
    else:
        signals = "\n".join([_signal_table("u, the inputs held over a period (NU entries)",
                                           unit.u),
                             _signal_table("y, the sampled outputs (NY entries)", unit.y)])
        prototypes = f"""/* The outputs y_k at the current sample (they do not depend on u_k). */
void {name}_output(const {name}_state *s, const {name}_params *p, {real} y[{macro}_NY]);

/* One period with u_k held: the state advanced to sample k + 1. */
void {name}_step({name}_state *s, const {name}_params *p, const {real} u[{macro}_NU]);"""
    blocks_text = ", ".join(f"{sys.name} ({_type(sys)})" for sys in unit.blocks)
    header = f"""/* {name}.h -- generated by fjctl: {blocks_text}, sampled at Ts = {unit.dt!r} s.
 *
 * C99; no dynamic allocation and no global mutable state (each instance is a
 * {name}_state the caller owns); needs <math.h>, <stdint.h>, <stddef.h> only.
 *
{signals}
 *
 * Parameters (p.<member>: check, meaning); {name}_default_params fills the
 * values fjctl used; {name}_init returns the code {macro}_EPARAM_<MEMBER>
 * (negative) of the first that fails its check:
{field_docs}
 */
#ifndef {macro}_H
#define {macro}_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {{
#endif

#define {macro}_NR {nr}
#define {macro}_NY {ny}
#define {macro}_NU {nu}
#define {macro}_NX {nx}  /* states of the unit, in fjctl's state order */
#define {macro}_TS {unit.dt!r}  /* the sampling period of the export (s) */

{codes}

{_annotated_structs(unit, name, fields)}
typedef struct {{
{chr(10).join(f"    {name}_{sys.name}_params {sys.name};" for sys in unit.blocks)}
}} {name}_params;

typedef struct {{
    {real} x[{macro}_NX];  /* the blocks' states; see the README for their order */
    uint64_t k;  /* samples stepped */
}} {name}_state;

/* The parameter values fjctl's blocks carried when exported. */
void {name}_default_params({name}_params *p);

/* Checks p and sets the initial state (the blocks' own: the estimate and
 * covariance of the filter, zero weights); 0, or a negative code above. */
int {name}_init({name}_state *s, const {name}_params *p);

{prototypes}

#ifdef __cplusplus
}}
#endif

#endif /* {macro}_H */
"""
    block_sources = [emitted.source.replace("SELF_", prefix)
                     for prefix, emitted in zip(prefixes, core.emitted, strict=True)]
    x0 = [f"    s->x[{i}] = {float(v)!r};" for i, v in enumerate(unit.x0)]
    if kind == "controller":
        step = f"""
void {name}_step({name}_state *s, const {name}_params *p, const double r[{macro}_NR],
                 const double y[{macro}_NY], double u[{macro}_NU]) {{
    double U[{nr + ny}], xn[{max(nx, 1)}], out[{max(ny_unit, 1)}];
    double t = (double)s->k * p->{first_ts}[0];
    for (int i = 0; i < {nr}; ++i) U[i] = r[i];
    for (int i = 0; i < {ny}; ++i) U[{nr} + i] = y[i];
    if (s->k == 0) {name}_eval(t, s->x, U, p, xn, out, 1);
    {name}_eval(t, s->x, U, p, xn, out, 0);
    for (int i = 0; i < {nx}; ++i) s->x[i] = xn[i];
    for (int i = 0; i < {nu}; ++i) u[i] = out[i];
    s->k += 1;
}}
"""
        evaluation = f"""
/* The unit: every block in dependency order, wired (fjctl.ccore.diagram).  With
 * first, each controller first sets its input-dependent initial states in x
 * from the signals it receives (a pass whose other results are discarded). */
static void {name}_eval(double t, double *x, const double *U, const {name}_params *P,
                        double *dx, double *y, int first) {{
{core.locals}
    (void)first;
{chr(10).join(_with_initialization(core.body, unit, layout, prefixes, core.emitted))}
}}
"""
    else:
        prefix = prefixes[0]
        field = unit.blocks[0].name
        n_out = len(blocks[0].outputs)
        step = f"""
void {name}_output(const {name}_state *s, const {name}_params *p, double y[{macro}_NY]) {{
    double t = (double)s->k * p->{first_ts}[0];
    {prefix}output(t, s->x, &p->{field}, y);
}}

void {name}_step({name}_state *s, const {name}_params *p, const double u[{macro}_NU]) {{
    double xn[{nx}], y[{max(n_out, 1)}];
    double t = (double)s->k * p->{first_ts}[0];
    {prefix}eval(t, s->x, u, &p->{field}, xn, y);
    for (int i = 0; i < {nx}; ++i) s->x[i] = xn[i];
    s->k += 1;
}}
"""
        evaluation = ""
    source = "\n".join([
        f"/* {name}.c -- generated by fjctl ({blocks_text}); see {name}.h. */",
        f'#include "{name}.h"', "", "#include <math.h>", "#include <stddef.h>", "",
        *[m.source for m in core.models],
        *[runtime_source(r) for r in core.runtime],
        *block_sources,
        evaluation,
        helpers,
        f"void {name}_default_params({name}_params *p) {{",
        *_defaults(fields),
        "}",
        "",
        f"int {name}_init({name}_state *s, const {name}_params *p) {{",
        *checks,
        *x0,
        "    s->k = 0;",
        "    return 0;",
        "}",
        step,
    ])
    if precision == "single":
        header, source = to_single(header), to_single(source)
    return Sources(header, source, fields, nx, state_labels)
