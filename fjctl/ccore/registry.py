"""Every C emitter, registered: what each subsystem of a diagram compiles as.

:mod:`fjctl.ccore.emitters` holds the continuous blocks' emitters and the
table they register in; :mod:`fjctl.ccore.emitters_digital` adds the
discrete-time blocks'.  Importing this module imports both, so the table is
complete: use :func:`emitter_for`, :func:`emit_block` and :func:`classify`
from here.
"""

from __future__ import annotations

from typing import Any, Literal

import control as ct

from ..blocks import KernelBlock
from . import emitters_digital as _emitters_digital  # noqa: F401 - registers its emitters
from .emitters import block_of, emit_block, emitter_for

__all__ = ["BlockKind", "block_of", "classify", "emit_block", "emitter_for"]

#: How a subsystem of a fused diagram is evaluated.
BlockKind = Literal["fjctl", "linear", "python"]


def classify(sys: Any) -> BlockKind:
    """``"fjctl"`` (a kernel block with C), ``"linear"`` (state-space matrices) or ``"python"``.

    A kernel block without C (a user's, with plain Python kernels) is a
    ``"python"`` block too.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A subsystem of a diagram.

    Returns
    -------
    str

    Raises
    ------
    TypeError
        For a subsystem that is not a python-control input/output system.

    Notes
    -----
    Discrete-time blocks classify the same way: the kernels compute
    ``update`` whatever it means, the derivative of a continuous block or
    the next state of a discrete one (``x[k+1] = A x + B u`` for a linear
    one), and a diagram has one timebase.
    """
    block = getattr(sys, "block", None)
    if isinstance(block, KernelBlock) and emitter_for(block) is not None:
        return "fjctl"
    if not isinstance(sys, (ct.NonlinearIOSystem, ct.TransferFunction)):
        raise TypeError(
            f"subsystem {getattr(sys, 'name', sys)!r} is a {type(sys).__name__}, not a "
            "python-control input/output system"
        )
    if isinstance(sys, (ct.StateSpace, ct.TransferFunction)):
        return "linear"
    return "python"
