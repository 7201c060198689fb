"""C twins of the arm modules derived at run time.

A derived arm module (:func:`fjctl.derive.load_or_derive`) has a C twin
beside it, ``<module>.c``, that the C core compiles.  This module keeps,
per process, how each derived module was derived, and writes its twin
when the twin is missing or stale; :mod:`fjctl.derive` records the
derivations and :mod:`fjctl.ccore.models` asks for twins, each importing
this module rather than the other.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .symbolic import SymbolicArm
    from .symbolic.rnea import ProgramArm

__all__ = ["record_builder", "write_c", "write_c_twin"]

#: Derivations of the modules derived (or loaded from the cache) in this
#: process, by the module's path: what :func:`write_c_twin` needs to write a
#: missing C twin.
_BUILDERS: dict[str, tuple[str, Callable[[], SymbolicArm | ProgramArm]]] = {}


def record_builder(path: Path, name: str, build: Callable[[], SymbolicArm | ProgramArm]) -> None:
    """Remember how the module at ``path`` was derived (for :func:`write_c_twin`)."""
    _BUILDERS[str(path)] = (name, build)


def write_c(arm: SymbolicArm | ProgramArm, path: Path, digest: str) -> None:
    """Write the C twin of a derived ``arm`` to ``path``, atomically.

    Its prefix carries the digest: two derived models of one name (two
    ``custom`` robots) can share a translation unit.
    """
    from .symbolic.ccode import c_prefix, write_c_source

    tmp = path.with_suffix(f".tmp{os.getpid()}c")
    write_c_source(arm, tmp, prefix=c_prefix(arm.name, digest[:16]))
    os.replace(tmp, path)


def write_c_twin(module: ModuleType) -> bool:
    """Write the missing or stale C twin of a module derived at run time.

    Parameters
    ----------
    module : module
        An arm module from :func:`fjctl.derive.load_or_derive` (or
        :func:`fjctl.derive.derive_and_load`).

    Returns
    -------
    bool
        True when ``<module file>.c`` was written; False when this process
        cannot derive the model: a built-in module (its C is committed, see
        :func:`regenerate_builtin`), or a module whose derivation is unknown
        here (loaded from a file, as in a worker that unpickled a robot) and
        is not a planar arm.
    """
    from ._specs import inputs_hash, planar_spec

    file = getattr(module, "__file__", None)
    if file is None or module.__name__.startswith("fjctl._generated."):
        return False
    path = Path(file)
    digest = str(module.INPUTS_SHA256)
    entry = _BUILDERS.get(str(path))
    if entry is not None:
        build = entry[1]
    else:
        match = re.fullmatch(r"planar_(\d+)", str(module.MODEL_NAME))
        if match is None or inputs_hash(planar_spec(int(match.group(1)))) != digest:
            return False
        n_links = int(match.group(1))

        def build() -> SymbolicArm:
            from .symbolic import planar_arm_symbolic

            return planar_arm_symbolic(n_links)

    from .symbolic import inputs_hash as arm_hash

    arm = build()
    if arm_hash(arm) != digest:
        return False
    write_c(arm, path.with_suffix(".c"), digest)
    return True
