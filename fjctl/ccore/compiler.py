"""Find a C compiler and build shared libraries with it.

fjctl compiles plain C99 (no Python headers), so any C compiler that makes a
shared library will do.  :func:`find_compiler` looks, in this order, for

1. ``$CC`` (a command line, split like a shell would; when it is set and
   does not work, that is an error naming it, not a silent fallback);
2. ``cc``, ``gcc`` and ``clang`` on ``PATH``;
3. the clang shipped in the ``ziglang`` wheel (``python -m ziglang cc``), so a
   machine with only Python and pip gets the compiled path from
   ``pip install fjctl``.

With none of them, :func:`find_compiler` returns ``None`` and callers run the
interpreted path.

The flags are fixed (:data:`FLAGS`): ``-O2`` with floating-point contraction
off, so that the compiled code rounds as numpy does, operation by operation,
on every architecture (gcc contracts ``a * b + c`` into a fused multiply-add
by default where the target has one).  A call to an undeclared function is
an error, not a symbol left for the loader to miss.  No ``-ffast-math``: the twin tests
compare compiled and interpreted evaluations to 1e-12.
"""

from __future__ import annotations

import functools
import hashlib
import importlib.util
import os
import shlex
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

__all__ = ["FLAGS", "Compiler", "CompilerError", "find_compiler"]

#: Flags of every shared library fjctl builds (see the module docstring).
FLAGS: tuple[str, ...] = ("-std=c99", "-O2", "-ffp-contract=off", "-fPIC", "-shared",
                          "-Werror=implicit-function-declaration")

#: Seconds a compiler may take to print its version or build one library.
_VERSION_TIMEOUT = 60.0
_BUILD_TIMEOUT = 600.0


class CompilerError(RuntimeError):
    """A C compiler that was asked for is missing or broken, or a build failed."""


@dataclass(frozen=True)
class Compiler:
    """A working C compiler.

    Attributes
    ----------
    command : tuple of str
        The command line that runs it (``("gcc",)``, ``(python, "-m",
        "ziglang", "cc")``, or ``$CC`` split).
    version : str
        The first line of its ``--version``; part of every cache key, so a
        compiler upgrade rebuilds.
    origin : str
        Where it was found: ``"$CC"``, ``"PATH"`` or ``"ziglang"``.
    """

    command: tuple[str, ...]
    version: str
    origin: str

    @property
    def identity(self) -> str:
        """Command and version, as one string for cache keys."""
        return " ".join(self.command) + " | " + self.version

    def build(self, source: Path, output: Path, extra_flags: tuple[str, ...] = ()) -> None:
        """Compile the C file ``source`` into the shared library ``output``.

        Parameters
        ----------
        source : pathlib.Path
            A C99 translation unit.
        output : pathlib.Path
            The library to write.
        extra_flags : tuple of str
            Flags after :data:`FLAGS` (sanitizers, warnings).

        Raises
        ------
        CompilerError
            If the compiler fails; the message holds its diagnostics.
        """
        cmd = [*self.command, *FLAGS, *extra_flags, "-o", str(output), str(source), "-lm"]
        try:
            done = subprocess.run(cmd, capture_output=True, text=True, timeout=_BUILD_TIMEOUT,
                                  check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            raise CompilerError(f"C compiler {' '.join(self.command)!r} could not run: "
                                f"{exc}") from exc
        if done.returncode != 0:
            raise CompilerError(
                f"C compiler {' '.join(self.command)!r} failed on {source.name} "
                f"(exit {done.returncode}):\n{(done.stderr or done.stdout).strip()[:4000]}"
            )


def _version(command: list[str]) -> str | None:
    """First line of ``command --version``, or None when it does not run."""
    try:
        done = subprocess.run([*command, "--version"], capture_output=True, text=True,
                              timeout=_VERSION_TIMEOUT, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if done.returncode != 0:
        return None
    lines = (done.stdout or done.stderr).strip().splitlines()
    return lines[0] if lines else "unknown version"


def _from_env(value: str) -> Compiler:
    command = shlex.split(value)
    if not command:
        raise CompilerError("$CC is set but empty: unset it, or name a C compiler")
    version = _version(command)
    if version is None:
        raise CompilerError(
            f"$CC={value!r} does not run as a C compiler ('{value} --version' failed): "
            "fix or unset CC"
        )
    return Compiler(tuple(command), version, "$CC")


def _search() -> Compiler | None:
    for name in ("cc", "gcc", "clang"):
        path = shutil.which(name)
        if path is None:
            continue
        version = _version([path])
        if version is not None:
            return Compiler((path,), version, "PATH")
    if importlib.util.find_spec("ziglang") is not None:
        command = [sys.executable, "-m", "ziglang", "cc"]
        version = _version(command)
        if version is not None:
            return Compiler(tuple(command), version, "ziglang")
    return None


@functools.lru_cache(maxsize=8)
def _find(cc: str | None, path: str | None) -> Compiler | None:
    # Keyed by $CC and $PATH, so a test (or a user) that changes either gets a
    # fresh search, while a simulation does not spawn a process per call.
    del path
    if cc is not None:
        return _from_env(cc)
    return _search()


def find_compiler() -> Compiler | None:
    """The C compiler fjctl builds with, or None when there is none.

    Returns
    -------
    Compiler or None
        See the module docstring for the search order.

    Raises
    ------
    CompilerError
        If ``$CC`` is set but does not run.
    """
    return _find(os.environ.get("CC"), os.environ.get("PATH"))


def source_key(source: str, compiler: Compiler, extra_flags: tuple[str, ...] = ()) -> str:
    """Cache key of a library: SHA-256 of its source, the compiler and the flags.

    Parameters
    ----------
    source : str
        The C source text.
    compiler : Compiler
    extra_flags : tuple of str

    Returns
    -------
    str
        Hexadecimal digest.
    """
    h = hashlib.sha256()
    for part in (compiler.identity, " ".join(FLAGS + extra_flags), source):
        h.update(part.encode())
        h.update(b"\0")
    return h.hexdigest()


def library_suffix() -> str:
    """``.so``, ``.dylib`` or ``.dll`` for this platform."""
    if sys.platform == "darwin":
        return ".dylib"
    if sys.platform.startswith("win"):
        return ".dll"
    return ".so"


def describe(compiler: Compiler | None) -> str:
    """A one-line description for reports (``resp.solver``, ``fjctl info``)."""
    if compiler is None:
        return "no C compiler"
    return f"{' '.join(Path(c).name for c in compiler.command[-3:])} ({compiler.version})"
