"""fjctl's on-disk cache: where it is, how its files are written and imported, and their keys.

Four kinds of files live under :func:`cache_dir`:

* arm modules derived at run time (:func:`fjctl.derive.load_or_derive`),
  named by the hash of the model's specification;
* ``kernels/``: the machine code of each compiled block kernel
  (:mod:`fjctl.blocks`), one folder per digest of exactly the source files
  and constants the kernel's code depends on (:func:`kernel_dependencies`),
  written by numba's cache under that digest (:func:`cache_by_digest`);
* ``fused/``: one module per fused diagram's wiring (:mod:`fjctl.fused`),
  named by a digest of its generated source and of its kernels' signatures
  (it calls the kernels through their addresses);
* ``integrators/``: markers of the solvers' step loops already in numba's
  cache (:mod:`fjctl._background`).

numba's own index checks only the time stamp of the file that defines a
function, not of the files the function calls into.  The digests are what
make the cache exact: a kernel's digest, or a wiring module's name, changes
whenever anything its compiled code depends on changes, and a file, once
written, never changes (rewriting it would change its time stamp and
invalidate numba's index).
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import sys
import sysconfig
import types
from collections.abc import Iterable
from functools import cache
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "cache_by_digest",
    "cache_dir",
    "digest",
    "import_file",
    "kernel_dependencies",
    "optimisation_level",
    "toolchain",
    "write_once",
]


def cache_dir() -> Path:
    """Directory of fjctl's cache (derived arms, compiled kernels, fused diagrams).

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


def optimisation_level() -> int:
    """numba's optimisation level (``NUMBA_OPT``), 0 to 3."""
    import numba

    return int(getattr(numba.config, "OPT", 3))


def toolchain() -> tuple[str, ...]:
    """What compiled code depends on besides fjctl's sources: numba, numpy, Python, ``NUMBA_OPT``.

    numba's own cache index ignores the optimisation level.
    """
    import numba

    return (numba.__version__, np.__version__, sys.version, str(optimisation_level()))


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

    The module is registered in :data:`sys.modules` before it runs: numba's
    disk cache re-imports a function's module by name when it loads cached
    machine code.  ``preset`` holds globals set before the module's code
    runs (a generated arm module compiles its kernels when it finds
    ``__fjctl_jit__``).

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


@cache
def _external_roots() -> tuple[str, ...]:
    """Directories of the standard library and installed packages (covered by :func:`toolchain`)."""
    paths = sysconfig.get_paths()
    roots = {paths[k] for k in ("stdlib", "platstdlib", "purelib", "platlib") if k in paths}
    return tuple(sorted(os.path.realpath(r) + os.sep for r in roots))


_PACKAGE_ROOT = os.path.realpath(Path(__file__).parent) + os.sep


def _tracked_file(filename: str | None) -> Path | None:
    """``filename`` if compiled code's key must cover its content, else None.

    Every real file counts (fjctl's, the cache's, a user's script) except
    those of the standard library and installed third-party packages, whose
    versions :func:`toolchain` records.  fjctl itself counts wherever it is
    installed.
    """
    if not filename or not os.path.isfile(filename):
        return None
    real = os.path.realpath(filename)
    if real.startswith(_PACKAGE_ROOT):
        return Path(real)
    if any(real.startswith(root) for root in _external_roots()):
        return None
    return Path(real)


def _names(code: types.CodeType) -> set[str]:
    """Global and attribute names a code object (and the code nested in it) refers to."""
    names = set(code.co_names)
    for const in code.co_consts:
        if isinstance(const, types.CodeType):
            names |= _names(const)
    return names


def _constant(value: Any) -> str | None:
    """A stable text of a closure constant, or None for what is not a constant."""
    if value is None or isinstance(value, (bool, int, float, complex, str, bytes)):
        return repr(value)
    if isinstance(value, np.generic):
        return f"{value.dtype}:{value!r}"
    if isinstance(value, np.ndarray):
        return f"ndarray:{value.dtype}:{value.shape}:{hashlib.sha256(value.tobytes()).hexdigest()}"
    return None


def kernel_dependencies(functions: Iterable[Any]) -> tuple[list[Path], list[str]]:
    """The source files and constants that compiled code of ``functions`` depends on.

    Follows what numba follows when it compiles: each function's globals
    and closure variables, recursively (numba dispatchers through their
    Python function, modules as whole files, classes through their module's
    file, tuples element by element).  Files of the standard library and of
    third-party packages are left out (see :func:`toolchain`).

    Parameters
    ----------
    functions : iterable of callable
        Python functions or numba dispatchers.

    Returns
    -------
    files : list of pathlib.Path
        Sorted, without duplicates.
    constants : list of str
        The bytecode of every function visited (by qualified name) and the
        text of every constant captured by a closure, in visiting order.
    """
    from numba.core.dispatcher import Dispatcher

    files: set[Path] = set()
    constants: list[str] = []
    seen: set[int] = set()
    stack = list(functions)[::-1]
    while stack:
        obj = stack.pop()
        if id(obj) in seen:
            continue
        seen.add(id(obj))
        if isinstance(obj, Dispatcher):
            stack.append(obj.py_func)
        elif isinstance(obj, types.ModuleType):
            path = _tracked_file(getattr(obj, "__file__", None))
            if path is not None:
                files.add(path)
        elif isinstance(obj, type):
            module = sys.modules.get(obj.__module__)
            if module is not None:
                stack.append(module)
        elif isinstance(obj, tuple):
            stack.extend(reversed(obj))
        elif isinstance(obj, types.FunctionType):
            code = obj.__code__
            path = _tracked_file(code.co_filename)
            if path is None and os.path.isfile(code.co_filename):
                continue  # a library function: its version is in the toolchain
            if path is not None:
                files.add(path)
            constants.append(f"code {obj.__qualname__}: {hashlib.sha256(code.co_code).hexdigest()}")
            for name in sorted(_names(code)):
                if name in obj.__globals__:
                    stack.append(obj.__globals__[name])
            for var, cell in zip(code.co_freevars, obj.__closure__ or (), strict=True):
                try:
                    value = cell.cell_contents
                except ValueError:  # an empty cell
                    continue
                text = _constant(value)
                if text is not None:
                    constants.append(f"{obj.__qualname__}.{var} = {text}")
                else:
                    stack.append(value)
        else:
            text = _constant(obj)
            constants.append(text if text is not None else _description(obj))
    return sorted(files), constants


def _description(obj: Any) -> str:
    """Text of another object a kernel's code reaches (a dict, a dataclass, a numba type).

    Its ``repr`` when that is deterministic (no memory address in it), else
    its type: an object numba compiles in as a constant changes the key
    whenever its ``repr`` does.
    """
    kind = f"{type(obj).__module__}.{type(obj).__qualname__}"
    if isinstance(obj, (set, frozenset)):
        # sorted: a set's order depends on the process's string hashing seed
        return f"{kind}: {sorted(map(repr, obj))}"
    try:
        text = repr(obj)
    except Exception:  # noqa: BLE001 - a broken __repr__ must not break compilation
        return kind
    return kind if " at 0x" in text else f"{kind}: {text}"


def cache_by_digest(dispatcher: Any, folder: str, key: str) -> bool:
    """Let numba cache the machine code of ``dispatcher`` under ``folder``, keyed by ``key``.

    numba caches a function under its source file and qualified name, and
    keys a closure's entries by a pickle of its captured values.  A block
    kernel is a closure of a kernel factory, and ``key`` (its content
    digest) already covers its code, the values it captures and every
    source file its compiled code reaches.  Keying the entry by ``key``
    alone, in a folder of its own, lets numba cache the kernel itself: no
    wrapper module around it, whose compilation would optimise and emit
    the kernel's whole machine code a second time.

    This relies on numba's cache classes (``numba.core.caching``), which are
    not public API; if they are not as expected, or the folder cannot be
    written, the dispatcher is left to compile in this process only.

    Parameters
    ----------
    dispatcher : numba dispatcher
        Not compiled yet (``numba.njit(fn)`` without ``cache``).
    folder : str
        Subfolder of :func:`cache_dir`.
    key : str
        Hex digest of everything the compiled code depends on.

    Returns
    -------
    bool
        Whether the dispatcher now caches on disk.
    """
    try:
        cache_class = _digest_cache_class(cache_dir() / folder / key[:32], key)
        dispatcher._cache = cache_class(dispatcher.py_func)
    except (ImportError, AttributeError, TypeError, RuntimeError, OSError):
        return False
    return True


def _digest_cache_class(directory: Path, key: str) -> Any:
    """A ``numba.core.caching.FunctionCache`` writing to ``directory``, keyed by ``key``."""
    from numba.core.caching import CompileResultCacheImpl, FunctionCache, _CacheLocator

    class DigestLocator(_CacheLocator):
        def __init__(self, py_func: Any, py_file: str) -> None:
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno

        def get_cache_path(self) -> str:
            return str(directory)

        def get_source_stamp(self) -> str:
            return key

        def get_disambiguator(self) -> str:
            return key[:16]

        @classmethod
        def from_function(cls, py_func: Any, py_file: str) -> DigestLocator | None:
            locator = cls(py_func, py_file)
            try:
                locator.ensure_cache_path()
            except OSError:  # unwritable: numba then finds no locator
                return None
            return locator

    class DigestCacheImpl(CompileResultCacheImpl):
        _locator_classes = [DigestLocator]

    class DigestCache(FunctionCache):
        _impl_class = DigestCacheImpl

        def _index_key(self, sig: Any, codegen: Any) -> tuple[Any, ...]:
            # numba's key adds a pickle of the closure's cells: ``key`` covers them
            return (sig, codegen.magic_tuple(), key)

    return DigestCache
