"""numba's on-disk cache for the integrators, keyed by the whole package's sources.

numba checks a cached function against the source file that defines it
only.  The step loops (:mod:`~fjctl.integrators.rk45`,
:mod:`~fjctl.integrators.bdf`) compile into themselves the helpers of
:mod:`~fjctl.integrators.common`, :mod:`~fjctl.integrators.linalg` and
:mod:`~fjctl.integrators.jacobian`, so an edit to one of those would leave
the loops' cached machine code stale.  :class:`PackageCacheLocator` gives
every cached function of this package a source stamp that covers all of the
package's modules: an edit to any of them recompiles the package's cached
functions, and nothing else (the other fjctl modules and the user's code
are not part of the stamp).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path
from typing import Any

import numba

__all__ = ["PACKAGE_DIR", "disk_cache_enabled", "source_digest", "source_files"]

#: Directory of the integrators package, whose modules make the source stamp.
PACKAGE_DIR = Path(__file__).resolve().parent


def source_files() -> tuple[Path, ...]:
    """The package's Python modules, in name order: what its compiled code depends on.

    Returns
    -------
    tuple of pathlib.Path
    """
    return tuple(sorted(PACKAGE_DIR.glob("*.py")))


_DIGESTS: dict[tuple[tuple[str, int, int], ...], str] = {}


def source_digest() -> str:
    """SHA-256 (hex) of the names and contents of :func:`source_files`.

    Recomputed when a file's modification time or size changes, so a file
    edited while the process runs is seen by the next compilation.  The
    package imports nothing else of fjctl, so this digest is its own.

    Returns
    -------
    str
    """
    files = source_files()
    stats = tuple((f.name, *_stat(f)) for f in files)
    digest = _DIGESTS.get(stats)
    if digest is None:
        h = hashlib.sha256()
        for f in files:
            h.update(f.name.encode())
            h.update(b"\0")
            h.update(f.read_bytes())
            h.update(b"\0")
        digest = _DIGESTS[stats] = h.hexdigest()
    return digest


def _stat(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_mtime_ns, st.st_size


class PackageCacheLocator:
    """numba cache locator for functions defined in this package.

    It wraps the locator numba would have chosen (same directory, same file
    names) and replaces only its source stamp with ``(the defining file's
    stamp, source_digest())``.
    """

    def __init__(self, inner: Any) -> None:
        self._inner = inner

    def get_source_stamp(self) -> Any:
        return (self._inner.get_source_stamp(), source_digest())

    def __getattr__(self, name: str) -> Any:
        # get_cache_path, get_disambiguator, ensure_cache_path, ...: numba's
        return getattr(self._inner, name)

    @classmethod
    def from_function(cls, py_func: Any, py_file: str) -> PackageCacheLocator | None:
        """A locator for ``py_func`` if it is defined in this package, else None."""
        try:
            inside = Path(py_file).resolve().parent == PACKAGE_DIR
        except OSError:
            inside = False
        if not inside:
            return None
        for klass in _numba_locator_classes():
            if klass is cls:
                continue
            inner = klass.from_function(py_func, py_file)
            if inner is not None:
                return cls(inner)
        return None


def _numba_locator_classes() -> list[Any]:
    from numba.core.caching import CacheImpl

    return CacheImpl._locator_classes


def _install() -> bool:
    """Put :class:`PackageCacheLocator` first in numba's locators; False if impossible.

    numba's list of locator classes is not public API, and a user's
    ``NUMBA_CACHE_LOCATOR_CLASSES`` replaces it: in both cases the package
    does not cache on disk rather than risk stale machine code.
    """
    if os.environ.get("NUMBA_CACHE_LOCATOR_CLASSES") or getattr(
        numba.config, "CACHE_LOCATOR_CLASSES", None
    ):
        return False
    try:
        classes = _numba_locator_classes()
    except (ImportError, AttributeError):  # pragma: no cover - depends on numba internals
        return False
    if not isinstance(classes, list):  # pragma: no cover - depends on numba internals
        return False
    if PackageCacheLocator not in classes:
        classes.insert(0, PackageCacheLocator)
    return True


def disk_cache_enabled() -> bool:
    """Whether the package's compiled functions are cached on disk in this process.

    numba caches optimised code only: unoptimised code (``NUMBA_OPT=0``)
    refers to run-time addresses, and numba would warn for every function
    it cannot cache.  Caching also needs :class:`PackageCacheLocator`.

    Returns
    -------
    bool
    """
    return _ENABLED


_ENABLED = int(getattr(numba.config, "OPT", 3)) > 0 and _install()
