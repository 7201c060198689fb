"""One C translation unit per diagram: its blocks, their wiring and its evaluation.

:func:`diagram_source` reads a diagram of fjctl blocks -- the subsystems of a
:class:`control.InterconnectedSystem` with its public ``connect_map``,
``input_map`` and ``output_map`` -- and writes one C file: the robot models
the blocks use, each block's law (:mod:`fjctl.ccore.emitters`, emitted once
per distinct source), a params struct of the whole diagram with one member
per block, and ``fjctl_eval``, which evaluates every block in dependency
order and wires their signals with straight-line assignments.

:func:`compile_diagram` compiles it (:func:`fjctl.ccore.build.build_library`)
and returns a :class:`CDiagram`, whose :meth:`CDiagram.evaluate` gives the
state derivative and the outputs of the diagram from C.  Before it is
returned, it is checked against the interpreted evaluation
(``diagram.dynamics`` and ``diagram.output``) at the initial state.

A discrete-time diagram (every block sampled at ``dt = Ts``,
:mod:`fjctl.digital`) is evaluated by the same ``fj_diagram_eval``, whose
``dx`` then holds the state at the next sample; its translation unit also
exports ``fjctl_step_samples``, the loop over the samples
(:mod:`fjctl.ccore.stepping`).

Evaluation order
----------------
Pass one visits the blocks in an order where every feedthrough block
follows the blocks its outputs depend on; a block whose outputs do not
depend on its inputs (the plant) gives its outputs from its states alone.
A feedthrough block whose every input is known by then is evaluated once,
outputs and derivative together; one whose outputs depend on some of its
inputs only (``direct_inputs``, the discrete EKF) and that defines
``SELF_direct_output`` gives its outputs from those.  Pass two assembles the inputs of the
remaining blocks with states, all outputs now known, and evaluates their
derivatives.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from ..blocks import KernelBlock
from .build import Library, build_library
from .emitters import CBlock, NotCompilable, field_size, params_struct, runtime_source
from .models import ModelSource
from .python_blocks import PYTHON_KEY, PythonCallbacks, python_stand_in
from .registry import block_of, emit_block, emitter_for

__all__ = ["CDiagram", "DiagramCore", "DiagramLayout", "compile_diagram", "diagram_core",
           "diagram_layout", "diagram_source", "is_discrete"]

#: Largest relative difference between the compiled and the interpreted
#: evaluation accepted by the check at the initial state: both compute the
#: same operations, so they differ by rounding (a few ulps through the
#: linear solves), far below this.
CHECK_RTOL = 1e-10

_CDEF = """
size_t fjctl_params_size(void);
void fjctl_eval(double t, const double *x, const double *U, const double *theta,
                double *dx, double *y);
void fjctl_eval_repeat(long count, double t, const double *x, const double *U,
                       const double *theta, double *dx, double *y);
"""

#: The stepping loop of a discrete diagram (:func:`_stepping_glue`).
_STEPPING_CDEF = """
int fjctl_step_samples(const double *times, long n_samples, long stride, double *x,
                       double *x_last, const double *theta, const double *bound,
                       double *states, double *outputs, long k0, long max_steps,
                       long *k_out, long *index_out);
"""

_INTEGRATE_CDEF = """
size_t fjctl_loop_size(void);
void fjctl_loop_init(void *ctx, const double *theta);
void fjctl_loop_rhs(void *ctx, double t, const double *x, double *dx);
void fjctl_outputs(int n_eval, const double *t_eval, const double *x_eval,
                   const double *theta, double *y_eval);
"""


@dataclass
class DiagramLayout:
    """Where each block's states, inputs, outputs and parameters sit.

    Attributes
    ----------
    blocks : list of KernelBlock
    state_offsets, input_offsets, output_offsets : list of int
        Offsets of each block in the diagram's state vector and in the
        concatenated block inputs and outputs (python-control's order).
    param_fields : list of list of (str, int, int)
        Per block, ``(key, offset, size)`` of each parameter in the flat
        params buffer (the diagram struct's memory).
    n_params : int
        Length of that buffer, in doubles.
    """

    blocks: list[KernelBlock]
    state_offsets: list[int]
    input_offsets: list[int]
    output_offsets: list[int]
    param_fields: list[list[tuple[str, int, int]]] = field(default_factory=list)
    n_params: int = 0


def _offsets(sizes: list[int]) -> list[int]:
    return [int(v) for v in np.concatenate([[0], np.cumsum(sizes)[:-1]])] if sizes else []


def _subsystems(diagram: Any) -> list[Any]:
    if isinstance(diagram, ct.InterconnectedSystem):
        return list(diagram.syslist)
    return [diagram]


def _compiled_block(sys: Any, index: int, python_blocks: bool) -> KernelBlock:
    """Subsystem ``index``'s block: its own with C, else a Python stand-in (if allowed)."""
    try:
        block = block_of(sys)
    except NotCompilable:
        if not python_blocks:
            raise
        return python_stand_in(sys, index)
    if emitter_for(block) is None and python_blocks:
        return python_stand_in(sys, index)
    return block


def diagram_layout(diagram: Any, python_blocks: bool = False) -> DiagramLayout:
    """Where each block of ``diagram`` has its states, signals and parameters.

    Parameters
    ----------
    diagram : control.InterconnectedSystem or KernelSystem
    python_blocks : bool
        A block without C becomes a call back into Python.

    Returns
    -------
    DiagramLayout
    """
    return _layout(diagram, python_blocks)


def _layout(diagram: Any, python_blocks: bool = False) -> DiagramLayout:
    subsystems = _subsystems(diagram)
    blocks = [_compiled_block(sys, b, python_blocks) for b, sys in enumerate(subsystems)]
    layout = DiagramLayout(
        blocks,
        _offsets([len(b.states) for b in blocks]),
        _offsets([len(b.inputs) for b in blocks]),
        _offsets([len(b.outputs) for b in blocks]),
    )
    offset = 0
    for blk in blocks:
        fields = []
        for key, value in blk.params.items():
            size = field_size(value)
            fields.append((key, offset, size))
            offset += size
        if not blk.params:
            offset += 1  # the struct's unused entry
        layout.param_fields.append(fields)
    layout.n_params = offset
    return layout


def _maps(diagram: Any, layout: DiagramLayout) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if isinstance(diagram, ct.InterconnectedSystem):
        return (np.asarray(diagram.connect_map, float), np.asarray(diagram.input_map, float),
                np.asarray(diagram.output_map, float))
    blk = layout.blocks[0]
    nu, ny = len(blk.inputs), len(blk.outputs)
    return np.zeros((nu, ny)), np.eye(nu), np.eye(ny)


def _evaluation_order(
    blocks: list[KernelBlock], connect: np.ndarray, in_off: list[int], out_off: list[int]
) -> list[int]:
    """Blocks in an order where every feedthrough block follows its sources."""
    nblk = len(blocks)
    out_owner = np.empty(connect.shape[1], dtype=int)
    for b in range(nblk):
        out_owner[out_off[b] : out_off[b] + len(blocks[b].outputs)] = b
    deps: list[set[int]] = [set() for _ in range(nblk)]
    for b, blk in enumerate(blocks):
        if not blk.feedthrough:
            continue
        rows = connect[in_off[b] + np.asarray(_direct_rows(blk), dtype=int)]
        for col in np.nonzero(np.any(rows != 0, axis=0))[0]:
            deps[b].add(int(out_owner[col]))
    order: list[int] = []
    done: set[int] = set()
    pending = list(range(nblk))
    while pending:
        ready = [b for b in pending if deps[b] <= done or not blocks[b].feedthrough]
        ready = [b for b in ready if b not in done]
        if not ready:
            names = ", ".join(blocks[b].name for b in pending)
            raise ValueError(f"algebraic loop between feedthrough blocks: {names}")
        for b in ready:
            order.append(b)
            done.add(b)
        pending = [b for b in pending if b not in done]
    return order


def _direct_rows(blk: KernelBlock) -> list[int]:
    """Indices of the inputs ``blk``'s outputs depend on (all, unless it declares some)."""
    if blk.direct_inputs is None:
        return list(range(len(blk.inputs)))
    return [blk.inputs.index(label) for label in blk.direct_inputs]


def _partly_direct(blk: KernelBlock) -> bool:
    """A feedthrough block whose outputs depend on some of its inputs only."""
    return blk.feedthrough and len(_direct_rows(blk)) < len(blk.inputs)


def _order(layout: DiagramLayout, connect: np.ndarray) -> list[int]:
    """Blocks in an order where every feedthrough block follows its sources."""
    return _evaluation_order(layout.blocks, connect, layout.input_offsets,
                             layout.output_offsets)


def _sum(terms: list[tuple[float, str]]) -> str:
    if not terms:
        return "0.0"
    parts = []
    for gain, ref in terms:
        if gain == 1.0:
            parts.append(ref)
        elif gain == -1.0:
            parts.append(f"-{ref}")
        else:
            parts.append(f"{gain!r} * {ref}")
    return " + ".join(parts).replace("+ -", "- ")


def _row_terms(connect_row: np.ndarray, input_row: np.ndarray) -> list[tuple[float, str]]:
    terms = [(float(g), f"ys[{c}]") for c in np.nonzero(connect_row)[0]
             for g in [connect_row[c]]]
    terms += [(float(g), f"U[{c}]") for c in np.nonzero(input_row)[0] for g in [input_row[c]]]
    return terms


def _block_sources(layout: DiagramLayout) -> tuple[list[str], list[str], list[CBlock]]:
    """Per block the C name of its law, and the distinct definitions, deduplicated."""
    names, definitions, emitted = [], [], []
    seen: dict[str, str] = {}
    for blk in layout.blocks:
        c = emit_block(blk)
        text = params_struct(blk) + c.source
        digest = hashlib.sha256(text.encode()).hexdigest()[:12]
        if text not in seen:
            seen[text] = f"fjb_{digest}_"
            definitions.append(text.replace("SELF_", seen[text]))
        names.append(seen[text])
        emitted.append(c)
    return names, definitions, emitted


@dataclass
class DiagramCore:
    """The parts of a diagram's C that do not depend on how it is exported.

    Attributes
    ----------
    layout : DiagramLayout
    emitted : list of CBlock
        Each block's C (with the ``SELF_`` prefix).
    models : list of ModelSource
        The robot models the blocks use, once each.
    runtime : list of str
        The runtime files (:func:`fjctl.ccore.emitters.runtime_source`) they use.
    body : list of str
        The statements of ``fj_diagram_eval``: each block called in dependency
        order with its inputs assembled, then the diagram's outputs.
    n_inputs, n_outputs : int
        The diagram's external inputs and outputs.
    """

    layout: DiagramLayout
    emitted: list[CBlock]
    models: list[ModelSource]
    runtime: list[str]
    body: list[str]
    n_inputs: int
    n_outputs: int

    @property
    def locals(self) -> str:
        """The declarations of ``fj_diagram_eval``'s signal buffers."""
        blocks = self.layout.blocks
        nu_all = sum(len(b.inputs) for b in blocks)
        ny_all = sum(len(b.outputs) for b in blocks)
        max_nx = max([len(b.states) for b in blocks] + [1])
        max_ny = max([len(b.outputs) for b in blocks] + [1])
        return (f"    double us[{max(nu_all, 1)}], ys[{max(ny_all, 1)}];\n"
                f"    double scratch[{max_nx}], yscratch[{max_ny}];\n"
                "    (void)U; (void)scratch; (void)yscratch; (void)x; (void)dx;")


def diagram_core(diagram: Any, names: list[str], fields: list[str], *,
                 python_blocks: bool = False, layout: DiagramLayout | None = None,
                 emitted: list[CBlock] | None = None) -> DiagramCore:
    """The blocks' C and the evaluation of a diagram, with given C names.

    Parameters
    ----------
    diagram : control.InterconnectedSystem or KernelSystem
    names : list of str
        The C prefix of each block's functions (``<prefix>eval``, ...), in
        the order of the diagram's blocks.
    fields : list of str
        The member of the params struct ``P`` that holds each block's parameters.
    python_blocks : bool
        As for :func:`diagram_source`.
    layout : DiagramLayout, optional
        The diagram's layout, if already computed.
    emitted : list of CBlock, optional
        The blocks' C, if already emitted.

    Returns
    -------
    DiagramCore

    Raises
    ------
    NotCompilable, ValueError
        As :func:`diagram_source`.
    """
    layout = _layout(diagram, python_blocks) if layout is None else layout
    connect, input_map, output_map = _maps(diagram, layout)
    if emitted is None:
        emitted = [emit_block(blk) for blk in layout.blocks]
    has_output = ["SELF_output(" in c.source for c in emitted]
    # A block whose outputs depend on some of its inputs only (the discrete
    # EKF: the measurement, not the torque) may give them from those alone.
    has_direct = ["SELF_direct_output(" in c.source for c in emitted]
    models: dict[str, ModelSource] = {}
    runtime: list[str] = []
    for c in emitted:
        for model in c.models:
            models.setdefault(model.prefix, model)
        runtime += [r for r in c.runtime if r not in runtime]
    order = _order(layout, connect)
    blocks = layout.blocks
    ny_all = sum(len(b.outputs) for b in blocks)

    def inputs_of(b: int, rows: list[int] | None = None) -> list[str]:
        lines = []
        for i in range(len(blocks[b].inputs)) if rows is None else rows:
            row = layout.input_offsets[b] + i
            lines.append(f"    us[{row}] = {_sum(_row_terms(connect[row], input_map[row]))};")
        return lines

    def refs(b: int) -> tuple[str, str, str, str, str]:
        x = f"x + {layout.state_offsets[b]}" if blocks[b].states else "x"
        dx = f"dx + {layout.state_offsets[b]}" if blocks[b].states else "scratch"
        return (x, dx, f"us + {layout.input_offsets[b]}", f"ys + {layout.output_offsets[b]}",
                f"&P->{fields[b]}")

    out_owner = np.zeros(ny_all, dtype=int)
    for b, blk in enumerate(blocks):
        out_owner[layout.output_offsets[b]: layout.output_offsets[b] + len(blk.outputs)] = b
    body: list[str] = []
    known: set[int] = set()
    deferred: list[int] = []
    for b in order:
        blk = blocks[b]
        x, dx, u, y, p = refs(b)
        if not blk.feedthrough and has_output[b]:
            body.append(f"    {names[b]}output(t, {x}, {p}, {y});  /* {blk.name} */")
            if blk.states:
                deferred.append(b)
        elif has_direct[b] and blk.states and _partly_direct(blk):
            # its direct inputs are known (the order); the rest come in pass two
            body += inputs_of(b, _direct_rows(blk))
            body.append(f"    {names[b]}direct_output(t, {x}, {u}, {p}, {y});  /* {blk.name} */")
            deferred.append(b)
        else:
            body += inputs_of(b)
            rows = connect[layout.input_offsets[b]: layout.input_offsets[b] + len(blk.inputs)]
            sources = {int(out_owner[c]) for c in np.nonzero(np.any(rows != 0, axis=0))[0]}
            ready = sources <= known
            body.append(f"    {names[b]}eval(t, {x}, {u}, {p}, {dx if ready else 'scratch'}, "
                        f"{y});  /* {blk.name} */")
            if blk.states and not ready:
                deferred.append(b)
        known.add(b)
    for b in deferred:
        blk = blocks[b]
        x, dx, u, y, p = refs(b)
        body += inputs_of(b)
        body.append(f"    {names[b]}eval(t, {x}, {u}, {p}, {dx}, yscratch);  /* {blk.name} */")
    for r in range(output_map.shape[0]):
        terms = [(float(output_map[r, c]), f"ys[{c}]") for c in np.nonzero(output_map[r])[0]]
        body.append(f"    y[{r}] = {_sum(terms)};")
    return DiagramCore(layout, emitted, list(models.values()), runtime, body,
                       int(input_map.shape[1]), int(output_map.shape[0]))


def diagram_source(diagram: Any, integrators: bool = True,
                   python_blocks: bool = False) -> tuple[str, DiagramLayout]:
    """The C translation unit of a diagram of fjctl blocks.

    Parameters
    ----------
    diagram : control.InterconnectedSystem or KernelSystem
    integrators : bool
        Include what the C integrators need (``fjctl_loop_*``) and
        ``fjctl_outputs`` (for a diagram with states).
    python_blocks : bool
        A block without C becomes a call back into Python
        (:mod:`fjctl.ccore.python_blocks`) instead of an error.

    Returns
    -------
    source : str
        C99 source exporting ``fjctl_params_size`` and ``fjctl_eval`` (and,
        with ``integrators``, ``fjctl_work_size``, ``fjctl_integrate`` and
        ``fjctl_outputs``; for a discrete diagram, :func:`is_discrete`,
        ``fjctl_step_samples``).
    layout : DiagramLayout

    Raises
    ------
    NotCompilable
        If a block has no C emitter (and ``python_blocks`` is false).
    ValueError
        For an algebraic loop between feedthrough blocks.
    """
    layout = _layout(diagram, python_blocks)
    names, definitions, emitted = _block_sources(layout)
    blocks = layout.blocks
    core = diagram_core(diagram, names, [f"b{b}" for b in range(len(blocks))],
                        python_blocks=python_blocks, layout=layout, emitted=emitted)
    models, runtime = core.models, core.runtime
    body = core.body
    struct = "typedef struct {\n" + "".join(
        f"    {names[b]}params b{b};  /* {blk.name} */\n" for b, blk in enumerate(blocks)
    ) + "} fj_diagram_params;\n"
    parts = [
        "/* Generated by fjctl.ccore.diagram - one translation unit per diagram. */",
        "#include <math.h>", "#include <stddef.h>", "#include <string.h>", "",
        *[m.source for m in models],
        *[runtime_source(r) for r in runtime],
        *definitions,
        struct,
        f"typedef char fj_params_are_doubles[(sizeof(fj_diagram_params) == "
        f"{layout.n_params} * sizeof(double)) ? 1 : -1];",
        "",
        "size_t fjctl_params_size(void);",
        f"size_t fjctl_params_size(void) {{ return {layout.n_params}; }}",
        "",
        "static void fj_diagram_eval(double t, const double *x, const double *U,",
        "                            const fj_diagram_params *P, double *dx, double *y) {",
        core.locals,
        *body,
        "}",
        "",
        "/* The flat params buffer read as the struct it lays out (doubles only, the",
        " * same order), in place: a copy on the stack overflows it for the signals",
        " * whose samples are parameters (noise over a long run). */",
        "static const fj_diagram_params *fj_params_of(const double *theta) {",
        "    return (const fj_diagram_params *)(const void *)theta;",
        "}",
        "",
        "void fjctl_eval(double t, const double *x, const double *U, const double *theta,",
        "                double *dx, double *y);",
        "void fjctl_eval(double t, const double *x, const double *U, const double *theta,",
        "                double *dx, double *y) {",
        "    fj_diagram_eval(t, x, U, fj_params_of(theta), dx, y);",
        "}",
        "",
        "/* count evaluations at the same point, for timing one inside C (no call",
        " * overhead); the volatile pointer makes each one read x again. */",
        "void fjctl_eval_repeat(long count, double t, const double *x, const double *U,",
        "                       const double *theta, double *dx, double *y);",
        "void fjctl_eval_repeat(long count, double t, const double *x, const double *U,",
        "                       const double *theta, double *dx, double *y) {",
        "    const fj_diagram_params *P = fj_params_of(theta);",
        "    for (long k = 0; k < count; ++k) {",
        "        const double *volatile point = x;",
        "        fj_diagram_eval(t, point, U, P, dx, y);",
        "    }",
        "}",
        "",
    ]
    nx = sum(len(b.states) for b in blocks)
    if integrators and nx:
        parts += [_integration_glue(
            nx, core.n_outputs, core.n_inputs)]
    if is_discrete(diagram):
        parts += [_stepping_glue(nx, core.n_outputs, core.n_inputs)]
    return "\n".join(parts), layout


def is_discrete(diagram: Any) -> bool:
    """Whether ``diagram`` is a discrete-time system with a sampling period (``dt > 0``).

    Its blocks' ``eval`` then give the state at the next sample in ``dx``
    (python-control's convention), and its translation unit exports
    ``fjctl_step_samples`` (:mod:`fjctl.ccore.stepping`).

    Parameters
    ----------
    diagram : control.InputOutputSystem

    Returns
    -------
    bool
        False for a continuous-time system and for ``dt=True`` (no period).
    """
    dt = getattr(diagram, "dt", 0)
    return dt is not None and dt is not True and dt is not False and float(dt) > 0


def _stepping_glue(nx: int, ny: int, nu: int) -> str:
    """``fjctl_step_samples``: the loop over the samples of a discrete diagram.

    The C twin of :func:`fjctl.integrators.stepping.step_samples` (and of
    the Python loop of :func:`fjctl.closedloop.sampled.step_interpreted`):
    at each sample ``k`` one evaluation of the diagram gives the outputs at
    ``t_k`` and the state at ``t_{k+1}``; every ``stride``-th sample's state
    (before the step) and outputs are recorded; the new state is checked
    against its bound (a non-finite entry is outside any), and the loop
    stops on the first that is not, or after ``max_steps`` samples.
    """
    rows = max(ny, 1)
    return f"""
#define FJ_STEP_RUNNING 0
#define FJ_STEP_FINISHED 1
#define FJ_STEP_OUT_OF_BOUNDS -2

/* states (nx, columns) and outputs (ny, columns) row-major, one signal per
 * row, columns = (n_samples - 1) / stride + 1: the layout of
 * control.TimeResponseData, so that the recording is not transposed (a copy
 * of the whole run into fresh memory) afterwards; x holds the
 * state of sample k0 and, on return, that of sample *k_out (the offending
 * one for OUT_OF_BOUNDS, its entry *index_out); x_last the state of the
 * sample before it. */
int fjctl_step_samples(const double *times, long n_samples, long stride, double *x,
                       double *x_last, const double *theta, const double *bound,
                       double *states, double *outputs, long k0, long max_steps,
                       long *k_out, long *index_out);
int fjctl_step_samples(const double *times, long n_samples, long stride, double *x,
                       double *x_last, const double *theta, const double *bound,
                       double *states, double *outputs, long k0, long max_steps,
                       long *k_out, long *index_out) {{
    static const int nx = {nx};
    const fj_diagram_params *P = fj_params_of(theta);
    double U[{max(nu, 1)}] = {{0.0}}, y[{rows}], xn[{max(nx, 1)}];
    long last = n_samples - 1, k = k0;
    /* not k0 + max_steps, which may overflow */
    long end = max_steps >= n_samples - k0 ? n_samples : k0 + max_steps;
    size_t columns = (size_t)((n_samples - 1) / stride + 1);
    *index_out = -1;
    while (k < end) {{
        int bad = -1;
        fj_diagram_eval(times[k], x, U, P, xn, y);
        if (k % stride == 0) {{
            size_t column = (size_t)(k / stride);
            for (int i = 0; i < nx; ++i)
                states[(size_t)i * columns + column] = x[i];
            for (int i = 0; i < {ny}; ++i)
                outputs[(size_t)i * columns + column] = y[i];
        }}
        if (k == last) {{
            *k_out = n_samples;
            return FJ_STEP_FINISHED;
        }}
        for (int i = 0; i < nx; ++i)
            if (!(fabs(xn[i]) <= bound[i])) {{
                bad = i;
                break;
            }}
        for (int i = 0; i < nx; ++i) {{
            x_last[i] = x[i];
            x[i] = xn[i];
        }}
        k += 1;
        if (bad >= 0) {{
            *k_out = k;
            *index_out = bad;
            return FJ_STEP_OUT_OF_BOUNDS;
        }}
    }}
    *k_out = k;
    return k >= n_samples ? FJ_STEP_FINISHED : FJ_STEP_RUNNING;
}}
"""


def _integration_glue(nx: int, ny: int, nu: int) -> str:
    """The closed loop's right-hand side for the integrators, and ``fjctl_outputs``.

    The integrators live in a library of their own, compiled once per machine
    (:func:`integrator_library`); they call ``fjctl_loop_rhs`` through its
    address with a ``fj_loop`` context that ``fjctl_loop_init`` fills.  They
    call the right-hand side through a pointer in any case, so keeping them
    out of the diagram's translation unit costs no inlining, and a new
    diagram compiles only its own code.
    """
    return f"""
/* The closed loop: no external inputs (zeros). */
typedef struct {{ fj_diagram_params P; double U[{max(nu, 1)}]; double y[{max(ny, 1)}]; }} fj_loop;

size_t fjctl_loop_size(void);
size_t fjctl_loop_size(void) {{ return sizeof(fj_loop); }}

void fjctl_loop_init(void *ctx, const double *theta);
void fjctl_loop_init(void *ctx, const double *theta) {{
    fj_loop *loop = (fj_loop *)ctx;
    memcpy(&loop->P, theta, sizeof loop->P);
    memset(loop->U, 0, sizeof loop->U);
}}

void fjctl_loop_rhs(void *ctx, double t, const double *x, double *dx);
void fjctl_loop_rhs(void *ctx, double t, const double *x, double *dx) {{
    fj_loop *loop = (fj_loop *)ctx;
    fj_diagram_eval(t, x, loop->U, &loop->P, dx, loop->y);
}}

void fjctl_outputs(int n_eval, const double *t_eval, const double *x_eval,
                   const double *theta, double *y_eval);
void fjctl_outputs(int n_eval, const double *t_eval, const double *x_eval,
                   const double *theta, double *y_eval) {{
    double dx[{nx}], U[{max(nu, 1)}] = {{0.0}};
    for (int k = 0; k < n_eval; ++k)
        fj_diagram_eval(t_eval[k], x_eval + (size_t)k * {nx}, U, fj_params_of(theta), dx,
                        y_eval + (size_t)k * {max(ny, 1)});
}}
"""


class CDiagram:
    """A diagram compiled to C.

    Parameters
    ----------
    diagram : control.InterconnectedSystem or KernelSystem
        The diagram (kept: its ``params`` are the defaults).
    library : Library
    layout : DiagramLayout
    source : str
    """

    def __init__(self, diagram: Any, library: Library, layout: DiagramLayout,
                 source: str) -> None:
        self._diagram: Any = diagram
        self._diagram_ref: Any = None
        self.library = library
        self.layout = layout
        self.source = source
        self.nstates = sum(len(b.states) for b in layout.blocks)
        self.ninputs = int(diagram.ninputs)
        self.noutputs = int(diagram.noutputs)
        self._buffers: dict[str, np.ndarray] = {}
        subsystems = _subsystems(diagram)
        python = {b: subsystems[b] for b, blk in enumerate(layout.blocks)
                  if blk.kernel_key and blk.kernel_key[0] == PYTHON_KEY}
        #: The call back into Python of the blocks without C (None if all have C).
        self.callbacks = PythonCallbacks(library.ffi, python) if python else None

    @property
    def diagram(self) -> Any:
        """The diagram this C was compiled from.

        Raises
        ------
        ReferenceError
            When it is held weakly (:meth:`hold_diagram_weakly`) and gone.
        """
        if self._diagram is not None:
            return self._diagram
        diagram = self._diagram_ref()
        if diagram is None:
            raise ReferenceError("the diagram this C was compiled from no longer exists")
        return diagram

    def hold_diagram_weakly(self) -> None:
        """Keep only a weak reference to the diagram.

        For a cache keyed weakly by the diagram (:func:`fjctl.closedloop.compiled.compiled_loop`):
        a value that held its key strongly would keep both alive for ever,
        one loop's C source and matrices per study run.
        """
        import weakref

        if self._diagram is not None:
            self._diagram_ref = weakref.ref(self._diagram)
            self._diagram = None

    def raise_pending(self) -> None:
        """Raise what a Python block raised during the last C call, if anything.

        Raises
        ------
        BaseException
            The block's own exception (see :mod:`fjctl.ccore.python_blocks`).
        """
        if self.callbacks is not None:
            self.callbacks.raise_pending()

    @property
    def python_blocks(self) -> list[str]:
        """Names of the blocks called back into Python (:mod:`fjctl.ccore.python_blocks`)."""
        if self.callbacks is None:
            return []
        return [s.name for s in self.callbacks.subsystems.values()]

    def pack(self, params: Mapping[str, Any] | None = None) -> np.ndarray:
        """The flat params buffer (the C struct's memory) for ``params``.

        Parameters
        ----------
        params : dict, optional
            Overrides of ``diagram.params`` (prefixed keys, as for
            :func:`control.input_output_response`); checked as each block
            checks them.

        Returns
        -------
        ndarray, shape (n_params,)
        """
        merged = dict(getattr(self.diagram, "params", {}) or {})
        if params:
            merged.update(params)
        theta = np.zeros(self.layout.n_params)
        for blk, fields in zip(self.layout.blocks, self.layout.param_fields, strict=True):
            for (_key, offset, _size), value in zip(fields, blk.pack(merged), strict=True):
                flat = value.reshape(-1)
                theta[offset: offset + flat.size] = flat
        if self.callbacks is not None:
            # the Python blocks get the simulation's parameters, and their
            # stand-ins the callback's address, in the bits of their handle
            self.callbacks.prepare(dict(params or {}), getattr(self.diagram, "params", {}))
            bits = theta.view(np.uint64)
            for blk, fields in zip(self.layout.blocks, self.layout.param_fields, strict=True):
                if blk.kernel_key and blk.kernel_key[0] == PYTHON_KEY:
                    bits[fields[0][1]] = self.callbacks.address
        return theta

    def evaluate(self, t: float, x: Any, u: Any = (), theta: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray]:
        """``(dx/dt, y)`` of the diagram at ``(t, x, u)``, computed in C.

        Parameters
        ----------
        t : float
        x : array_like, shape (nstates,)
        u : array_like, shape (ninputs,)
        theta : ndarray, optional
            From :meth:`pack`; default the diagram's own parameters.

        Returns
        -------
        dx, y : ndarray
        """
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(np.zeros(self.ninputs) if len(u) == 0 else u, dtype=float)
        if x.shape != (self.nstates,):
            raise ValueError(f"x must have shape ({self.nstates},), got {x.shape}")
        if u.shape != (self.ninputs,):
            raise ValueError(f"u must have shape ({self.ninputs},), got {u.shape}")
        if theta is None:
            theta = self._buffers.get("default")
            if theta is None:
                theta = self._buffers["default"] = self.pack()
        dx = np.empty(max(self.nstates, 1))
        y = np.empty(max(self.noutputs, 1))
        ffi = self.library.ffi
        ptr = ffi.cast
        self.library.lib.fjctl_eval(
            float(t), ptr("double *", x.ctypes.data), ptr("double *", u.ctypes.data),
            ptr("double *", theta.ctypes.data), ptr("double *", dx.ctypes.data),
            ptr("double *", y.ctypes.data))
        self.raise_pending()
        return dx[: self.nstates], y[: self.noutputs]

    def evaluation_time(self, t: float, x: Any, u: Any = (), theta: np.ndarray | None = None,
                        *, count: int = 10000) -> float:
        """CPU time (s) of ``count`` evaluations at ``(t, x, u)``, looped inside C.

        One call from Python runs them all (``fjctl_eval_repeat``), so the
        figure holds no call overhead; the clock is the calling thread's CPU
        time (:func:`time.thread_time`).

        Parameters
        ----------
        t : float
        x : array_like, shape (nstates,)
        u : array_like, shape (ninputs,)
        theta : ndarray, optional
            From :meth:`pack`; default the diagram's own parameters.
        count : int
            Evaluations (>= 1).

        Returns
        -------
        float
            Seconds for all ``count``; divide for one.
        """
        import time

        if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
            raise ValueError(f"count must be a positive int, got {count!r}")
        x = np.ascontiguousarray(x, dtype=float)
        u = np.ascontiguousarray(np.zeros(self.ninputs) if len(u) == 0 else u, dtype=float)
        if x.shape != (self.nstates,) or u.shape != (self.ninputs,):
            raise ValueError(f"x and u must have shapes ({self.nstates},) and "
                             f"({self.ninputs},), got {x.shape} and {u.shape}")
        theta = np.ascontiguousarray(self.pack() if theta is None else theta, dtype=float)
        dx = np.empty(max(self.nstates, 1))
        y = np.empty(max(self.noutputs, 1))
        ptr = self.library.ffi.cast
        start = time.thread_time()
        self.library.lib.fjctl_eval_repeat(
            int(count), float(t), ptr("double *", x.ctypes.data),
            ptr("double *", u.ctypes.data), ptr("double *", theta.ctypes.data),
            ptr("double *", dx.ctypes.data), ptr("double *", y.ctypes.data))
        return time.thread_time() - start

    def compare(self, t: float, x: Any, u: Any = (),
                params: Mapping[str, Any] | None = None) -> float:
        """Largest relative difference between the C and the interpreted evaluation.

        Relative to the magnitude of each vector (derivative, outputs), so that
        an entry that is zero by cancellation does not dominate.

        Parameters
        ----------
        t : float
        x, u : array_like
        params : dict, optional

        Returns
        -------
        float
        """
        u = np.zeros(self.ninputs) if len(u) == 0 else np.asarray(u, float)
        dx, y = self.evaluate(t, x, u, self.pack(params))
        ref_dx = np.asarray(self.diagram.dynamics(t, x, u, params), float).reshape(-1)
        ref_y = np.asarray(self.diagram.output(t, x, u, params), float).reshape(-1)
        worst = 0.0
        for got, ref in ((dx, ref_dx), (y, ref_y)):
            if ref.size:
                scale = max(float(np.max(np.abs(ref))), np.finfo(float).tiny)
                worst = max(worst, float(np.max(np.abs(got - ref))) / scale)
        return worst


def compile_diagram(diagram: Any, *, check: bool = True, python_blocks: bool = False
                    ) -> CDiagram:
    """Compile a diagram of fjctl blocks to C.

    Parameters
    ----------
    diagram : control.InterconnectedSystem or KernelSystem
    check : bool
        Compare the compiled evaluation with the interpreted one at the
        initial state (``diagram``'s blocks' ``x0``) before returning.

    python_blocks : bool
        Call the blocks without C back into Python
        (:mod:`fjctl.ccore.python_blocks`) instead of refusing the diagram.

    Returns
    -------
    CDiagram

    Raises
    ------
    NotCompilable
        If a block has no C emitter (and ``python_blocks`` is false).
    RuntimeError
        If the check finds the two evaluations apart by more than
        :data:`CHECK_RTOL`.
    """
    source, layout = diagram_source(diagram, python_blocks=python_blocks)
    cdef = _CDEF + _INTEGRATE_CDEF + (_STEPPING_CDEF if is_discrete(diagram) else "")
    library = build_library(source, cdef, name="diagram")
    compiled = CDiagram(diagram, library, layout, source)
    if int(library.lib.fjctl_params_size()) != layout.n_params:
        raise RuntimeError("compiled diagram's params struct does not match its layout")
    if check:
        x0 = np.concatenate([b.x0 for b in layout.blocks]) if compiled.nstates else np.zeros(0)
        error = compiled.compare(0.0, x0)
        if not error <= CHECK_RTOL:
            raise RuntimeError(f"compiled diagram differs from the interpreted one at x0: "
                               f"relative error {error:.3g} > {CHECK_RTOL:g}")
    return compiled
