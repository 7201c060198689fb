"""Hashes of derivation inputs, computable without importing SymPy.

A generated module is fresh when the hash in its header equals
:func:`inputs_hash` of its model's specification text.  The hash covers the
specification (for a planar arm, the number of links; for a custom arm, the
exact ``M``, ``C``, ``G``), the code generator's version, and the source of
the derivation and code-generation modules and the kernel templates, Python
and C, so any change to how code is derived marks every generated module
and its C twin stale.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path

__all__ = ["CODEGEN_VERSION", "inputs_hash", "planar_spec"]

#: Bumped whenever the layout or the set of generated functions changes.
CODEGEN_VERSION = "3"

_SYMBOLIC = Path(__file__).parent / "symbolic"
_SOURCES = (
    _SYMBOLIC / "mechanics.py",
    _SYMBOLIC / "builtins.py",
    _SYMBOLIC / "codegen.py",
    # the C twin (fjctl.symbolic.ccode) carries the same hash
    _SYMBOLIC / "ccode.py",
    _SYMBOLIC / "templates" / "robot_kernels.c",
    Path(__file__).parent / "_c_interface.py",
)


@cache
def _sources_digest() -> str:
    digest = hashlib.sha256()
    for path in _SOURCES:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def inputs_hash(spec: str) -> str:
    """SHA-256 of a model specification, the generator version and its sources."""
    text = f"{spec}|codegen={CODEGEN_VERSION}|sources={_sources_digest()}"
    return hashlib.sha256(text.encode()).hexdigest()


def planar_spec(n: int) -> str:
    """Specification text of the planar n-link arm of :func:`planar_arm_symbolic`."""
    return f"planar-revolute-arm;n={n};angles=relative,q0-from-downward-vertical;lagrange"
