"""Access to the numeric kernels of an arm model, interpreted or compiled.

Every generated arm module (see :mod:`fjctl.symbolic.codegen`) holds the
generated pieces (``M``, ``C``, ``G`` and their partial derivatives) *and*
their composition into the dynamics (39), (46), the Jacobians (40), (47) and
the exact new-state Jacobian, and the slow manifold (11).  The composition is
written once, in ``fjctl/symbolic/templates/robot_kernels.py``, and copied
into each generated module so that numba can compile and cache a whole arm
model as one unit.

Kernels take plain float64 numpy arrays and share the trailing arguments
``(p, k, j, scale)`` (see :attr:`fjctl.robot.FlexibleJointRobot.kernel_args`).

* :func:`robot_kernels` with ``jit=False`` returns the generated module itself
  (plain Python on ``math`` and ``numpy``);
* with ``jit=True`` it loads a second copy of the same file in which every
  kernel is a :func:`numba.njit` dispatcher with an on-disk cache.
"""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from ._cache import import_file

__all__ = ["robot_kernels"]

_COMPILED: dict[str, ModuleType] = {}


def robot_kernels(module: ModuleType, jit: bool = False) -> ModuleType:
    """The kernel namespace of a generated arm module.

    Parameters
    ----------
    module : module
        A generated arm module (``fjctl._generated.*`` or a cached one).
    jit : bool
        Return numba-compiled kernels (compiled lazily on first call, and
        cached on disk next to the module, or in numba's user cache when that
        directory is read-only).

    Returns
    -------
    module
        A module whose attributes include every function listed in its
        ``KERNEL_NAMES``.
    """
    if not jit:
        return module
    key = module.__name__
    compiled = _COMPILED.get(key)
    if compiled is None:
        path = module.__file__
        if path is None:  # pragma: no cover - generated modules are files
            raise ValueError(f"module {key} has no source file to compile")
        # A second copy of the same file, told to compile its kernels; numba's
        # disk cache re-imports it by name, so it is registered in sys.modules.
        compiled = import_file(f"{key}__jit", Path(path), preset={"__fjctl_jit__": True})
        _COMPILED[key] = compiled
    return compiled
