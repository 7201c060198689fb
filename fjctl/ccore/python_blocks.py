"""Blocks without C, called back into Python from a compiled diagram.

A diagram may hold a block fjctl cannot write in C: a user's
``control.nlsys``, or a kernel block with Python kernels only.  Such a block
becomes a *stand-in* in the diagram's translation unit
(:func:`python_stand_in`): a feedthrough block whose C law calls one
function pointer, stored in its params struct (``handle``), with the
block's index, ``t``, its states and inputs, and where to write its
derivative (the next state, in discrete time) and outputs.  The pointer is a
cffi callback (:class:`PythonCallbacks`) that calls the block's ``_rhs`` and
``_out`` as python-control would, with the parameters of the simulation.

Everything else in the diagram stays compiled.  An exception raised by a
block, or a result of the wrong length, cannot cross the C frames: the
callback records it, writes NaN into the derivative and the outputs (so the
integration or stepping stops at once on a non-finite state), and
:meth:`PythonCallbacks.raise_pending` raises it after the C call returns.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import control as ct
import numpy as np

from ..blocks import KernelBlock

__all__ = ["PYTHON_KEY", "PythonCallbacks", "python_stand_in"]

#: ``kernel_key[0]`` of a stand-in (its C emitter's key).
PYTHON_KEY = "python"

#: The C type of the callback a stand-in calls.
CALLBACK_TYPE = ("void(int, double, const double *, const double *, double *, double *)")


def _never_called(*args: Any) -> Any:  # pragma: no cover - the stand-in's C calls back
    raise RuntimeError("a Python block's stand-in kernel is never called")


def python_stand_in(sys: ct.InputOutputSystem, index: int) -> KernelBlock:
    """The stand-in of subsystem ``index`` of a diagram, ``sys``, for its translation unit.

    A kernel block (a user's, with Python kernels only) keeps what it
    declares of its outputs' dependence on its inputs (``feedthrough``,
    ``direct_inputs``); any other system is treated as feedthrough.  Its one
    parameter ``handle`` holds the callback's address, written by
    :meth:`fjctl.ccore.diagram.CDiagram.pack`.

    Parameters
    ----------
    sys : control.InputOutputSystem
        The subsystem (a ``control.NonlinearIOSystem``).
    index : int
        Its position in the diagram's ``syslist``.

    Returns
    -------
    KernelBlock
    """
    own = getattr(sys, "block", None)
    feedthrough, direct = True, None
    if isinstance(own, KernelBlock):
        feedthrough = bool(own.feedthrough)
        direct = list(own.direct_inputs) if own.direct_inputs else None
    return KernelBlock(
        name=sys.name,
        states=list(sys.state_labels),
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
        output=_never_called,
        update=_never_called if sys.nstates else None,
        params={"handle": np.zeros(1)},
        feedthrough=feedthrough,
        direct_inputs=direct,
        kernel_key=(PYTHON_KEY, int(index)),
        info={"foreign": "python", "index": int(index)},
        dt=float(sys.dt) if sys.dt and sys.dt is not True else 0.0,
    )


class PythonCallbacks:
    """The callback of a compiled diagram's Python blocks, and the error it caught.

    Parameters
    ----------
    ffi : cffi.FFI
        The diagram library's.
    subsystems : dict of int to control.InputOutputSystem
        The Python blocks by their index in the diagram.

    Attributes
    ----------
    pending : BaseException or None
        What a block raised during the last C call, if anything.
    address : int
        The callback's address (stored in each stand-in's ``handle``).
    """

    def __init__(self, ffi: Any, subsystems: Mapping[int, ct.InputOutputSystem]) -> None:
        self.subsystems = dict(subsystems)
        self.pending: BaseException | None = None
        self._ffi = ffi
        self._callback = ffi.callback(CALLBACK_TYPE, self._call)
        self.address = int(ffi.cast("uintptr_t", self._callback))

    def _call(self, index: int, t: float, x: Any, u: Any, dx: Any, y: Any) -> None:
        sys = self.subsystems[index]
        nx, nu, ny = sys.nstates, sys.ninputs, sys.noutputs
        ffi = self._ffi
        # NULL dx: the outputs alone; NULL y: the derivative alone; NULL u: a
        # block whose outputs do not depend on its inputs, asked for them
        out_y = (np.frombuffer(ffi.buffer(y, 8 * ny), dtype=np.float64)
                 if ny and y != ffi.NULL else None)
        out_dx = (np.frombuffer(ffi.buffer(dx, 8 * nx), dtype=np.float64)
                  if nx and dx != ffi.NULL else None)
        try:
            if self.pending is not None:
                raise self.pending
            xs = np.frombuffer(ffi.buffer(x, 8 * nx), dtype=np.float64).copy() if nx \
                else np.zeros(0)
            us = np.frombuffer(ffi.buffer(u, 8 * nu), dtype=np.float64).copy() \
                if nu and u != ffi.NULL else np.zeros(nu)
            if out_y is not None:
                out_y[:] = _checked(sys, "output", sys._out(t, xs, us), ny)
            if out_dx is not None:
                out_dx[:] = _checked(sys, "state derivative", sys._rhs(t, xs, us), nx)
        except BaseException as exc:  # noqa: BLE001 - re-raised by raise_pending
            if self.pending is None:
                self.pending = exc
            for out in (out_y, out_dx):
                if out is not None:
                    out[:] = np.nan

    def prepare(self, params: Mapping[str, Any], diagram_params: Mapping[str, Any]) -> None:
        """Give each block the parameters python-control would, and forget any old error.

        Same precedence as :class:`control.InterconnectedSystem`: the block's
        defaults, the diagram's parameters, then those of the simulation.

        Parameters
        ----------
        params : mapping
            The simulation's parameter overrides.
        diagram_params : mapping
            The diagram's own ``params``.
        """
        self.pending = None
        for sys in self.subsystems.values():
            local = dict(sys.params)
            local.update(diagram_params)
            local.update(params)
            sys._update_params(local)

    def raise_pending(self) -> None:
        """Raise what a block raised during the last C call (once), if anything.

        Raises
        ------
        BaseException
            The block's exception.
        """
        exc, self.pending = self.pending, None
        if exc is not None:
            raise exc


def _checked(sys: ct.InputOutputSystem, what: str, value: Any, size: int) -> np.ndarray:
    out = np.asarray(value, dtype=np.float64).reshape(-1)
    if out.shape != (size,):
        raise ValueError(f"block {sys.name!r}: its {what} has {out.size} entries, expected "
                         f"{size}")
    return out


def handle_bits(address: int) -> float:
    """The double whose bits are ``address`` (the stand-in's ``handle`` entry).

    Parameters
    ----------
    address : int

    Returns
    -------
    float
    """
    return float(np.array([address], dtype=np.uint64).view(np.float64)[0])
