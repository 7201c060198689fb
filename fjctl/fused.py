"""Fuse a diagram of fjctl blocks into one system evaluated in C.

:func:`control.interconnect` evaluates a diagram block by block in Python:
every right-hand-side call walks the subsystems several times, builds
input vectors with matrix products and calls each block's functions.
:func:`fuse` compiles the same diagram -- its subsystems, ``connect_map``,
``input_map`` and ``output_map`` -- into one C translation unit
(:mod:`fjctl.ccore`): every block's law and the wiring as straight-line
code.  The result is still a :class:`control.NonlinearIOSystem` with the
same states, inputs, outputs and parameters as the diagram, so
:func:`control.input_output_response` (with any of SciPy's solvers)
simulates it unchanged, one C evaluation per right-hand-side call.
:func:`fjctl.simulate` runs the whole integration of such a diagram in C
instead; a :class:`FusedSystem` is what a user calls, compares and
linearises from Python.

Blocks that are not fjctl's stay in the compiled diagram: a linear
python-control block becomes C matrices, any other one is called back into
Python from the C evaluation (:mod:`fjctl.ccore.python_blocks`).
:attr:`FusedSystem.kinds` and :meth:`FusedSystem.fusion_report` say which
block runs how.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import control as ct
import numpy as np

from ._linearize import NamedLinearization
from .closedloop._outcome import FusionError

__all__ = ["FUSED_RTOL", "FusedComparison", "FusedSystem", "FusionError", "fuse"]


#: Relative difference allowed between a fused and an interpreted evaluation.
#: The C and the numpy laws compute the same operations, in a different order
#: (cse'd straight-line C, numpy array expressions; python-control multiplies
#: by the connection matrix where the C adds the connected signals one by
#: one), so they differ by rounding that the laws propagate.  A difference is
#: measured against the largest magnitude in its group (one block's state
#: derivative; the outputs that share a base name), the normwise form that
#: covers cancellation inside a law.
FUSED_RTOL = 1e-12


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
    """One system, evaluated in C, equivalent to an interconnection of blocks.

    Created by :func:`fuse`; has the diagram's states, inputs, outputs and
    parameters (same labels, same prefixed keys), and honours parameter
    overrides passed to :func:`control.input_output_response`.

    Parameters
    ----------
    diagram : control.InterconnectedSystem
        A diagram of fjctl blocks (and python-control blocks).
    name : str, optional
        System name; default ``"<diagram>_fused"``.

    Attributes
    ----------
    diagram : control.InterconnectedSystem
        The diagram it was fused from.
    compiled : fjctl.ccore.diagram.CDiagram
        The diagram compiled to C.
    blocks : list of KernelBlock
        The blocks as compiled, in the diagram's order (a Python block's
        stand-in for one called back into Python).
    kinds : list of str
        How each subsystem is evaluated: ``"fjctl"``, ``"linear"`` or
        ``"python"``.
    source : str
        The generated C translation unit.
    cache_file : pathlib.Path
        The compiled library in the cache.
    """

    def __init__(self, diagram: ct.InterconnectedSystem, name: str | None = None) -> None:
        from .ccore.registry import classify
        from .closedloop.compiled import compiled_loop

        self.diagram = diagram
        self.kinds = [classify(s) for s in diagram.syslist]
        self.compiled = compiled_loop(diagram)
        self.blocks = list(self.compiled.layout.blocks)
        self.source = self.compiled.source
        self.cache_file: Path = Path(self.compiled.library.path)
        self._theta = self.compiled.pack()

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
        merged = dict(self.params)
        if params:
            merged.update(params)
        self._theta = self.compiled.pack(merged)

    def __reduce__(self) -> tuple[Any, ...]:
        # Rebuilt by fusing its (picklable) diagram again: the library comes
        # from the cache or is compiled where it is unpickled.
        return (_refused, (self.diagram, self.name, dict(self.params)))

    def fusion_report(self) -> dict[str, Any]:
        """What runs compiled and what runs in Python (recorded by :func:`fjctl.simulate`).

        Returns
        -------
        dict
            ``"compiled"``: names of the fjctl blocks (in C);
            ``"linear"``: names of the linear python-control blocks (C
            matrices); ``"python"``: names of the other python-control
            blocks, called back into Python from the C evaluation;
            ``"python_states"``: how many of the states those blocks hold;
            ``"cached"``: whether the library was loaded from the cache
            rather than compiled by this process; ``"backend"``: ``"c"``.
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
            "cached": not self.compiled.library.compiled,
            "backend": "c",
        }

    def _evaluate(self, t: float, x: Any, u: Any) -> tuple[np.ndarray, np.ndarray]:
        return self.compiled.evaluate(float(t), _vector(x), _vector(u), self._theta)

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
        reference the compiled diagram must reproduce.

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
        no_inputs = np.zeros(self.ninputs)
        self._update_params(params)
        reference = dict(params or {})
        with np.errstate(all="ignore"):
            dx, y = (np.asarray(v) for v in self._evaluate(t, x, no_inputs))
            # python-control's public evaluation of the interpreted diagram
            dx_ref = np.asarray(self.diagram.dynamics(t, x, no_inputs, reference),
                                dtype=float).reshape(-1)
            y_ref = np.asarray(self.diagram.output(t, x, no_inputs, reference),
                               dtype=float).reshape(-1)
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

        :func:`fjctl.simulate` makes this check once per simulation, at the
        initial state, before it integrates the compiled diagram.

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
            Naming the worst state derivative or output and both values.
        """
        comparison = self.compare(t, x, params)
        message = comparison.mismatch(rtol)
        if message is not None:
            raise FusionError(f"{self.name}: {message}")
        return comparison

    def jacobian(self, t: float, x: Any, u: Any = ()) -> np.ndarray:
        """Forward-difference Jacobian ``d(dx/dt)/dx`` of the compiled evaluation.

        With the parameters of the last ``_update_params`` call (python-control
        calls it once per simulation).  Passed as ``jac`` to SciPy's implicit
        solvers by :func:`fjctl.simulate`.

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
        x = _vector(x)
        u = _vector(u) if len(u) else np.zeros(self.ninputs)
        f0 = self.compiled.evaluate(float(t), x, u, self._theta)[0]
        jac = np.empty((x.size, x.size))
        for j in range(x.size):
            probe = x.copy()
            # the step of SciPy's num_jac, relative to the state's magnitude
            probe[j] = x[j] + np.sqrt(np.finfo(float).eps) * max(abs(x[j]), 1.0)
            jac[:, j] = ((self.compiled.evaluate(float(t), probe, u, self._theta)[0] - f0)
                         / (probe[j] - x[j]))
        return jac


def _refused(
    diagram: ct.InterconnectedSystem, name: str, params: dict[str, Any]
) -> FusedSystem:
    """A pickled :class:`FusedSystem` rebuilt: the diagram fused again, its parameters restored."""
    fused = FusedSystem(diagram, name=name)
    fused.params = params
    return fused


def _vector(v: Any) -> np.ndarray:
    return np.ascontiguousarray(np.asarray(v, dtype=float).reshape(-1))


def fuse(diagram: ct.InterconnectedSystem, name: str | None = None) -> FusedSystem:
    """Compile a diagram of fjctl blocks into one :class:`FusedSystem` (C).

    Parameters
    ----------
    diagram : control.InterconnectedSystem
        Made with :func:`control.interconnect` (or :func:`fjctl.closed_loop`).
    name : str, optional
        Name of the fused system (default ``"<diagram>_fused"``).

    Returns
    -------
    FusedSystem

    Raises
    ------
    TypeError
        If ``diagram`` is not an interconnected system, or a subsystem is
        neither an fjctl block nor a python-control system.
    FusionError
        If the diagram cannot be compiled here (no C compiler, a discrete
        loop without a sampling period), saying why.
    fjctl.ccore.compiler.CompilerError
        If ``$CC`` names a compiler that does not work.
    ValueError
        If feedthrough blocks form an algebraic loop.
    """
    from .ccore.compiler import find_compiler
    from .ccore.diagram import is_discrete
    from .ccore.registry import classify

    if not isinstance(diagram, ct.InterconnectedSystem):
        raise TypeError(
            f"diagram must be a control.InterconnectedSystem, got {type(diagram).__name__}"
        )
    for sub in diagram.syslist:
        classify(sub)
    if diagram.dt and not is_discrete(diagram):
        raise FusionError(f"{diagram.name}: a discrete-time loop without a sampling period "
                          "cannot be fused")
    if find_compiler() is None:
        raise FusionError(
            f"{diagram.name}: fuse needs a C compiler and none was found; set $CC, install "
            "gcc or clang, or 'pip install ziglang' (simulate(..., fused=False) runs the "
            "diagram interpreted)")
    return FusedSystem(diagram, name=name)
