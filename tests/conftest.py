"""Shared fixtures: keep run-time derived modules out of the user's cache.

The suite compiles many small numba kernels once each and runs them briefly,
so LLVM optimisation costs more than it saves: tests compile at optimisation
level 0 unless NUMBA_OPT is set (this must happen before numba is imported).
Benchmarks and ``fjctl reproduce`` run with numba's defaults.
"""

from __future__ import annotations

import os

os.environ.setdefault("NUMBA_OPT", "0")

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _isolated_cache_dir(tmp_path_factory):
    # Safety net for the whole session: any robot derived at run time (custom
    # arms, planar arms with n not in {2, 3}) is written below pytest's tmp
    # directory, never to ~/.cache/fjctl.
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("FJCTL_CACHE_DIR", str(tmp_path_factory.mktemp("fjctl-cache")))
        yield


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    """A fresh, empty FJCTL_CACHE_DIR for one test (to inspect what gets written)."""
    path = tmp_path / "fjctl-cache"
    monkeypatch.setenv("FJCTL_CACHE_DIR", str(path))
    return path
