"""Regenerate, check and cache generated arm modules.

This module imports SymPy only inside its functions, so importing it is
cheap; the runtime uses :func:`load_generated` for built-in arms (no SymPy)
and :func:`derive_and_load` for a user's own arm (SymPy, with an on-disk
cache outside the installed package).
"""

from __future__ import annotations

import importlib
import os
import re
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TYPE_CHECKING

from ._cache import cache_dir, import_file

if TYPE_CHECKING:
    from .symbolic import SymbolicArm

__all__ = [
    "BUILTIN_MODELS",
    "load_or_derive",
    "cache_dir",
    "check_builtin",
    "derive_and_load",
    "generated_path",
    "load_generated",
    "read_header_hash",
    "regenerate_builtin",
]

#: Names of the built-in arms shipped in ``fjctl/_generated``.
BUILTIN_MODELS = ("paper_two_link", "paper_two_link_payload", "planar_2", "planar_3")

_HASH_RE = re.compile(r"^# inputs-sha256: ([0-9a-f]{64})$", re.MULTILINE)


def generated_path(name: str) -> Path:
    """Path of the committed generated module of a built-in arm.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_MODELS`.

    Returns
    -------
    pathlib.Path
    """
    return Path(__file__).parent / "_generated" / f"{name}.py"


def load_generated(name: str) -> ModuleType:
    """Import the generated module of built-in arm ``name`` (no SymPy).

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_MODELS`.

    Returns
    -------
    module

    Raises
    ------
    ValueError
        For an unknown name.
    """
    if name not in BUILTIN_MODELS:
        raise ValueError(f"unknown built-in model {name!r}; expected one of {BUILTIN_MODELS}")
    return importlib.import_module(f"fjctl._generated.{name}")


def read_header_hash(path: str | Path) -> str | None:
    """The ``inputs-sha256`` recorded in a generated file's header, or ``None``.

    Parameters
    ----------
    path : str or pathlib.Path
        A generated module.

    Returns
    -------
    str or None
    """
    match = _HASH_RE.search(Path(path).read_text())
    return match.group(1) if match else None


def regenerate_builtin(name: str) -> Path:
    """Derive built-in arm ``name`` and rewrite its generated module.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_MODELS`.

    Returns
    -------
    pathlib.Path
        The file written.
    """
    from .symbolic import BUILTIN_ARMS, write_module

    if name not in BUILTIN_ARMS:
        raise ValueError(f"unknown built-in model {name!r}; expected one of {tuple(BUILTIN_ARMS)}")
    return write_module(BUILTIN_ARMS[name](), generated_path(name))


def check_builtin(name: str) -> tuple[bool, str]:
    """Whether the committed module of ``name`` is fresh.

    Fresh means: the file exists and its header hash equals the hash of the
    current derivation inputs (spec text and code-generator version).

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_MODELS`.

    Returns
    -------
    fresh : bool
    message : str
    """
    from .symbolic import BUILTIN_ARMS, inputs_hash

    path = generated_path(name)
    if not path.exists():
        return False, f"{name}: missing {path}"
    recorded = read_header_hash(path)
    expected = inputs_hash(BUILTIN_ARMS[name]())
    if recorded != expected:
        return False, f"{name}: stale (header {recorded}, derivation {expected})"
    return True, f"{name}: fresh ({expected[:12]})"


def derive_and_load(arm: SymbolicArm) -> ModuleType:
    """Generate (or reuse from the cache) and import the module of a user's arm.

    The file name carries the inputs hash, so a changed model is derived
    again and an unchanged one is loaded without code generation.

    Parameters
    ----------
    arm : SymbolicArm
        The model, e.g. from :func:`fjctl.symbolic.custom_arm`.

    Returns
    -------
    module
        The generated arm module (see :mod:`fjctl.kernels`).
    """
    return load_or_derive(arm.name, arm.spec, lambda: arm)


def load_or_derive(name: str, spec: str, build: Callable[[], SymbolicArm]) -> ModuleType:
    """Import the cached module of model ``name``, deriving it with ``build()`` if needed.

    Parameters
    ----------
    name : str
        Model name (a Python identifier).
    spec : str
        The model's specification text (its inputs hash keys the cache).
    build : callable
        Returns the :class:`~fjctl.symbolic.SymbolicArm`; called only when the
        cache has no fresh module (so a cache hit costs no SymPy work).

    Returns
    -------
    module
    """
    from ._specs import inputs_hash

    digest = inputs_hash(spec)
    path = cache_dir() / f"{name}_{digest[:16]}.py"
    if not path.exists() or read_header_hash(path) != digest:
        from .symbolic import write_module

        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        write_module(build(), tmp)
        os.replace(tmp, path)
    return import_file(f"fjctl_cache_{name}_{digest[:16]}", path)
