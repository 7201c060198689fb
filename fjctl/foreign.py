"""python-control blocks that are not fjctl's, inside fused diagrams.

A user's diagram may mix fjctl blocks with python-control's own: a
``control.ss`` or ``control.tf`` filter on the measured positions, a
``control.nlsys`` controller of the user's.  :func:`fjctl.fused.fuse` and
:func:`fjctl.simulate` keep such a diagram compiled:

* a **linear** block (:class:`control.StateSpace`, and a transfer function,
  which :func:`control.interconnect` realises as one) becomes a kernel block
  of the generic linear kernels below, ``dx/dt = A x + B u``, ``y = C x + D
  u`` (``x[k+1] = A x + B u`` in discrete time), with its matrices as
  parameters: C matrices in the compiled diagram;
* any other **nonlinear** block (and a kernel block without C) runs as it
  is, in Python: the compiled evaluation calls it back once per evaluation
  (:mod:`fjctl.ccore.python_blocks`), with the parameters python-control
  would give it.

Everything else in the diagram stays compiled.
:func:`fjctl.ccore.registry.classify` says which of the three a subsystem is.
"""

from __future__ import annotations

import control as ct
import numpy as np

from .blocks import KernelBlock

__all__ = ["linear_block"]

def _affine(P, a, Q, b):
    """``P a + Q b``."""
    return P @ a + Q @ b


def linear_update(t, x, u, theta):
    """``dx/dt = A x + B u`` with ``theta = (A, B, C, D)``."""
    return _affine(theta[0], x, theta[1], u)


def linear_output(t, x, u, theta):
    """``y = C x + D u`` with ``theta = (A, B, C, D)``."""
    return _affine(theta[2], x, theta[3], u)


def linear_block(sys: ct.StateSpace | ct.TransferFunction) -> KernelBlock:
    """The kernel block of a linear system, its matrices as parameters.

    Parameters
    ----------
    sys : control.StateSpace or control.TransferFunction
        Continuous- or discrete-time; a transfer function is realised with
        :func:`control.ss`, as :func:`control.interconnect` realises it.

    Returns
    -------
    KernelBlock
        Same name and signals; parameters ``A, B, C, D`` (the block is
        feedthrough when ``D`` is not zero).
    """
    if not isinstance(sys, ct.StateSpace):
        sys = ct.ss(sys)
    A, B, C, D = (np.array(m, dtype=float, ndmin=2) for m in (sys.A, sys.B, sys.C, sys.D))
    nx, nu, ny = sys.nstates, sys.ninputs, sys.noutputs
    # python-control stores the matrices of a system without states as (0, 0) arrays;
    # the kernels loop over explicit shapes
    A, B = A.reshape(nx, nx), B.reshape(nx, nu)
    C, D = C.reshape(ny, nx), D.reshape(ny, nu)
    return KernelBlock(
        name=sys.name,
        states=list(sys.state_labels),
        inputs=list(sys.input_labels),
        outputs=list(sys.output_labels),
        update=linear_update,
        output=linear_output,
        params={"A": A, "B": B, "C": C, "D": D},
        feedthrough=bool(np.any(D != 0)),
        kernel_key=("linear",),
        info={"foreign": "linear"},
        dt=sys.dt if isinstance(sys.dt, (int, float)) and not isinstance(sys.dt, bool) else 0.0,
    )
