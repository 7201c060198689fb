"""The C matrix exponential (``fjctl/ccore/runtime/expm.c``) against its numpy twin."""

from __future__ import annotations

import numpy as np
import pytest

import fjctl
from fjctl.ccore.build import build_library
from fjctl.ccore.emitters import runtime_source
from fjctl.digital.expm import expm_numpy, pade_choice

_WRAPPER = """
void fjctl_test_expm(int m, const double *A, double *X, double *work);
void fjctl_test_expm(int m, const double *A, double *X, double *work) {
    fj_expm(m, A, X, work);
}
"""


@pytest.fixture(scope="module")
def c_expm():
    library = build_library(runtime_source("expm") + _WRAPPER,
                            "void fjctl_test_expm(int m, const double *A, double *X, "
                            "double *work);", name="test-expm")
    ffi = library.ffi

    def expm(A):
        A = np.ascontiguousarray(A, dtype=float)
        m = A.shape[0]
        X = np.empty_like(A)
        work = np.empty(12 * m * m + 2 * m)
        library.lib.fjctl_test_expm(m, ffi.cast("double *", A.ctypes.data),
                                    ffi.cast("double *", X.ctypes.data),
                                    ffi.cast("double *", work.ctypes.data))
        return X

    return expm


def _matrices():
    rng = np.random.default_rng(20261225)
    for norm in (1e-3, 0.1, 0.5, 1.5, 4.0, 20.0, 100.0):
        for m in (1, 3, 8):
            A = rng.normal(size=(m, m))
            yield A * norm / np.abs(A).sum(axis=0).max()
    robot = fjctl.models.paper_two_link()
    for ts in (1e-4, 1e-3, 1e-2):
        for form in ("exact", "paper"):
            x = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2),
                                rng.uniform(-1, 1, 2), rng.uniform(-2, 2, 2)])
            yield robot.jacobian(robot.conventional_to_new(x), rng.normal(size=2),
                                 state="new", form=form) * ts
    yield np.zeros((4, 4))
    yield 3.0 * np.eye(5, k=1)  # nilpotent


def test_c_expm_equals_the_numpy_twin(c_expm):
    degrees = set()
    for A in _matrices():
        degrees.add(pade_choice(A))
        X, E = c_expm(A), expm_numpy(A)
        assert np.all(np.isfinite(X))
        # The same degree and squarings; the products differ only in the
        # order of summation (BLAS against loops).
        assert np.linalg.norm(X - E) <= 1e-13 * np.linalg.norm(E), A
    assert {m for m, _ in degrees} == {3, 5, 7, 9, 13}
    assert any(s > 0 for _, s in degrees)
