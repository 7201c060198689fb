"""LU factorisation and solve for BDF's Newton iterations, compiled.

The factors are LAPACK's (``dgetrf``, through numba's own binding of
SciPy's LAPACK) when numba provides the binding, else those of a port of
the same algorithm in loops.  ``a`` is C-ordered and factored as the
Fortran matrix ``a.T``: the caller stores the transpose of the matrix it
means, which costs nothing when it is filled element by element.
"""

from __future__ import annotations

from .common import jit

__all__: list[str] = []

try:
    # numba's own binding of LAPACK ?getrf (through SciPy's cython_lapack):
    # a named symbol, so functions calling it can be cached on disk, unlike
    # a ctypes pointer.  It is not public numba API; without it the
    # factorisation falls back to the loops below, which are slower for
    # large matrices (no blocking, no vectorised kernels).
    from numba import types as _nb_types
    from numba.np.linalg import _LAPACK

    _xxgetrf = _LAPACK().numba_xxgetrf(_nb_types.float64)
    #: Whether :func:`lu_factor` calls LAPACK.
    HAVE_GETRF = True
except Exception:  # pragma: no cover - depends on numba internals
    _xxgetrf = None
    HAVE_GETRF = False


@jit
def lu_factor_loops(a, piv):
    """LU with partial pivoting of ``a.T``, in place, in LAPACK's layout.

    ``a`` is C-ordered, hence read as the Fortran matrix ``a.T``; ``piv``
    holds 1-based row interchanges, as ``dgetrf`` returns them.
    """
    n = a.shape[0]
    for c in range(n):  # column c of the Fortran matrix is row c of a
        p = c
        big = abs(a[c, c])
        for r in range(c + 1, n):
            if abs(a[c, r]) > big:
                big = abs(a[c, r])
                p = r
        piv[c] = p + 1
        if p != c:
            for j in range(n):
                tmp = a[j, c]
                a[j, c] = a[j, p]
                a[j, p] = tmp
        pivot = a[c, c]
        if pivot == 0.0:
            continue  # singular: the solve gives inf/nan, and Newton fails
        for r in range(c + 1, n):
            a[c, r] /= pivot
        for j in range(c + 1, n):
            w = a[j, c]
            if w != 0.0:
                for r in range(c + 1, n):
                    a[j, r] -= a[c, r] * w


@jit
def lu_factor(a, piv):
    """Factor the Fortran matrix ``a.T`` in place (``dgetrf``); returns LAPACK's info."""
    n = a.shape[0]
    if HAVE_GETRF:
        return _xxgetrf(100, n, n, a.ctypes, n, piv.ctypes)  # 100 = ord("d")
    lu_factor_loops(a, piv)
    return 0


@jit
def lu_solve(lu, piv, b):
    """Solve ``M x = b`` in place, ``lu`` holding the factors of ``M`` from :func:`lu_factor`.

    ``lu`` is C-ordered and stores the Fortran factors of ``M`` (element
    ``(i, j)`` of ``L`` or ``U`` is ``lu[j, i]``).
    """
    n = lu.shape[0]
    for c in range(n):
        p = piv[c] - 1
        if p != c:
            tmp = b[c]
            b[c] = b[p]
            b[p] = tmp
    for j in range(n):  # L y = b, column by column (rows of lu)
        bj = b[j]
        if bj != 0.0:
            for i in range(j + 1, n):
                b[i] -= lu[j, i] * bj
    for j in range(n - 1, -1, -1):  # U x = y
        b[j] /= lu[j, j]
        bj = b[j]
        for i in range(j):
            b[i] -= lu[j, i] * bj
    return b

