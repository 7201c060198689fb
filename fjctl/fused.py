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
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import control as ct
import numpy as np

from .blocks import KernelBlock, kernel_block_of

__all__ = ["FusedSystem", "fuse"]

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
        rows = connect[in_off[b] : in_off[b] + len(blk.inputs)]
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


def _generate_source(sys: ct.InterconnectedSystem, blocks: list[KernelBlock]) -> str:
    """Python source of ``fused_eval``, ``fused_rhs``, ``fused_out`` and ``fused_jac``.

    Signals are wired with scalar assignments and results are joined with
    ``np.concatenate``: numba compiles slice assignments (``a[i:j] = b``)
    with a shape check each, which makes compilation several times slower.
    """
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

    def block_inputs(b: int) -> list[str]:
        blk = blocks[b]
        lines = [f"    u{b} = np.zeros({len(blk.inputs)})"]
        for i in range(len(blk.inputs)):
            row = in_off[b] + i
            terms = [
                f"{float(connect[row, j])!r} * y{out_owner[j][0]}[{out_owner[j][1]}]"
                for j in np.nonzero(connect[row])[0]
            ]
            terms += [f"{float(inmap[row, j])!r} * U[{j}]" for j in np.nonzero(inmap[row])[0]]
            if terms:
                lines.append(f"    u{b}[{i}] = " + " + ".join(terms))
        return lines

    # Parameters arrive as one flat vector (one array to unbox per call
    # instead of one per parameter); each block's tuple is rebuilt from views.
    offset = 0
    theta_lines = []
    for b, blk in enumerate(blocks):
        views = []
        for value in blk.params.values():
            size = value.size
            view = f"TH[{offset}:{offset + size}]"
            if value.ndim > 1:
                view += f".reshape({value.shape!r})"
            views.append(view)
            offset += size
        joined = ", ".join(views) + ("," if len(views) == 1 else "")
        theta_lines.append(f"    th{b} = ({joined})")

    def outputs_body() -> list[str]:
        lines = list(theta_lines)
        for b in range(nblk):
            lines.append(f"    x{b} = x[{st_off[b]}:{st_off[b] + len(blocks[b].states)}]")
        for b in order:
            blk = blocks[b]
            lines += (
                block_inputs(b) if blk.feedthrough else [f"    u{b} = np.zeros({len(blk.inputs)})"]
            )
            lines.append(f"    y{b} = out{b}(t, x{b}, u{b}, th{b})")
        for b in range(nblk):
            if not blocks[b].feedthrough:
                lines += block_inputs(b)
        return lines

    # One function computes both the state derivative and the outputs, so
    # numba compiles the wiring once; thin wrappers pick one or the other.
    # (A flag argument would be compiled twice: once as a literal from
    # compiled callers, once as a plain bool from Python.)  Assembling the
    # outputs costs a few scalar products per call, negligible next to the
    # blocks' kernels.
    src = ["def fused_eval(t, x, U, TH):"] + outputs_body()
    parts = [f"upd{b}(t, x{b}, u{b}, th{b})" for b, blk in enumerate(blocks) if blk.states]
    dx_expr = "np.concatenate((" + ", ".join(parts) + ",))" if parts else "np.zeros(0)"
    src.append(f"    out = np.zeros({outmap.shape[0]})")
    for r in range(outmap.shape[0]):
        terms = []
        for j in np.nonzero(outmap[r])[0]:
            g = float(outmap[r, j])
            if j < no:
                terms.append(f"{g!r} * y{out_owner[j][0]}[{out_owner[j][1]}]")
            else:
                b, k = in_owner[j - no]
                terms.append(f"{g!r} * u{b}[{k}]")
        if terms:
            src.append(f"    out[{r}] = " + " + ".join(terms))
    src.append(f"    return {dx_expr}, out")
    src.append("")
    src.append("def fused_rhs(t, x, U, TH):")
    src.append("    return fused_eval(t, x, U, TH)[0]")
    src.append("")
    src.append("def fused_out(t, x, U, TH):")
    src.append("    return fused_eval(t, x, U, TH)[1]")
    src.append("")
    # Forward-difference Jacobian of the fused right-hand side, evaluated in
    # compiled code: an implicit solver then pays one call instead of one
    # Python round trip per state.
    src += [
        "def fused_jac(t, x, U, TH):",
        "    f0 = fused_rhs(t, x, U, TH)",
        "    nx = x.shape[0]",
        "    jac = np.empty((nx, nx))",
        "    xp = x.copy()",
        "    for i in range(nx):",
        "        h = 1.4901161193847656e-08 * max(abs(x[i]), 1.0)",
        "        xp[i] = x[i] + h",
        "        h = xp[i] - x[i]",
        "        col = fused_rhs(t, xp, U, TH)",
        "        for r in range(nx):",
        "            jac[r, i] = (col[r] - f0[r]) / h",
        "        xp[i] = x[i]",
        "    return jac",
    ]
    return "\n".join(src) + "\n"


class FusedSystem(ct.NonlinearIOSystem):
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
    """

    def __init__(self, diagram: ct.InterconnectedSystem, name: str | None = None) -> None:
        import numba

        self.diagram = diagram
        self.blocks = [kernel_block_of(s) for s in diagram.syslist]
        self.source = _generate_source(diagram, self.blocks)
        kernels = [blk.kernels_for_fusion() for blk in self.blocks]
        # Diagrams of the same structure (same generated source, same block
        # kernels) share one compiled function: only parameters differ.
        key = (self.source, tuple(id(k) for pair in kernels for k in pair))
        compiled = _FUSED_CACHE.get(key)
        if compiled is None:
            namespace: dict[str, Any] = {"np": np}
            for b, (upd, out) in enumerate(kernels):
                namespace[f"upd{b}"], namespace[f"out{b}"] = upd, out
            exec(compile(self.source, f"<fused {diagram.name}>", "exec"), namespace)
            evaluate = numba.njit(cache=False)(namespace["fused_eval"])
            namespace["fused_eval"] = evaluate
            rhs = numba.njit(cache=False)(namespace["fused_rhs"])
            namespace["fused_rhs"] = rhs
            compiled = (
                rhs,
                numba.njit(cache=False)(namespace["fused_out"]),
                numba.njit(cache=False)(namespace["fused_jac"]),
                kernels,  # keep the kernels alive: the key holds their ids
            )
            _FUSED_CACHE[key] = compiled
        self._rhs_fn, self._out_fn, self._jac_fn = compiled[0], compiled[1], compiled[2]
        self._thetas = _flatten([blk.pack({}) for blk in self.blocks])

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
        for sub, blk in zip(self.diagram.syslist, self.blocks, strict=True):
            local = dict(sub.params)
            local.update(self.params)
            if params:
                local.update(params)
            thetas.append(blk.pack(local))
        self._thetas = _flatten(thetas)

    def _rhs(self, t: float, x: Any, u: Any) -> np.ndarray:
        return self._rhs_fn(
            float(t), np.ascontiguousarray(x, dtype=float), np.asarray(u, dtype=float), self._thetas
        )

    def jacobian(self, t: float, x: Any, u: Any = ()) -> np.ndarray:
        """Forward-difference Jacobian ``d(dx/dt)/dx`` of the fused system (compiled).

        With the parameters of the last ``_update_params`` call (python-control
        calls it once per simulation).  Passed as ``jac`` to implicit solvers.
        """
        return self._jac_fn(
            float(t),
            np.ascontiguousarray(x, dtype=float),
            np.asarray(u, dtype=float).reshape(-1),
            self._thetas,
        )

    def _out(self, t: float, x: Any, u: Any) -> np.ndarray:
        return self._out_fn(
            float(t),
            np.ascontiguousarray(x, dtype=float),
            np.asarray(u, dtype=float),
            self._thetas,
        )


def _flatten(thetas: list[tuple[np.ndarray, ...]]) -> np.ndarray:
    parts = [arr.reshape(-1) for theta in thetas for arr in theta]
    return np.concatenate(parts) if parts else np.zeros(0)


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
