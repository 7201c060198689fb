"""Fuse a diagram of kernel blocks into one compiled right-hand side.

:func:`control.interconnect` evaluates a diagram block by block in Python:
every right-hand-side call walks the subsystems several times, builds
input vectors with matrix products and calls each block's functions.  For
the stiff flexible-joint loop (``K = 1e4``) a simulation needs ~1e5 such
calls, so that overhead dominates.  :func:`fuse` reads the same diagram --
its subsystems, ``connect_map``, ``input_map`` and ``output_map`` -- and
generates a single function that evaluates every block's compiled kernels
in dependency order and wires their signals with straight-line code; numba
compiles it.  The result is still a :class:`control.NonlinearIOSystem`
with the same states, inputs, outputs and parameters as the diagram, so
:func:`control.input_output_response` simulates it unchanged.

The blocks' kernels are compiled once per block type and cached on disk
(:mod:`fjctl.blocks`), so fusing a diagram compiles only its wiring, which
calls the kernels through their addresses and holds none of their machine
code.  The wiring is cached too: the generated source is written to
``<cache_dir>/fused/<digest>.py`` (see :func:`fjctl._cache.cache_dir`) and
numba caches its machine code beside it (or under ``NUMBA_CACHE_DIR``).
The digest covers the generated source, the kernels' signatures, this
module and the numba, numpy and Python versions, so a new structure or a
new release compiles afresh, while an edit to a block's code recompiles
that block's kernels only.

Blocks that are not fjctl's stay inside the compiled loop
(:mod:`fjctl.foreign`): a linear python-control block is evaluated from its
matrices by a compiled kernel, any other one is called from the compiled
code in Python.  :attr:`FusedSystem.kinds` and
:meth:`FusedSystem.fusion_report` say which block runs how.
"""

from __future__ import annotations

import ast
import functools
import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import control as ct
import numpy as np

from ._cache import cache_dir, digest, import_file, optimisation_level, toolchain, write_once
from ._linearize import NamedLinearization
from .blocks import KernelBlock, kernel_block_of

__all__ = ["FUSED_RTOL", "FusedComparison", "FusedSystem", "FusionError", "fuse"]

_FUSED_CACHE: dict[tuple[Any, ...], tuple[Any, ...]] = {}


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


def _kernel_names(
    blocks: list[KernelBlock], one_pass: list[bool], in_python: list[bool]
) -> list[str]:
    """Names of the kernels the generated code calls, in the order of their addresses in ``TH``.

    ``ev<b>`` for a block evaluated in one pass, else ``out<b>`` and (with
    states) ``upd<b>``; none for a block called in Python.
    """
    names = []
    for b, blk in enumerate(blocks):
        if in_python[b]:
            continue
        if one_pass[b]:
            names.append(f"ev{b}")
        else:
            names.append(f"out{b}")
            if blk.states:
                names.append(f"upd{b}")
    return names


def _generate_source(
    sys: ct.InterconnectedSystem,
    blocks: list[KernelBlock],
    one_pass: list[bool],
    in_python: list[bool] | None = None,
) -> str:
    """Python source of ``fused_eval(t, x, U, TH)``: the derivative and the outputs.

    ``TH`` holds the blocks' parameters, flattened in block order, then one
    entry per block input: the scratch space the wiring writes the blocks'
    inputs to, then the addresses of the kernels it calls, in the order of
    :func:`_kernel_names` (:func:`_flatten` appends both).  The kernels are
    called through these addresses (``_kernel_at``), with the signatures
    set as the globals ``_fn_<name>``.

    Signals are wired with scalar assignments, a run of consecutive entries
    copied from consecutive entries with one gain as a loop (see
    :func:`_assignments`), and results are joined with ``np.concatenate``:
    numba compiles slice assignments (``a[i:j] = b``) with a shape check
    each, which makes compilation several times slower.
    Blocks flagged in ``one_pass`` are evaluated once by their ``evaluate``
    kernel (``ev<b>``), which returns the state derivative and the outputs.
    Blocks flagged in ``in_python`` (foreign nonlinear blocks, see
    :mod:`fjctl.foreign`) are called in numba's object mode: ``pyout<b>``
    and ``pyupd<b>`` take copies of their state and inputs (so Python never
    holds a borrowed view) and return fresh vectors.
    """
    in_python = in_python or [False] * len(blocks)
    connect, inmap, outmap = sys.connect_map, sys.input_map, sys.output_map
    nblk = len(blocks)
    in_off, out_off, st_off = [0] * nblk, [0] * nblk, [0] * nblk
    ni = no = ns = 0
    for b, blk in enumerate(blocks):
        in_off[b], out_off[b], st_off[b] = ni, no, ns
        ni, no, ns = ni + len(blk.inputs), no + len(blk.outputs), ns + len(blk.states)
    order = _evaluation_order(blocks, connect, in_off, out_off)
    out_owner = [(b, k) for b, blk in enumerate(blocks) for k in range(len(blk.outputs))]
    in_owner = [(b, k) for b, blk in enumerate(blocks) for k in range(len(blk.inputs))]

    def borrowed(base: str, start: int, shape: tuple[int, ...]) -> str:
        return f"_borrow({base}, {start}, {shape!r})"

    n_params = sum(value.size for blk in blocks for value in blk.params.values())
    # The kernels are called through their addresses, read from TH where
    # they are called: the wiring then holds none of their machine code.
    # numba links a callee it calls directly into its caller, and optimises
    # and emits all of it again there, for every diagram; an address known
    # only at run time also keeps the wiring cacheable on disk (a constant
    # address would not).
    # A diagram with a block called in Python links its kernels: with numba
    # 0.68, a call through an address in a function with an object-mode
    # region fails LLVM's verifier.  Such a diagram is compiled for its
    # process only anyway.
    linked = any(in_python)
    address_of = {name: n_params + ni + j
                  for j, name in enumerate(_kernel_names(blocks, one_pass, in_python))}

    def kernel(name: str) -> str:
        return name if linked else f"_kernel_at(_fn_{name}, TH, {address_of[name]})"

    def input_view(b: int) -> str:
        # every block's inputs are a view of the scratch tail of TH (zeroed
        # at the start of each evaluation), after the n_params parameters
        return f"    u{b} = {borrowed('TH', n_params + in_off[b], (len(blocks[b].inputs),))}"

    def block_inputs(b: int, rows: list[int] | None = None) -> list[str]:
        blk = blocks[b]
        wired = []
        for i in range(len(blk.inputs)) if rows is None else rows:
            row = in_off[b] + i
            terms = [(float(connect[row, j]), f"y{out_owner[j][0]}", out_owner[j][1])
                     for j in np.nonzero(connect[row])[0]]
            terms += [(float(inmap[row, j]), "U", int(j)) for j in np.nonzero(inmap[row])[0]]
            wired.append((i, terms))
        return [input_view(b), *_assignments(f"u{b}", wired)]

    # Parameters arrive as one flat vector (one array to unbox per call
    # instead of one per parameter); each block's tuple is rebuilt from
    # views.  The views of TH, x and of the block inputs' buffer are
    # borrowed arrays (_borrow, no reference count) rather than slices: every
    # slice holds a counted reference to its base, and every array a kernel
    # passes on is counted again at each call, with an atomic operation each
    # time.
    #
    # The invariant that makes borrowing safe (checked by
    # _check_borrowing_invariant on every generated source): a borrowed view
    # is only ever taken of an *argument* of the function that takes it.
    # The caller holds its own reference to an argument until the call
    # returns, so no view outlives its memory.  A view of a local array would
    # not be safe: numba frees a local after its last *direct* use, which
    # may come before the last use of the views -- the block inputs' buffer
    # was once such a local, and later blocks read freed memory.  The buffer
    # is therefore scratch space at the end of the argument TH (see
    # FusedSystem: the parameters, then one entry per block input), zeroed
    # at the start of every evaluation.  One function, not a wrapper owning
    # a buffer around a core: numba links a callee's code into its caller and
    # compiles it again there.  Nothing borrowed is returned: the results are
    # fresh arrays (concatenate, zeros).
    offset = 0
    theta_lines = []
    for b, blk in enumerate(blocks):
        views = []
        for value in blk.params.values():
            views.append(borrowed("TH", offset, tuple(value.shape)))
            offset += value.size
        joined = ", ".join(views) + ("," if len(views) == 1 else "")
        theta_lines.append(f"    th{b} = ({joined})")

    def python_call(target: str, function: str, b: int) -> list[str]:
        return [
            f"    xc{b}, uc{b} = x{b}.copy(), u{b}.copy()",
            f'    with objmode({target}="float64[::1]"):',
            f"        {target} = {function}(t, xc{b}, uc{b})",
        ]

    def outputs_body() -> list[str]:
        lines = list(theta_lines)
        for b in range(nblk):
            lines.append(f"    x{b} = {borrowed('x', st_off[b], (len(blocks[b].states),))}")
        for b in order:
            blk = blocks[b]
            # a block without feedthrough gives its outputs before its inputs
            # are wired (its part of ubuf is still zero then)
            # a block whose outputs depend on some inputs only (a discrete
            # EKF) gets those first; the rest are wired for its update below
            if blk.feedthrough:
                lines += block_inputs(b, _direct_rows(blk) if _partly_direct(blk) else None)
            else:
                lines.append(input_view(b))
            if in_python[b]:
                lines += python_call(f"y{b}", f"pyout{b}", b)
            elif one_pass[b]:
                lines.append(f"    dx{b}, y{b} = {kernel(f'ev{b}')}(t, x{b}, u{b}, th{b})")
            else:
                lines.append(f"    y{b} = {kernel(f'out{b}')}(t, x{b}, u{b}, th{b})")
        for b in range(nblk):
            if not blocks[b].feedthrough or _partly_direct(blocks[b]):
                lines += block_inputs(b)
        return lines

    # One function computes both the state derivative and the outputs, so
    # numba compiles the wiring once, and Python picks what it needs from
    # the returned pair.  (Compiled wrappers returning one or the other would
    # each be compiled, and a flag argument would be compiled twice: once as
    # a literal from compiled callers, once as a plain bool from Python.)
    # Assembling the outputs costs a few scalar products per call,
    # negligible next to the blocks' kernels.
    src = [
        "def fused_eval(t, x, U, TH):",
        f"    for i in range({n_params}, {n_params + ni}):",
        "        TH[i] = 0.0",
    ] + outputs_body()
    for b, blk in enumerate(blocks):
        if in_python[b] and blk.states:
            src += python_call(f"dx{b}", f"pyupd{b}", b)
    parts = [
        f"dx{b}" if (one_pass[b] or in_python[b]) else f"{kernel(f'upd{b}')}(t, x{b}, u{b}, th{b})"
        for b, blk in enumerate(blocks)
        if blk.states
    ]
    dx_expr = "np.concatenate((" + ", ".join(parts) + ",))" if parts else "np.zeros(0)"
    src.append(f"    out = np.zeros({outmap.shape[0]})")
    rows_out = []
    for r in range(outmap.shape[0]):
        terms = []
        for j in np.nonzero(outmap[r])[0]:
            g = float(outmap[r, j])
            if j < no:
                terms.append((g, f"y{out_owner[j][0]}", out_owner[j][1]))
            else:
                b, k = in_owner[j - no]
                terms.append((g, f"u{b}", k))
        rows_out.append((r, terms))
    src += _assignments("out", rows_out)
    src.append(f"    return {dx_expr}, out")
    src.append("")
    source = "\n".join(src) + "\n"
    _check_borrowing_invariant(source)
    return source


#: Shortest run of consecutive copies the wiring writes as a loop.
_MIN_RUN = 4


def _assignments(target: str, rows: list[tuple[int, list[tuple[float, str, int]]]]) -> list[str]:
    """Lines of generated code setting ``target[r]`` to ``sum(gain * source[k])`` for each row.

    ``rows`` holds ``(r, terms)`` with ``terms`` a list of ``(gain, source,
    k)``; a row without terms is left as it is (zero).  A run of at least
    :data:`_MIN_RUN` rows with one term each, consecutive in ``r`` and in
    ``k``, from one source with one gain, is written as one loop: numba
    types and lowers every statement of the wiring, so a loop over a block
    of signals (a state estimate, an output vector) compiles faster than
    one assignment per entry, and computes the same products.
    """
    lines: list[str] = []
    i = 0
    while i < len(rows):
        r, terms = rows[i]
        if not terms:
            i += 1
            continue
        end = i + 1
        if len(terms) == 1:
            gain, source, k = terms[0]
            while end < len(rows) and rows[end][1] == [(gain, source, k + end - i)] \
                    and rows[end][0] == r + end - i:
                end += 1
        if end - i >= _MIN_RUN:
            lines += [f"    for i in range({end - i}):",
                      f"        {target}[{r} + i] = {gain!r} * {source}[{k} + i]"]
            i = end
            continue
        lines.append(f"    {target}[{r}] = "
                     + " + ".join(f"{g!r} * {src}[{idx}]" for g, src, idx in terms))
        i += 1
    return lines


#: The intrinsic through which generated code takes borrowed views.
_BORROWING = "_borrow"


def _check_borrowing_invariant(source: str) -> None:
    """Raise if generated source could let a borrowed view outlive its memory.

    Every ``_borrow(base, ...)`` must take a view of an argument
    of the enclosing function that the function never rebinds, and no
    function may return a name bound to a borrowed view or to anything
    computed in the function other than fresh arrays.  See the comment in
    :func:`_generate_source`.

    Raises
    ------
    AssertionError
        Naming the function and the offending line (a bug in the generator).
    """

    tree = ast.parse(source)
    generated = {fn.name for fn in tree.body if isinstance(fn, ast.FunctionDef)}
    for fn in tree.body:
        if not isinstance(fn, ast.FunctionDef):
            continue
        args = {a.arg for a in fn.args.args}
        rebound = {
            name for node in ast.walk(fn) if isinstance(node, ast.Assign) for name in _bound(node)
        }
        for node in ast.walk(fn):
            if not (
                isinstance(node, ast.Call)
                and isinstance(node.func, ast.Name)
                and node.func.id == _BORROWING
            ):
                continue
            base = node.args[0]
            while isinstance(base, ast.Subscript):
                base = base.value
            if not isinstance(base, ast.Name) or base.id not in args or base.id in rebound:
                raise AssertionError(
                    f"{fn.name}: borrowed view of {ast.unparse(node.args[0])!r}, which is not "
                    f"an argument the caller owns (line {node.lineno})"
                )
        # What a function returns must be fresh: an array it allocates, or
        # the result of another generated function (checked the same way).
        fresh_names: set[str] = set()
        assigned_elsewhere: set[str] = set()
        for node in ast.walk(fn):
            if isinstance(node, ast.Assign):
                fresh = _allocates(node.value, generated)
                (fresh_names if fresh else assigned_elsewhere).update(_bound(node))
        for node in ast.walk(fn):
            if not isinstance(node, ast.Return) or node.value is None:
                continue
            values = node.value.elts if isinstance(node.value, ast.Tuple) else [node.value]
            for value in values:
                fresh = _allocates(value, generated) or (
                    isinstance(value, ast.Name)
                    and value.id in fresh_names
                    and value.id not in assigned_elsewhere
                )
                if not fresh:
                    raise AssertionError(
                        f"{fn.name}: returns {ast.unparse(value)!r}, which is not a fresh "
                        f"array (line {node.lineno})"
                    )


def _bound(node: ast.Assign) -> set[str]:
    """Names an assignment binds (``a = ...``, ``a, b = ...``; not ``a[i] = ...``)."""
    names = set()
    for target in node.targets:
        elts = target.elts if isinstance(target, ast.Tuple) else [target]
        names |= {e.id for e in elts if isinstance(e, ast.Name)}
    return names


def _allocates(node: ast.expr, generated: set[str]) -> bool:
    """Whether ``node`` is a call that returns a newly allocated array."""
    if not isinstance(node, ast.Call):
        return False
    func = node.func
    if isinstance(func, ast.Attribute) and isinstance(func.value, ast.Name):
        return func.value.id == "np" and func.attr in ("zeros", "empty", "concatenate")
    return isinstance(func, ast.Name) and func.id in generated


#: Bumped when the layout of the generated fused module changes.
_FUSED_FORMAT = "9"


@functools.cache
def _borrow_intrinsic() -> Any:
    """``_borrow(base, offset, shape)``: a C-ordered view of ``base[offset:]`` that owns nothing.

    The view a :func:`numba.carray` of the data pointer would give, built
    directly (one intrinsic per view instead of a slice, a pointer and
    carray's overload, which made the wiring of a diagram slow to compile).
    It holds no reference to ``base`` (see the invariant in
    :func:`_generate_source`).  ``offset`` and the entries of ``shape`` are
    integer literals of the generated code.
    """
    from numba.core import cgutils, types
    from numba.extending import intrinsic
    from numba.np.arrayobj import make_array, populate_array

    @intrinsic
    def _borrow(typingctx: Any, base: Any, offset: Any, shape: Any) -> Any:
        ndim = len(shape) if isinstance(shape, types.BaseTuple) else 1
        result = types.Array(base.dtype, ndim, "C")

        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            base_value, offset_value, shape_value = args
            source = make_array(signature.args[0])(context, builder, value=base_value)
            data = builder.gep(source.data, [context.cast(builder, offset_value,
                                                          signature.args[1], types.intp)])
            shape_type = signature.args[2]
            if isinstance(shape_type, types.BaseTuple):
                values = cgutils.unpack_tuple(builder, shape_value)
                members: Any = shape_type
                dims = [context.cast(builder, v, t, types.intp)
                        for v, t in zip(values, members, strict=True)]
            else:
                dims = [context.cast(builder, shape_value, shape_type, types.intp)]
            itemsize = cgutils.intp_t(context.get_abi_sizeof(
                context.get_data_type(signature.return_type.dtype)))
            strides, step = [], itemsize
            for dim in reversed(dims):
                strides.append(step)
                step = builder.mul(step, dim)
            strides.reverse()
            view = make_array(signature.return_type)(context, builder)
            populate_array(view, data=data, shape=dims, strides=strides, itemsize=itemsize,
                           meminfo=None)
            return view._getvalue()

        return result(base, offset, shape), codegen

    return _borrow


@functools.cache
def _kernel_at_intrinsic() -> Any:
    """``_kernel_at(signature, TH, index)``: the kernel whose address is ``TH[index]``.

    ``signature`` is a global of the generated module, the
    :class:`numba.types.FunctionType` of the kernel (numba types it as a
    type reference); the result is a first-class function value of that
    type, which numba calls through its C address.  Addresses are stored
    as floats (exact: user-space addresses have fewer than 53 bits) by
    :func:`_flatten`, so every copy of ``TH`` keeps them.
    """
    from llvmlite import ir
    from numba.core import cgutils, types
    from numba.extending import intrinsic
    from numba.np.arrayobj import make_array

    @intrinsic
    def _kernel_at(typingctx: Any, signature: Any, theta: Any, index: Any) -> Any:
        function_type = signature.instance_type

        def codegen(context: Any, builder: Any, sig: Any, args: Any) -> Any:
            _, theta_value, index_value = args
            array = make_array(sig.args[1])(context, builder, value=theta_value)
            entry = builder.gep(array.data, [context.cast(builder, index_value, sig.args[2],
                                                          types.intp)])
            address = builder.fptoui(builder.load(entry), ir.IntType(64))
            function = cgutils.create_struct_proxy(function_type)(context, builder)
            function.c_addr = builder.inttoptr(address, cgutils.voidptr_t)
            function.py_addr = cgutils.voidptr_t(None)
            return function._getvalue()

        return function_type(signature, theta, index), codegen

    return _kernel_at


def _kernel_signature(kernel: Any, blk: KernelBlock) -> Any:
    """The :class:`numba.types.FunctionType` of ``kernel`` as the wiring calls it.

    The generated code passes ``t`` (float64), the block's states and inputs
    as borrowed 1-d views and its parameters as a tuple of borrowed views of
    their shapes, all C-ordered float64 arrays.  The kernel is compiled (or
    loaded from the disk cache) for exactly these types.
    """
    from numba.core import types

    vector = types.Array(types.float64, 1, "C")
    theta = types.BaseTuple.from_types(
        [types.Array(types.float64, value.ndim, "C") for value in blk.params.values()]
    )
    argtypes = (types.float64, vector, vector, theta)
    kernel.compile(argtypes)
    return types.FunctionType(kernel.overloads[argtypes].signature)


def _kernel_address(kernel: Any, function_type: Any) -> int:
    """The C address of ``kernel``'s compiled specialisation of ``function_type``."""
    from numba.core.types.function_type import CompileResultWAP

    compiled = kernel.overloads[function_type.signature.args]
    return int(CompileResultWAP(compiled).__wrapper_address__())


def _optimisation_level() -> int:
    """numba's optimisation level (``NUMBA_OPT``), 0 to 3 (a seam for the tests)."""
    return optimisation_level()


def _disk_digest(source: str, signatures: list[Any]) -> str | None:
    """Key of the on-disk cache entry of a fused diagram's wiring, or None if it cannot be cached.

    The wiring calls the blocks' kernels through addresses it is given at
    run time, so its machine code depends on the generated source and the
    kernels' signatures only, not on their code: a diagram is cacheable
    whatever its kernels, when numba optimises (``NUMBA_OPT`` > 0).  The
    key covers the source, the signatures, this module's own source (the
    wiring's intrinsics) and the toolchain -- not the rest of fjctl, so
    editing a module, even one a kernel calls into, keeps every compiled
    wiring (the kernel is compiled again, under its own digest).
    """
    if _optimisation_level() == 0:
        # Unoptimised code keeps references to run-time addresses ("dynamic
        # globals"), which numba refuses to cache (with a warning per
        # function); the test suite compiles at this level.
        return None
    parts = [_FUSED_FORMAT, source, hashlib.sha256(Path(__file__).read_bytes()).hexdigest(),
             *toolchain(), *(str(signature) for signature in signatures)]
    return digest(parts)


def _fused_module(source: str, key: str) -> ModuleType | None:
    """Import the cached source file of a fused diagram, writing it first if needed.

    numba caches compiled code only for functions defined in files, so the
    generated source is written to ``<cache_dir>/fused/`` (named by its
    digest, written once: rewriting would change the file's time stamp and
    invalidate numba's cache index).  None when the directory is not
    writable.
    """
    name = f"fjctl_fused_{key[:24]}"
    path = cache_dir() / "fused" / f"{name}.py"
    header = (
        "# GENERATED by fjctl.fused - DO NOT EDIT; the signatures of the block\n"
        "# kernels it calls (_fn_<name>) are set as module globals before compilation.\n"
        "import numpy as np\n\n"
    )
    if not write_once(path, header + source):
        return None
    return import_file(name, path)


def _compile(
    source: str, globals_: dict[str, Any], key: str | None, label: str
) -> tuple[dict[str, Any], Path | None]:
    """``(functions, cache_file)``: the fused functions compiled with numba, by name.

    With a ``key`` (the digest of :func:`_disk_digest`) the functions come
    from a module file and use numba's on-disk cache (a later process loads
    the machine code instead of compiling); without one they are compiled
    in this process only.
    """

    module = _fused_module(source, key) if key is not None else None
    if module is not None:
        namespace = module.__dict__
        compiled = namespace.get("__fjctl_compiled__")
        if compiled is not None:
            # Imported and decorated earlier in this process (same digest,
            # hence the same kernels): decorating a dispatcher again fails.
            return compiled
        cache = True
    else:
        namespace = {}
        exec(compile(source, f"<fused {label}>", "exec"), namespace)
        cache = False
    namespace.update(globals_)
    # Compiled callers look their callees up in the module's globals.  numba
    # compiles each function on its first call: the Jacobian only for
    # SciPy's implicit solvers.
    import numba

    for fn in _COMPILED_FUNCTIONS:
        namespace[fn] = numba.njit(cache=cache)(namespace[fn])
    cache_file = Path(module.__file__) if module is not None and module.__file__ else None
    functions = {fn: namespace[fn] for fn in _COMPILED_FUNCTIONS}
    namespace["__fjctl_compiled__"] = (functions, cache_file)
    return namespace["__fjctl_compiled__"]


#: The functions of a fused module, each compiled by numba on its first call.
_COMPILED_FUNCTIONS = ("fused_eval",)


#: Relative difference allowed between a fused and an interpreted evaluation.
#: Both run the same compiled kernels; they differ only in how the wiring forms
#: the blocks' inputs (python-control multiplies by the connection matrix, the
#: fused code adds the connected signals one by one), by a few ulps of an input
#: that the kernels propagate.  A difference is measured against the largest
#: magnitude in its group (one block's state derivative; the outputs that share
#: a base name), the normwise form that covers cancellation inside a kernel.
FUSED_RTOL = 1e-12


class FusionError(RuntimeError):
    """A fused evaluation differs from the interpreted diagram it came from."""


@dataclass(frozen=True)
class FusedComparison:
    """One evaluation of a fused system beside the interpreted diagram's.

    Attributes
    ----------
    t : float
        Time of the evaluation.
    rhs, rhs_interpreted : ndarray, shape (nstates,)
        State derivatives, fused and interpreted.
    rhs_error : ndarray, shape (nstates,)
        ``|fused - interpreted|`` over the largest magnitude of the
        interpreted derivative of the same block (0 where both agree
        exactly, NaN and infinities included).
    outputs, outputs_interpreted, output_error : ndarray, shape (noutputs,)
        The same for the outputs, grouped by base name (``u[0]``, ``u[1]``).
    state_labels, output_labels : list of str
        Labels of the entries.
    """

    t: float
    rhs: np.ndarray
    rhs_interpreted: np.ndarray
    rhs_error: np.ndarray
    outputs: np.ndarray
    outputs_interpreted: np.ndarray
    output_error: np.ndarray
    state_labels: list[str]
    output_labels: list[str]

    @property
    def max_error(self) -> float:
        """The largest relative difference of any derivative or output."""
        both = np.concatenate((self.rhs_error, self.output_error, [0.0]))
        return float(np.max(both))

    def mismatch(self, rtol: float = FUSED_RTOL) -> str | None:
        """A description of the worst difference above ``rtol``, or None."""
        for what, err, fused, ref, labels in (
            ("derivative of state", self.rhs_error, self.rhs, self.rhs_interpreted,
             self.state_labels),
            ("output", self.output_error, self.outputs, self.outputs_interpreted,
             self.output_labels),
        ):
            if err.size and np.max(err) > rtol:
                i = int(np.argmax(err))
                return (
                    f"fused and interpreted evaluations differ at t = {self.t:.6g} s: "
                    f"{what} {labels[i]!r} is {fused[i]!r} fused against {ref[i]!r} "
                    f"interpreted (relative difference {err[i]:.3g} > {rtol:.3g}); "
                    "simulate with fused=False for the interpreted result"
                )
        return None


def _relative_error(a: np.ndarray, b: np.ndarray, groups: np.ndarray) -> np.ndarray:
    """``|a - b|`` over the largest finite ``|b|`` of each entry's group (see FUSED_RTOL)."""
    if a.shape != b.shape:
        return np.full(max(a.size, b.size), np.inf)
    same = (a == b) | (np.isnan(a) & np.isnan(b))
    finite = np.where(np.isfinite(b), np.abs(b), 0.0)
    scale = np.zeros(groups.max() + 1 if groups.size else 0)
    np.maximum.at(scale, groups, finite)
    denominator = np.maximum(np.maximum(scale[groups], np.abs(a)), np.finfo(float).tiny)
    with np.errstate(invalid="ignore"):
        err = np.abs(a - b) / denominator
    return np.where(same, 0.0, np.where(np.isnan(err), np.inf, err))


class FusedSystem(NamedLinearization, ct.NonlinearIOSystem):
    """One compiled system equivalent to an interconnection of kernel blocks.

    Created by :func:`fuse`; has the diagram's states, inputs, outputs and
    parameters (same labels, same prefixed keys), and honours parameter
    overrides passed to :func:`control.input_output_response`.

    Parameters
    ----------
    diagram : control.InterconnectedSystem
        A diagram of fjctl kernel blocks.
    name : str, optional
        System name; default ``"<diagram>_fused"``.

    Attributes
    ----------
    diagram : control.InterconnectedSystem
        The diagram it was fused from.
    blocks : list of KernelBlock
        The blocks, in the diagram's order.
    source : str
        The generated Python source of the fused functions.
    cache_file : pathlib.Path or None
        The source file behind the on-disk cache, or None when the diagram is
        compiled for this process only (a block without ``kernel_key``, an
        unwritable cache directory, or ``NUMBA_OPT=0``).
    """

    def __init__(self, diagram: ct.InterconnectedSystem, name: str | None = None) -> None:
        from .foreign import classify, linear_block, python_caller

        self.diagram = diagram
        #: How each subsystem is evaluated: "fjctl", "linear" or "python".
        self.kinds = [classify(s) for s in diagram.syslist]
        self.blocks = [
            kernel_block_of(s) if kind == "fjctl"
            else linear_block(s) if kind == "linear"
            else _python_stand_in(s)
            for s, kind in zip(diagram.syslist, self.kinds, strict=True)
        ]
        in_python = [kind == "python" for kind in self.kinds]
        kernels = [
            (None, None) if py else blk.kernels_for_fusion()
            for blk, py in zip(self.blocks, in_python, strict=True)
        ]
        # A controller (feedthrough, with states) is evaluated in one pass
        # when it offers a kernel for that: its update and output kernels
        # would repeat the same control-law computation.
        # (Not a block whose outputs need only some inputs: its update needs
        # all of them, which are complete only after every block's outputs.)
        evaluators = [
            blk.evaluate_for_fusion()
            if (blk.feedthrough and blk.states and not py and not _partly_direct(blk)) else None
            for blk, py in zip(self.blocks, in_python, strict=True)
        ]
        one_pass = [ev is not None for ev in evaluators]
        self.source = _generate_source(diagram, self.blocks, one_pass, in_python)
        import numba

        globals_: dict[str, Any] = {"np": np, "_borrow": _borrow_intrinsic(),
                                    "_kernel_at": _kernel_at_intrinsic()}
        if any(in_python):
            globals_["objmode"] = numba.objmode
        by_name: dict[str, tuple[Any, KernelBlock]] = {}
        for b, ((upd, out), ev) in enumerate(zip(kernels, evaluators, strict=True)):
            if in_python[b]:
                sub = diagram.syslist[b]
                globals_[f"pyout{b}"] = python_caller(sub, "out")
                if sub.nstates:
                    globals_[f"pyupd{b}"] = python_caller(sub, "rhs")
                continue
            by_name.update({f"upd{b}": (upd, self.blocks[b]), f"out{b}": (out, self.blocks[b])})
            if ev is not None:
                by_name[f"ev{b}"] = (ev, self.blocks[b])
        called = _kernel_names(self.blocks, one_pass, in_python)
        #: The kernels the wiring calls, in the order of their addresses in TH
        #: (held here, so that their machine code lives as long as this system).
        self._kernels = [_as_dispatcher(by_name[k][0], k) for k in called]
        signatures = [_kernel_signature(kernel, by_name[k][1])
                      for k, kernel in zip(called, self._kernels, strict=True)]
        if any(in_python):  # the kernels are linked (see _generate_source)
            globals_.update(zip(called, self._kernels, strict=True))
            self._addresses = np.zeros(0)
        else:
            for k, signature in zip(called, signatures, strict=True):
                globals_[f"_fn_{k}"] = signature
            self._addresses = np.array(
                [_kernel_address(kernel, signature)
                 for kernel, signature in zip(self._kernels, signatures, strict=True)],
                dtype=float)
        # Diagrams of the same structure (same generated source, same kernel
        # signatures) share one compiled wiring, whatever their kernels and
        # parameters: the kernels' addresses are data.  A block called in
        # Python is a run-time object of the wiring, which is then compiled
        # for this process only.
        disk_key = None if any(in_python) else _disk_digest(self.source, signatures)
        key = (self.source, tuple(str(g) for g in signatures),
               tuple(id(g) for g in globals_.values()) if any(in_python) else (), disk_key)
        compiled = _FUSED_CACHE.get(key)
        if compiled is None:
            functions = _compile(self.source, globals_, disk_key, diagram.name)
            # keep the globals alive: a diagram with a Python block keys by their ids
            compiled = (*functions, globals_)
            _FUSED_CACHE[key] = compiled
        #: Where the compiled functions are cached on disk (None: this process only).
        self.cache_file: Path | None = compiled[1]
        self._compiled: dict[str, Any] = compiled[0]
        self._eval_fn = self._compiled["fused_eval"]
        #: Entries of the scratch tail of the parameter vector (one per block input).
        self._scratch = sum(len(blk.inputs) for blk in self.blocks)
        self._thetas = _flatten([blk.pack({}) for blk in self.blocks], self._scratch,
                                self._addresses)

        def updfcn(t: float, x: Any, u: Any, params: Mapping[str, Any]) -> np.ndarray:
            self._update_params(params)
            return self._rhs(t, x, u)

        def outfcn(t: float, x: Any, u: Any, params: Mapping[str, Any]) -> np.ndarray:
            self._update_params(params)
            return self._out(t, x, u)

        super().__init__(
            updfcn,
            outfcn,
            params=dict(diagram.params),
            states=list(diagram.state_labels),
            inputs=list(diagram.input_labels),
            outputs=list(diagram.output_labels),
            name=name or f"{diagram.name}_fused",
            dt=diagram.dt,
        )

    def _update_params(self, params: Mapping[str, Any] | None) -> None:
        super()._update_params(params)
        # Same precedence as InterconnectedSystem: block defaults, then the
        # diagram's parameters, then those passed to the simulation.
        thetas = []
        for sub, blk, kind in zip(self.diagram.syslist, self.blocks, self.kinds, strict=True):
            local = dict(sub.params)
            local.update(self.params)
            if params:
                local.update(params)
            if kind == "python":
                # called from the compiled code as python-control would call it
                sub._update_params(local)
            thetas.append(blk.pack(local))
        self._thetas = _flatten(thetas, self._scratch, self._addresses)

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuilt by fusing its (picklable) diagram again: the compiled code
        # comes from the on-disk cache or is compiled where it is unpickled.
        return (_refused, (self.diagram, self.name, dict(self.params)))

    def fusion_report(self) -> dict[str, Any]:
        """What runs compiled and what runs in Python (recorded by :func:`fjctl.simulate`).

        Returns
        -------
        dict
            ``"compiled"``: names of the fjctl blocks (compiled kernels);
            ``"linear"``: names of the linear python-control blocks
            (compiled from their matrices); ``"python"``: names of the other
            python-control blocks, called from the compiled loop in Python;
            ``"python_states"``: how many of the states those blocks hold;
            ``"cached"``: whether the wiring is cached on disk.
        """
        by_kind: dict[str, list[str]] = {"fjctl": [], "linear": [], "python": []}
        for sub, kind in zip(self.diagram.syslist, self.kinds, strict=True):
            by_kind[kind].append(sub.name)
        return {
            "compiled": by_kind["fjctl"],
            "linear": by_kind["linear"],
            "python": by_kind["python"],
            "python_states": int(sum(
                sub.nstates for sub, kind in zip(self.diagram.syslist, self.kinds, strict=True)
                if kind == "python"
            )),
            "cached": self.cache_file is not None,
        }

    def _evaluate(self, t: float, x: Any, u: Any) -> tuple[np.ndarray, np.ndarray]:
        # Contiguous float64 vectors always: numba compiles one
        # specialisation per array layout, and python-control passes
        # strided columns (u[:, i]) when it evaluates the outputs.
        return self._eval_fn(float(t), _vector(x), _vector(u), self._thetas)

    def _rhs(self, t: float, x: Any, u: Any) -> np.ndarray:
        return self._evaluate(t, x, u)[0]

    def _out(self, t: float, x: Any, u: Any) -> np.ndarray:
        return self._evaluate(t, x, u)[1]

    def compare(
        self, t: float, x: Any, params: Mapping[str, Any] | None = None
    ) -> FusedComparison:
        """Evaluate the fused system and the diagram it came from at ``(t, x)``.

        The interpreted diagram (python-control's
        :class:`~control.InterconnectedSystem`, block by block) is the
        reference the compiled wiring must reproduce.

        Parameters
        ----------
        t : float
            Time.
        x : array_like, shape (nstates,)
            State.
        params : dict, optional
            Parameter overrides (prefixed keys), applied to both.

        Returns
        -------
        FusedComparison
        """
        x = _vector(x)
        if x.shape != (self.nstates,):
            raise ValueError(f"x must have shape ({self.nstates},), got {x.shape}")
        no_inputs = np.zeros(0)
        self._update_params(params)
        self.diagram._update_params(dict(params or {}))
        with np.errstate(all="ignore"):
            dx, y = (np.asarray(v) for v in self._evaluate(t, x, no_inputs))
            dx_ref = np.asarray(self.diagram._rhs(t, x, no_inputs), dtype=float)
            y_ref = np.asarray(self.diagram._out(t, x, no_inputs), dtype=float)
        state_groups = np.repeat(np.arange(len(self.blocks)),
                                 [len(blk.states) for blk in self.blocks])
        bases = [label.split("[", 1)[0] for label in self.output_labels]
        output_groups = np.array([bases.index(b) for b in bases], dtype=int)
        return FusedComparison(
            t=float(t),
            rhs=dx, rhs_interpreted=dx_ref, rhs_error=_relative_error(dx, dx_ref, state_groups),
            outputs=y, outputs_interpreted=y_ref,
            output_error=_relative_error(y, y_ref, output_groups),
            state_labels=list(self.state_labels), output_labels=list(self.output_labels),
        )

    def verify(
        self, t: float, x: Any, params: Mapping[str, Any] | None = None, *,
        rtol: float = FUSED_RTOL,
    ) -> FusedComparison:
        """Raise :class:`FusionError` unless fused and interpreted evaluations agree.

        :func:`fjctl.simulate` calls this once per simulation, at the
        initial state, before it integrates the fused system.

        Parameters
        ----------
        t : float
            Time.
        x : array_like, shape (nstates,)
            State.
        params : dict, optional
            Parameter overrides (prefixed keys).
        rtol : float
            Largest relative difference allowed (see :data:`FUSED_RTOL`).

        Returns
        -------
        FusedComparison
            The comparison, when it passes.

        Raises
        ------
        FusionError
            Naming the worst state derivative or output, both values and the
            block it belongs to.
        """
        comparison = self.compare(t, x, params)
        message = comparison.mismatch(rtol)
        if message is not None:
            raise FusionError(f"{self.name}: {message}")
        return comparison

    def jacobian(self, t: float, x: Any, u: Any = ()) -> np.ndarray:
        """Forward-difference Jacobian ``d(dx/dt)/dx`` of the fused system (compiled).

        The integrators' one forward-difference Jacobian
        (:func:`fjctl.integrators.jacobian.dense_fd_jacobian`) of the
        compiled evaluation.

        With the parameters of the last ``_update_params`` call (python-control
        calls it once per simulation).  Passed as ``jac`` to implicit solvers.

        Parameters
        ----------
        t : float
            Time.
        x : array_like, shape (nstates,)
            State.
        u : array_like, shape (ninputs,)
            External inputs of the fused system (none for a closed loop).

        Returns
        -------
        ndarray, shape (nstates, nstates)
        """
        from .integrators.jacobian import dense_fd_jacobian

        return dense_fd_jacobian(self._eval_fn, float(t), _vector(x), _vector(u), self._thetas)

    def ode_method(self, method: str) -> type:
        """A compiled SciPy solver bound to this system (:mod:`fjctl.integrators`).

        Pass it as ``solve_ivp_method`` to :func:`control.input_output_response`
        (as :func:`fjctl.simulate` does): the solver's step loop then runs in
        compiled code and calls the fused evaluation directly, with the
        parameters in force when the integration starts.

        Parameters
        ----------
        method : {"RK45", "BDF"}
            The SciPy method to run compiled.

        Returns
        -------
        type
            A :class:`scipy.integrate.OdeSolver` subclass.

        Raises
        ------
        ValueError
            If ``method`` has no compiled port, or the system has inputs (the
            compiled loop does not call python-control's input interpolation).
        """
        from .integrators import compiled_method

        if self.dt:
            raise ValueError(
                f"{self.name!r} is a discrete-time system (dt = {self.dt}): it is stepped "
                "sample by sample (fjctl.simulate), not integrated"
            )
        if self.ninputs:
            raise ValueError(
                f"compiled solvers need a system without inputs; {self.name!r} has {self.ninputs}"
            )
        return compiled_method(
            self._eval_fn, method, theta=lambda: self._thetas, jac_setup=self.jacobian_sparsity
        )

    def jacobian_sparsity(
        self, t: float, x: Any, theta: Any = None, samples: int = 2, seed: int = 0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Sparsity pattern and column groups of the Jacobian, found numerically.

        Entry ``(i, j)`` is in the pattern when derivative ``i`` turns NaN
        with state ``j`` set to NaN (NaN propagates through every arithmetic
        dependence, even one whose value underflows, as the fast RBF
        network's Gaussians do far from their centres), or when it is
        non-zero in a dense forward-difference Jacobian at ``x`` or at
        ``samples`` seeded random perturbations of it (10 % relative, plus
        1e-3 of ``max(|x|, 1)``; this catches dependences through branches,
        which NaN does not follow).  BDF uses the Jacobian only in its Newton
        iteration matrix, so an entry missed here could slow the iterations
        but not change the accuracy, which the error estimate controls.

        Parameters
        ----------
        t : float
            Time.
        x : array_like, shape (nstates,)
            State (the initial state of a simulation).
        theta : array_like, optional
            The fused evaluation's ``TH`` (parameters, scratch entries and
            kernel addresses, as the compiled solvers pass it; the addresses
            are this system's whatever ``theta`` holds); default the
            current one.
        samples : int
            Perturbed states besides ``x``.
        seed : int
            Seed of the perturbations.

        Returns
        -------
        col_ptr, rows, group : ndarray of int64
            See :func:`fjctl.integrators.sparsity_pattern`.
        """
        from .integrators import sparsity_pattern

        th = self._thetas if theta is None else _vector(theta).copy()
        if th.shape != self._thetas.shape:
            raise ValueError(f"theta must have shape {self._thetas.shape} (the parameters, the "
                             f"scratch entries and the kernel addresses of the fused system), "
                             f"got {th.shape}")
        if self._addresses.size:
            # whatever was passed, the kernels are called at this process's addresses
            th[-self._addresses.size:] = self._addresses
        x = _vector(x)
        no_inputs = np.zeros(0)

        from .integrators.jacobian import dense_fd_jacobian

        def deriv(state: np.ndarray) -> np.ndarray:
            # the compiled evaluation, called from Python: a few hundred
            # calls, and nothing more to compile
            return np.asarray(self._eval_fn(float(t), state, no_inputs, th)[0])

        def dense_jacobian(state: np.ndarray) -> np.ndarray:
            state = np.ascontiguousarray(state, dtype=float)
            return dense_fd_jacobian(self._eval_fn, float(t), state, no_inputs, th)

        rng = np.random.default_rng(seed)
        with np.errstate(all="ignore"):
            nonzero = dense_jacobian(x) != 0
            unknown = ~np.isfinite(deriv(x))  # rows that are NaN anyway
            for j in range(x.size):
                probe = x.copy()
                probe[j] = np.nan
                try:
                    nonzero[:, j] |= ~np.isfinite(deriv(probe)) | unknown
                except Exception:  # noqa: BLE001 - a Python block refusing NaN
                    nonzero[:, j] = True  # its dependence is unknown: keep the column dense
            for _ in range(samples):
                size = np.maximum(np.abs(x), 1.0)
                noise = rng.standard_normal((2, x.size))
                nonzero |= dense_jacobian(x * (1 + 0.1 * noise[0]) + 1e-3 * size * noise[1]) != 0
        return sparsity_pattern(nonzero)


def _refused(
    diagram: ct.InterconnectedSystem, name: str, params: dict[str, Any]
) -> FusedSystem:
    """A pickled :class:`FusedSystem` rebuilt: the diagram fused again, its parameters restored."""
    fused = FusedSystem(diagram, name=name)
    fused.params = params
    return fused


def _never_called(t: float, x: Any, u: Any, theta: Any) -> np.ndarray:
    raise AssertionError("the stand-in of a Python block is never evaluated")  # pragma: no cover


def _python_stand_in(sys: ct.InputOutputSystem) -> KernelBlock:
    """What the generator needs to know of a block called in Python: its signals.

    Treated as feedthrough (its output may depend on its inputs), without
    parameters of its own in the flat parameter vector.
    """
    return KernelBlock(
        name=sys.name,
        states=list(sys.state_labels),
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
        output=_never_called,
        update=_never_called if sys.nstates else None,
        feedthrough=True,
        info={"foreign": "python"},
    )


def _vector(v: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(v, dtype=float).reshape(-1))


def _flatten(
    thetas: list[tuple[np.ndarray, ...]], scratch: int, addresses: np.ndarray
) -> np.ndarray:
    """The fused evaluation's ``TH``: parameters (flattened), ``scratch`` zeros, addresses."""
    parts = [arr.reshape(-1) for theta in thetas for arr in theta]
    return np.concatenate([*parts, np.zeros(scratch), addresses])


#: Dispatchers made for jitable Python kernels, by id of the function (kept alive here).
_JITTED: dict[int, tuple[Any, Any]] = {}


def _as_dispatcher(kernel: Any, name: str) -> Any:
    """``kernel`` as a numba dispatcher (a jitable Python function gets one, once per process)."""
    from numba.core.dispatcher import Dispatcher

    if isinstance(kernel, Dispatcher):
        return kernel
    if not callable(kernel):
        raise TypeError(f"kernel {name} of a fused diagram must be callable, got "
                        f"{type(kernel).__name__}")
    entry = _JITTED.get(id(kernel))
    if entry is None:
        import numba

        entry = _JITTED[id(kernel)] = (kernel, numba.njit(kernel))
    return entry[1]


def fuse(diagram: ct.InterconnectedSystem, name: str | None = None) -> FusedSystem:
    """Compile a diagram of fjctl blocks into one :class:`FusedSystem`.

    Parameters
    ----------
    diagram : control.InterconnectedSystem
        Made with :func:`control.interconnect` (or :func:`fjctl.closed_loop`)
        from fjctl kernel blocks only.
    name : str, optional
        Name of the fused system (default ``"<diagram>_fused"``).

    Returns
    -------
    FusedSystem

    Raises
    ------
    TypeError
        If a subsystem is not an fjctl kernel block (a user block can be
        simulated in the interconnected diagram, but not fused).
    ValueError
        If feedthrough blocks form an algebraic loop.
    """
    if not isinstance(diagram, ct.InterconnectedSystem):
        raise TypeError(
            f"diagram must be a control.InterconnectedSystem, got {type(diagram).__name__}"
        )
    return FusedSystem(diagram, name=name)
