"""fjctl's on-disk cache: where it is, and how its files are written and imported.

Two kinds of files live under :func:`cache_dir`:

* arm modules derived at run time (:func:`fjctl.derive.load_or_derive`),
  named by the hash of the model's specification;
* ``c/``: compiled C libraries (:mod:`fjctl.ccore.build`), named by the hash
  of their source, the compiler and its flags.

A file, once written, never changes: writers write a private temporary file
and rename it into place (:func:`write_once`), so parallel processes (Dask
workers) never read a partial one.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import types
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["cache_dir", "digest", "import_file", "write_once"]


def cache_dir() -> Path:
    """Directory of fjctl's cache (derived arms, compiled C libraries).

    ``$FJCTL_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/fjctl`` or
    ``~/.cache/fjctl``.  Never inside the installed package.

    Returns
    -------
    pathlib.Path
    """
    env = os.environ.get("FJCTL_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "fjctl"


def digest(parts: Iterable[str]) -> str:
    """SHA-256 (hex) of ``parts``, each terminated by a NUL byte (so parts cannot run together)."""
    h = hashlib.sha256()
    for part in parts:
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def write_once(path: Path, text: str) -> bool:
    """Write ``text`` to ``path`` atomically unless the file exists; False if it cannot be written.

    Parallel writers (worker processes) each write a private temporary file
    and rename it into place, so a reader never sees a partial file.
    """
    if path.exists():
        return True
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(text)
        os.replace(tmp, path)
    except OSError:
        return False
    return True


def import_file(
    module_name: str, path: Path, preset: dict[str, Any] | None = None
) -> types.ModuleType:
    """Import the module file ``path`` as ``module_name`` (once per process).

    The module is registered in :data:`sys.modules` before it runs (as an
    import would: pickling a function of it finds the module by name).
    ``preset`` holds globals set before the module's code runs.

    Raises
    ------
    ImportError
        If the file cannot be loaded.
    """
    existing = sys.modules.get(module_name)
    if existing is not None:
        return existing
    spec = importlib.util.spec_from_file_location(module_name, path)
    if spec is None or spec.loader is None:  # pragma: no cover - importlib contract
        raise ImportError(f"cannot import {path}")
    module = importlib.util.module_from_spec(spec)
    module.__dict__.update(preset or {})
    sys.modules[module_name] = module
    try:
        spec.loader.exec_module(module)
    except BaseException:
        del sys.modules[module_name]
        raise
    return module
