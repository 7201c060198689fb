"""The integrators' step loops compiled in a second process while this one compiles a diagram.

The first simulation on a machine compiles two independent things: the
diagram's block kernels and wiring (:mod:`fjctl.blocks`, :mod:`fjctl.fused`),
and the step loop of its solver (:func:`fjctl.integrators.compiled_loop`),
which every later diagram shares through numba's disk cache.  Compiling
is single-threaded, so on a machine with a second core the loop is
compiled there, by ``python -m fjctl._background METHOD``, while this
process compiles the diagram; this process then loads the loop from the
disk cache instead of compiling it.

A helper process is started only when it can help: the disk cache is in
use (:func:`fjctl.integrators.caching.disk_cache_enabled`), there are at
least two CPUs, this process has not compiled or loaded the loop yet, and
no earlier process has left the loop's marker in
``<cache_dir>/integrators/`` (written once the loop is on disk, under a
digest of the integrators' sources and the toolchain, so an edit or an
upgrade starts afresh).  ``FJCTL_BACKGROUND_COMPILE=0`` turns it off.
Whatever happens to the helper, this process compiles the loop itself if
it finds nothing on disk: the helper saves time, never results.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

__all__ = ["ENV_SWITCH", "join", "marker", "start"]

#: Environment variable that turns background compilation off when "0".
ENV_SWITCH = "FJCTL_BACKGROUND_COMPILE"

#: Longest wait for a helper (seconds): a cold compile of the BDF loop
#: takes seconds, so a helper still running after this is stuck.
_JOIN_TIMEOUT = 600.0

#: Helper processes of this process, by method.
_HELPERS: dict[str, subprocess.Popen[bytes]] = {}
#: Methods whose loop this process has compiled or loaded.
_DONE: set[str] = set()


def marker(method: str) -> Path:
    """The file that says the compiled loop of ``method`` is in the disk cache.

    Parameters
    ----------
    method : {"RK45", "BDF"}

    Returns
    -------
    pathlib.Path
        Under :func:`fjctl._cache.cache_dir`, named by a digest of the
        integrators' sources, the toolchain and ``method``.
    """
    from ._cache import cache_dir, digest, toolchain
    from .integrators.caching import source_digest

    key = digest([source_digest(), *toolchain(), method])
    return cache_dir() / "integrators" / f"{method}-{key[:32]}.compiled"


def _wanted(method: str) -> bool:
    from .integrators import COMPILED_METHODS
    from .integrators.caching import disk_cache_enabled

    if method not in COMPILED_METHODS or method in _DONE or method in _HELPERS:
        return False
    if os.environ.get(ENV_SWITCH, "1") == "0" or not disk_cache_enabled():
        return False
    if _cpus() < 2:
        return False
    return not marker(method).exists()


def _cpus() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not on Linux
        return os.cpu_count() or 1


def start(method: str) -> bool:
    """Start compiling the step loop of ``method`` in a helper process, if that helps.

    Parameters
    ----------
    method : str
        The solver method the simulation will use; anything but a compiled
        method (``"RK45"``, ``"BDF"``) is ignored.

    Returns
    -------
    bool
        Whether a helper was started.
    """
    if not _wanted(method):
        return False
    try:
        _HELPERS[method] = subprocess.Popen(
            [sys.executable, "-m", "fjctl._background", method],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
    except OSError:
        return False
    return True


def join(method: str) -> None:
    """Wait for the helper compiling ``method`` (if any), then compile or load the loop here.

    Afterwards the loop is in this process (:func:`fjctl.integrators.compiled_loop`
    returns it at once), and its marker is written for later processes.

    Parameters
    ----------
    method : {"RK45", "BDF"}
    """
    from .integrators import COMPILED_METHODS, compiled_loop
    from .integrators.caching import disk_cache_enabled

    if method not in COMPILED_METHODS or method in _DONE:
        return
    helper = _HELPERS.pop(method, None)
    if helper is not None:
        try:
            helper.wait(timeout=_JOIN_TIMEOUT)
        except subprocess.TimeoutExpired:
            helper.kill()
            helper.wait()
    compiled_loop(method)
    _DONE.add(method)
    if disk_cache_enabled():
        _write_marker(method)


def _write_marker(method: str) -> None:
    from ._cache import write_once

    # an unwritable cache (write_once gives False): the next process just compiles
    write_once(marker(method), "")


def _main(argv: list[str]) -> int:
    from .integrators import COMPILED_METHODS, compiled_loop

    if len(argv) != 1 or argv[0] not in COMPILED_METHODS:
        print(f"usage: python -m fjctl._background {{{','.join(COMPILED_METHODS)}}}",
              file=sys.stderr)
        return 2
    compiled_loop(argv[0])
    _write_marker(argv[0])
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
