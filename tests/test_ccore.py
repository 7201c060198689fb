"""The C core's compiler discovery, library cache and loading (fjctl.ccore)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import fjctl
from fjctl.ccore import CompilerError, build_library, find_compiler
from fjctl.ccore.compiler import FLAGS, source_key

SOURCE = textwrap.dedent("""
    #include <math.h>
    void fj_sines(const double *x, double *y, int n) {
        for (int i = 0; i < n; ++i) y[i] = sin(x[i]) + 0.5 * x[i] * x[i];
    }
""")
CDEF = "void fj_sines(const double *x, double *y, int n);"


def _call(library, x):
    y = np.empty_like(x)
    ffi = library.ffi
    library.lib.fj_sines(ffi.cast("double *", x.ctypes.data), ffi.cast("double *", y.ctypes.data),
                         x.size)
    return y


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("FJCTL_CACHE_DIR", str(tmp_path))
    return tmp_path / "c"


def test_compiled_function_matches_numpy(cache):
    x = np.random.default_rng(1).uniform(-3, 3, 17)
    library = build_library(SOURCE, CDEF, name="sines")
    # Same operations in the same order, contraction off: equal to the bit.
    np.testing.assert_array_equal(_call(library, x), np.sin(x) + 0.5 * x * x)
    assert library.path.parent == cache and library.path.exists()


def test_flags_keep_rounding_plain():
    assert "-ffp-contract=off" in FLAGS and not any("fast-math" in f for f in FLAGS)


def test_same_source_loads_from_cache_in_a_new_process(cache):
    first = build_library(SOURCE, CDEF, name="sines")
    script = textwrap.dedent(f"""
        from fjctl.ccore import build_library
        lib = build_library({SOURCE!r}, {CDEF!r}, name="sines")
        print(lib.compiled, lib.path)
    """)
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True,
                         check=True, env=os.environ.copy()).stdout.split()
    assert out == ["False", str(first.path)]


def test_key_covers_source_compiler_and_flags():
    compiler = find_compiler()
    assert compiler is not None
    base = source_key(SOURCE, compiler)
    assert source_key(SOURCE + "\n", compiler) != base
    assert source_key(SOURCE, compiler, ("-g",)) != base
    other = type(compiler)(compiler.command, compiler.version + " patched", compiler.origin)
    assert source_key(SOURCE, other) != base


def test_corrupted_library_is_rebuilt(cache):
    source = SOURCE.replace("0.5", "0.25")
    script = textwrap.dedent(f"""
        from fjctl.ccore import build_library
        lib = build_library({source!r}, {CDEF!r}, name="sines")
        print(lib.compiled, lib.path)
    """)
    env = os.environ.copy()
    compiled, path = subprocess.run([sys.executable, "-c", script], capture_output=True,
                                    text=True, check=True, env=env).stdout.split()
    assert compiled == "True"
    Path(path).write_bytes(b"\x7fELF truncated")
    compiled, again = subprocess.run([sys.executable, "-c", script], capture_output=True,
                                     text=True, check=True, env=env).stdout.split()
    assert (compiled, again) == ("True", path)
    x = np.linspace(-1, 1, 5)
    np.testing.assert_array_equal(_call(build_library(source, CDEF, name="sines"), x),
                                  np.sin(x) + 0.25 * x * x)


def test_concurrent_builders_get_one_valid_library(cache):
    source = SOURCE.replace("0.5", "0.125")
    script = textwrap.dedent(f"""
        import numpy as np
        from fjctl.ccore import build_library
        lib = build_library({source!r}, {CDEF!r}, name="sines")
        x = np.linspace(-2, 2, 9); y = np.empty(9)
        lib.lib.fj_sines(lib.ffi.cast("double *", x.ctypes.data),
                         lib.ffi.cast("double *", y.ctypes.data), 9)
        assert np.array_equal(y, np.sin(x) + 0.125 * x * x)
        print(lib.path)
    """)
    procs = [subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, env=os.environ.copy())
             for _ in range(4)]
    results = [p.communicate() for p in procs]
    assert all(p.returncode == 0 for p in procs), [err for _, err in results]
    paths = {out.strip() for out, _ in results}
    assert len(paths) == 1
    # No temporary file is left behind, only the library.
    assert sorted(f.name for f in cache.iterdir()) == [Path(paths.pop()).name]


def test_compile_error_carries_diagnostics(cache):
    with pytest.raises(CompilerError, match=r"failed on .*\.c .*\n.*error"):
        build_library("void broken(void) { return 1 }", "void broken(void);", name="bad")


def test_broken_cc_is_named(monkeypatch):
    monkeypatch.setenv("CC", "/nonexistent/compiler-xyz -O2")
    with pytest.raises(CompilerError, match=r"\$CC='/nonexistent/compiler-xyz -O2'"):
        find_compiler()
    monkeypatch.setenv("CC", "   ")
    with pytest.raises(CompilerError, match=r"\$CC is set but empty"):
        find_compiler()


def test_no_compiler_anywhere(monkeypatch, tmp_path):
    monkeypatch.delenv("CC", raising=False)
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr("importlib.util.find_spec", lambda name, *a: None)
    assert find_compiler() is None
    with pytest.raises(CompilerError, match="no C compiler found.*ziglang"):
        build_library(SOURCE, CDEF, name="none")


def test_cc_from_environment_is_used(monkeypatch):
    found = find_compiler()
    assert found is not None
    monkeypatch.setenv("CC", f"{found.command[-1]}")
    chosen = find_compiler()
    assert chosen is not None and chosen.origin == "$CC"


@pytest.mark.parametrize("dt", [0.0, 1e-4])
def test_a_simulated_loop_is_freed_with_its_compiled_code(dt):
    """The cache of compiled loops holds them weakly: a study's runs do not pile up."""
    import gc
    import weakref

    from fjctl.closedloop.compiled import _COMPILED

    robot = fjctl.models.paper_two_link()
    loop = fjctl.closed_loop(robot, fjctl.smc_controller(robot, dt=dt), plant=robot, dt=dt)
    fjctl.simulate(loop, 0.01)
    compiled = _COMPILED[loop]
    assert compiled.diagram is loop
    alive = weakref.ref(loop)
    del loop
    gc.collect()
    assert alive() is None and len([k for k in _COMPILED if k is alive()]) == 0
    with pytest.raises(ReferenceError, match="no longer exists"):
        compiled.diagram  # noqa: B018 - the property raises
