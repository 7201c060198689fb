"""Regenerate, check and cache generated arm modules and their C twins.

This module imports SymPy only inside its functions, so importing it is
cheap; the runtime uses :func:`load_generated` for built-in arms (no SymPy)
and :func:`derive_and_load` for a user's own arm (SymPy, with an on-disk
cache outside the installed package).

Every generated module ``<name>.py`` has a C twin ``<name>.c`` beside it
(:mod:`fjctl.symbolic.ccode`), with the same inputs hash in its header:
committed for the built-in arms, written with the module for a derived one.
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
from ._twins import record_builder, write_c, write_c_twin

if TYPE_CHECKING:
    from .symbolic import SymbolicArm
    from .symbolic.rnea import ProgramArm

__all__ = [
    "BUILTIN_MODELS",
    "C_CHECK_TOLERANCE",
    "load_or_derive",
    "cache_dir",
    "check_builtin",
    "derive_and_load",
    "generated_c_path",
    "generated_path",
    "load_generated",
    "read_header_hash",
    "regenerate_builtin",
    "write_c_twin",
]

#: Names of the built-in arms shipped in ``fjctl/_generated``.
BUILTIN_MODELS = ("paper_two_link", "paper_two_link_payload", "planar_2", "planar_3")

_HASH_RE = re.compile(r"^(?:#|//) inputs-sha256: ([0-9a-f]{64})$", re.MULTILINE)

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


def generated_c_path(name: str) -> Path:
    """Path of the committed C twin of a built-in arm's module.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_MODELS`.

    Returns
    -------
    pathlib.Path
    """
    return generated_path(name).with_suffix(".c")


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
        A generated module, or its C twin.

    Returns
    -------
    str or None
    """
    match = _HASH_RE.search(Path(path).read_text())
    return match.group(1) if match else None


def regenerate_builtin(name: str) -> Path:
    """Derive built-in arm ``name`` and rewrite its generated module and C twin.

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_MODELS`.

    Returns
    -------
    pathlib.Path
        The module written (its C twin is :func:`generated_c_path`).
    """
    from .symbolic import BUILTIN_ARMS, write_module
    from .symbolic.ccode import write_c_source

    if name not in BUILTIN_ARMS:
        raise ValueError(f"unknown built-in model {name!r}; expected one of {tuple(BUILTIN_ARMS)}")
    arm = BUILTIN_ARMS[name]()
    write_c_source(arm, generated_c_path(name))
    return write_module(arm, generated_path(name))


def check_builtin(name: str, numeric: bool = True) -> tuple[bool, str]:
    """Whether the committed module of ``name`` and its C twin are fresh.

    Fresh means: both files exist and their header hashes equal the hash of
    the current derivation inputs (spec text, code-generator version and
    sources); with ``numeric``, also that the committed C, compiled, agrees
    with a fresh derivation's Python module at seeded random points (to
    :data:`C_CHECK_TOLERANCE`, relative to each result's magnitude; skipped,
    and said so in the message, when there is no C compiler).

    Parameters
    ----------
    name : str
        One of :data:`BUILTIN_MODELS`.
    numeric : bool
        Compile and compare the C (a few seconds per model on first use).

    Returns
    -------
    fresh : bool
    message : str
    """
    from .symbolic import BUILTIN_ARMS, inputs_hash

    arm = BUILTIN_ARMS[name]()
    expected = inputs_hash(arm)
    for path in (generated_path(name), generated_c_path(name)):
        if not path.exists():
            return False, f"{name}: missing {path}"
        recorded = read_header_hash(path)
        if recorded != expected:
            return False, f"{name}: {path.name} stale (header {recorded}, derivation {expected})"
    message = f"{name}: fresh, .py and .c ({expected[:12]})"
    if not numeric:
        return True, message
    from .ccore import find_compiler

    if find_compiler() is None:
        return True, message + "; C not compared (no C compiler)"
    return _compare_c(arm, generated_c_path(name), message)


#: Largest relative difference :func:`check_builtin` accepts between the
#: committed C and a fresh derivation's Python module.
C_CHECK_TOLERANCE = 1e-12


def _compare_c(arm: SymbolicArm, c_path: Path, message: str) -> tuple[bool, str]:
    """Compare the C at ``c_path`` with the Python module freshly generated for ``arm``."""
    from .ccore.models import compare_with_module, read_model_source
    from .symbolic import generate_module_source

    fresh = ModuleType(f"fjctl_fresh_{arm.name}")
    fresh.__file__ = str(c_path.with_suffix(".py"))
    exec(compile(generate_module_source(arm), fresh.__file__, "exec"), fresh.__dict__)
    model = read_model_source(c_path, fresh)
    if model is None:
        return False, f"{arm.name}: {c_path.name} has no prefix line or another inputs hash"
    worst = compare_with_module(model, fresh, points=20, seed=20220513)
    bad = {k: v for k, v in worst.items() if not v <= C_CHECK_TOLERANCE}
    if bad:
        listed = ", ".join(f"{k} {v:.1e}" for k, v in bad.items())
        return False, f"{arm.name}: {c_path.name} differs from a fresh derivation ({listed})"
    return True, message + f"; C matches a fresh derivation (to {max(worst.values()):.1e})"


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
        The generated arm module (see :meth:`fjctl.robot.FlexibleJointRobot.kernels`).
    """
    return load_or_derive(arm.name, arm.spec, lambda: arm)


def load_or_derive(name: str, spec: str,
                   build: Callable[[], SymbolicArm | ProgramArm]) -> ModuleType:
    """Import the cached module of model ``name``, deriving it with ``build()`` if needed.

    A derivation writes the module and its C twin (same name, ``.c``) to
    :func:`cache_dir`; ``build`` is remembered for this process, so a twin
    found missing later (:func:`write_c_twin`) is derived without asking
    again.

    Parameters
    ----------
    name : str
        Model name (a Python identifier).
    spec : str
        The model's specification text (its inputs hash keys the cache).
    build : callable
        Returns the :class:`~fjctl.symbolic.SymbolicArm` (or, for a URDF arm,
        the :class:`~fjctl.symbolic.rnea.ProgramArm`); called only when the
        cache has no fresh module (so a cache hit costs no SymPy work).

    Returns
    -------
    module
    """
    from ._specs import inputs_hash

    digest = inputs_hash(spec)
    path = cache_dir() / f"{name}_{digest[:16]}.py"
    record_builder(path, name, build)
    if not path.exists() or read_header_hash(path) != digest:
        from .symbolic import write_module

        path.parent.mkdir(parents=True, exist_ok=True)
        arm = build()
        write_c(arm, path.with_suffix(".c"), digest)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        write_module(arm, tmp)
        os.replace(tmp, path)
    # A fresh module without its C twin (a cache older than the C) gets it
    # when it is asked for: write_c_twin, from fjctl.ccore.model_c_source.
    return import_file(f"fjctl_cache_{name}_{digest[:16]}", path)


