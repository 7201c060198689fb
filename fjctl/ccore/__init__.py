"""The C core: C sources for fjctl's models and blocks, compiled and loaded at run time.

* :mod:`fjctl.ccore.compiler` finds a C compiler (``$CC``, ``cc``/``gcc``/
  ``clang``, or the ``ziglang`` wheel's clang) and runs it with fixed flags;
* :mod:`fjctl.ccore.build` caches compiled libraries by the hash of their
  source, compiler and flags, and loads them with cffi's ABI mode;
* :mod:`fjctl.ccore.models` gives the C source of a robot model, printed from
  its SymPy derivation.

Everything compiled is plain C99 on ``<math.h>``: no Python headers, so a
compiler is the only build requirement.
"""

from __future__ import annotations

from .build import Library, build_library, library_dir
from .compiler import FLAGS, Compiler, CompilerError, find_compiler
from .models import ModelSource, model_c_source

__all__ = [
    "FLAGS",
    "Compiler",
    "CompilerError",
    "Library",
    "ModelSource",
    "build_library",
    "find_compiler",
    "library_dir",
    "model_c_source",
]
