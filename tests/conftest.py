"""Shared fixtures: keep run-time derived modules out of the user's cache.

Memory checks for the compiled code: glibc's malloc perturbation
(``mallopt(M_PERTURB)``, what ``MALLOC_PERTURB_`` sets) fills every freed
block with a byte pattern at once, so compiled code that reads freed memory
sees the pattern (or whatever reused the memory) rather than the old, still
plausible values, and the compiled-against-interpreted tests catch it.
"""

from __future__ import annotations

import pytest


def _perturb_malloc(byte: int = 0xA5) -> bool:
    """Turn on glibc's malloc perturbation for this process; False elsewhere."""
    import ctypes
    import platform

    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    m_perturb = -6  # from glibc's malloc.h
    return bool(ctypes.CDLL(None).mallopt(m_perturb, byte))


#: Whether freed memory is overwritten at once in this test process.
MALLOC_PERTURBED = _perturb_malloc()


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
