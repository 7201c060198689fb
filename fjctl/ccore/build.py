"""Compile C sources into cached shared libraries and load them with cffi.

A library is cached under ``<cache_dir>/c/`` (see :func:`fjctl._cache.cache_dir`)
by the SHA-256 of its source, the compiler's identity and the flags
(:func:`fjctl.ccore.compiler.source_key`): the same source compiles once per
machine, a new compiler or new flags rebuild, and source that does not change
(an edit to a docstring of the Python that emits it, say) reuses the library.

Concurrent builders (Dask workers starting together) each compile to a
private temporary name and rename the result into place, which is atomic: a
reader sees the old file, the new one or none, never half a file.  Every
library exports ``fjctl_library_key()``, which returns the key it was built
under; a file that does not load, or answers with another key, is rebuilt.

Libraries are plain C ABI: loaded with cffi's ABI mode (``ffi.dlopen``), no
Python headers and no build step at install time.
"""

from __future__ import annotations

import os
import shlex
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cffi

from .._cache import cache_dir
from .compiler import Compiler, CompilerError, find_compiler, library_suffix, source_key

__all__ = ["Library", "build_library", "environment_flags", "library_dir"]

_KEY_FUNCTION = "fjctl_library_key"
_LOADED: dict[str, Library] = {}
_BUILDING: dict[str, threading.Lock] = {}
_LOCK = threading.Lock()


@dataclass(frozen=True)
class Library:
    """A loaded shared library.

    Attributes
    ----------
    ffi : cffi.FFI
        The FFI its declarations were read into (use it for casts and
        buffers).
    lib : object
        The loaded library: its declared functions are attributes.
    path : pathlib.Path
        The file it was loaded from.
    key : str
        Its cache key.
    compiled : bool
        True when this call compiled it, False when it came from the cache.
    """

    ffi: Any
    lib: Any
    path: Path
    key: str
    compiled: bool


def library_dir() -> Path:
    """Directory of the compiled libraries.

    Returns
    -------
    pathlib.Path
        ``<cache_dir>/c`` (see :func:`fjctl._cache.cache_dir`).
    """
    return cache_dir() / "c"


def _with_key_function(source: str, key: str) -> str:
    return (f"{source}\n\nconst char *{_KEY_FUNCTION}(void);\n"
            f"const char *{_KEY_FUNCTION}(void) {{ return \"{key}\"; }}\n")


def _load(path: Path, cdef: str, key: str) -> Any | None:
    """(ffi, lib) of ``path`` if it loads and carries ``key``, else None."""
    ffi = cffi.FFI()
    ffi.cdef(cdef)
    ffi.cdef(f"const char *{_KEY_FUNCTION}(void);")
    try:
        lib = ffi.dlopen(str(path))
        found = ffi.string(getattr(lib, _KEY_FUNCTION)()).decode()
    except (OSError, AttributeError):
        return None
    if found != key:
        return None
    return ffi, lib


def _compile_into(compiler: Compiler, source: str, target: Path,
                  extra_flags: tuple[str, ...]) -> None:
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=target.stem + ".", suffix=".c", dir=target.parent)
    tmp_source = Path(tmp_name)
    tmp_library = tmp_source.with_suffix(library_suffix())
    try:
        with os.fdopen(fd, "w") as fh:
            fh.write(source)
        compiler.build(tmp_source, tmp_library, extra_flags)
        os.replace(tmp_library, target)
    finally:
        tmp_source.unlink(missing_ok=True)
        tmp_library.unlink(missing_ok=True)


def environment_flags() -> tuple[str, ...]:
    """Compiler flags from ``$FJCTL_CFLAGS``, split as a shell would split them.

    For instrumented builds of every library fjctl compiles, e.g.
    ``FJCTL_CFLAGS="-fsanitize=address,undefined -fno-sanitize-recover=all"``
    (with the sanitizer runtime preloaded into Python).  The flags are part
    of each library's cache key, so instrumented and plain builds do not mix.

    Returns
    -------
    tuple of str

    Raises
    ------
    CompilerError
        If the variable cannot be split (an unbalanced quote).
    """
    text = os.environ.get("FJCTL_CFLAGS", "")
    try:
        return tuple(shlex.split(text))
    except ValueError as exc:
        raise CompilerError(f"$FJCTL_CFLAGS = {text!r} cannot be split into flags: {exc}") from exc


def build_library(
    source: str,
    cdef: str,
    *,
    name: str = "fjctl",
    compiler: Compiler | None = None,
    extra_flags: tuple[str, ...] = (),
    directory: Path | None = None,
) -> Library:
    """Compile (or load from the cache) the C source ``source`` and load it.

    Parameters
    ----------
    source : str
        A complete C99 translation unit.
    cdef : str
        The declarations cffi needs of the functions Python calls (C
        prototypes, ``typedef`` s).
    name : str
        Readable prefix of the cached file's name.
    compiler : Compiler, optional
        Default :func:`fjctl.ccore.compiler.find_compiler`.
    extra_flags : tuple of str
        Flags after the fixed ones and those of ``$FJCTL_CFLAGS``
        (:func:`environment_flags`); all are part of the cache key.
    directory : pathlib.Path, optional
        Where to cache; default :func:`library_dir`.

    Returns
    -------
    Library

    Raises
    ------
    CompilerError
        If there is no C compiler, or it fails on ``source``.
    """
    if compiler is None:
        compiler = find_compiler()
        if compiler is None:
            raise CompilerError(
                "no C compiler found: set $CC, install gcc or clang, or "
                "'pip install ziglang' (a clang in a wheel)"
            )
    extra_flags = (*environment_flags(), *extra_flags)
    key = source_key(source, compiler, extra_flags)
    folder = library_dir() if directory is None else directory
    path = folder / f"{name}-{key[:32]}{library_suffix()}"
    with _LOCK:
        known = _LOADED.get(str(path))
        lock = _BUILDING.setdefault(str(path), threading.Lock())
    if known is not None:
        return known
    # One build per library at a time in this process; different libraries
    # (a diagram and the integrators) compile side by side in threads.
    with lock:
        with _LOCK:
            known = _LOADED.get(str(path))
        if known is not None:
            return known
        loaded = _load(path, cdef, key) if path.exists() else None
        compiled = loaded is None
        if loaded is None:
            # Missing, truncated, or built from other source: build it again.
            _compile_into(compiler, _with_key_function(source, key), path, extra_flags)
            loaded = _load(path, cdef, key)
            if loaded is None:
                raise CompilerError(f"the library just built at {path} does not load")
        ffi, lib = loaded
        library = Library(ffi, lib, path, key, compiled)
        with _LOCK:
            _LOADED[str(path)] = library
        return library
