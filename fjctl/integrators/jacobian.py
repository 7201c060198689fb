"""Forward-difference Jacobians of a compiled evaluation, dense or grouped by sparsity.

One implementation serves every system: the evaluation is an argument of
numba type :data:`~fjctl.integrators.EVALUATION_TYPE` (a first-class
function), so :func:`dense_fd_jacobian` and :func:`grouped_fd_jacobian`
are compiled once, with that one signature, and cached on disk.  They are
called

* from compiled code, with the evaluation a function value the caller
  received as an argument of that type, as the compiled BDF does::

      @numba.njit(MAT(EVALUATION_TYPE, F8, VEC, VEC, VEC), cache=True)
      def newton_matrix(fun, t, x, u, theta):
          return dense_fd_jacobian(fun, t, x, u, theta)

  A numba dispatcher from the caller's globals is accepted too
  (``dense_fd_jacobian(evaluate, t, x, u, theta)`` inside a jitted
  function), but numba then embeds the dispatcher's address in the
  caller's machine code and will not cache the caller on disk;

* from Python with the evaluation's dispatcher itself,
  ``dense_fd_jacobian(evaluate, t, x, u, theta)``: numba accepts a
  dispatcher for an argument of function type and looks up its compiled
  address at each call (a small cost beside the Jacobian's evaluations).
  The arrays must then be float64 (the pattern int64) and C-contiguous;
  :func:`fd_jacobian` converts and checks its arguments first, and should
  be preferred from Python.

Both forms take the same step for state ``j``, ``h = sqrt(eps) *
max(|x_j|, 1)`` (the square root of machine precision balances the
truncation error, proportional to ``h``, against the rounding error of the
difference, proportional to ``eps / h``), rounded so that ``x_j + h`` is
exactly representable, ``h = (x_j + h) - x_j``: the step divided by is
then the step taken.  Columns perturbed together in the grouped form have
no row in common (Curtis, Powell and Reid, 1974), so it returns the same
entries as the dense form, with fewer evaluations, whenever the pattern
holds every non-zero.
"""

from __future__ import annotations

from typing import Any

import numba
import numpy as np

from .common import CACHE, EPS, EVALUATION_TYPE, F8, IVEC, MAT, VEC, jit_inline

__all__ = [
    "FD_STEP_SCALE",
    "dense_fd_jacobian",
    "dense_pattern",
    "fd_jacobian",
    "grouped_fd_jacobian",
    "sparsity_pattern",
]

#: Relative forward-difference step, ``sqrt(eps)`` of float64.
FD_STEP_SCALE = float(np.sqrt(EPS))


@jit_inline
def fd_step(xj: float) -> float:
    """The forward-difference step of a state of value ``xj``, exactly representable."""
    h = FD_STEP_SCALE * max(abs(xj), 1.0)
    return (xj + h) - xj


# Explicit signatures: the evaluation's argument type is a function type, so
# numba compiles each of these once for every evaluation (a dispatcher
# argument without a signature would specialise them for each system).
_DENSE_SIGNATURE = MAT(EVALUATION_TYPE, F8, VEC, VEC, VEC)
_GROUPED_SIGNATURE = MAT(EVALUATION_TYPE, F8, VEC, VEC, VEC, IVEC, IVEC, IVEC)


@numba.njit(_DENSE_SIGNATURE, cache=CACHE, error_model="numpy")
def dense_fd_jacobian(fun, t, x, u, theta):
    """Forward-difference Jacobian of the derivative ``fun(t, x, u, theta)[0]``, every entry.

    Parameters
    ----------
    fun : EVALUATION_TYPE
        The evaluation ``fun(t, x, u, theta) -> (dx, y)``: a numba function
        value or dispatcher.
    t : float
        Time.
    x : ndarray of float64, shape (n,), C-contiguous
        State at which the Jacobian is taken.
    u : ndarray of float64, C-contiguous
        Inputs passed to ``fun`` (empty for a closed loop).
    theta : ndarray of float64, C-contiguous
        Parameters passed to ``fun``.

    Returns
    -------
    ndarray, shape (n, n)
        ``(fun(x + h_j e_j)[0][i] - fun(x)[0][i]) / h_j`` at ``(i, j)``, with
        the step of the module doc; costs ``1 + n`` evaluations.
    """
    n = x.shape[0]
    f0 = fun(t, x, u, theta)[0]
    jac = np.empty((n, n))
    xp = x.copy()
    for j in range(n):
        h = fd_step(x[j])
        xp[j] = x[j] + h
        f = fun(t, xp, u, theta)[0]
        for i in range(n):
            jac[i, j] = (f[i] - f0[i]) / h
        xp[j] = x[j]
    return jac


@numba.njit(_GROUPED_SIGNATURE, cache=CACHE, error_model="numpy")
def grouped_fd_jacobian(fun, t, x, u, theta, col_ptr, rows, group):
    """Forward-difference Jacobian of ``fun(t, x, u, theta)[0]`` with a known sparsity.

    Columns of one group (``group[j]``) have no row in common, so one
    evaluation perturbs all of them (Curtis, Powell and Reid, 1974).  The
    pattern is in compressed-column form: the rows of column ``j`` are
    ``rows[col_ptr[j]:col_ptr[j + 1]]``; entries outside it are zero.  The
    arrays are not checked here (:func:`fd_jacobian` checks them): a pattern
    not made by :func:`sparsity_pattern` or :func:`dense_pattern` for ``n``
    states can read outside the arrays.

    Parameters
    ----------
    fun : EVALUATION_TYPE
        The evaluation ``fun(t, x, u, theta) -> (dx, y)``.
    t : float
        Time.
    x : ndarray of float64, shape (n,), C-contiguous
        State at which the Jacobian is taken.
    u : ndarray of float64, C-contiguous
        Inputs passed to ``fun``.
    theta : ndarray of float64, C-contiguous
        Parameters passed to ``fun``.
    col_ptr, rows, group : ndarray of int64, C-contiguous
        The pattern and column groups, as :func:`sparsity_pattern` returns
        them.

    Returns
    -------
    ndarray, shape (n, n)
        The entries of the pattern as :func:`dense_fd_jacobian` computes
        them, zero elsewhere; costs ``1 + group.max() + 1`` evaluations.
    """
    n = x.shape[0]
    f0 = fun(t, x, u, theta)[0]
    jac = np.zeros((n, n))
    step = np.empty(n)
    for j in range(n):
        step[j] = fd_step(x[j])
    n_groups = 0
    for j in range(n):
        n_groups = max(n_groups, group[j] + 1)
    xp = x.copy()
    for g in range(n_groups):
        for j in range(n):
            if group[j] == g:
                xp[j] = x[j] + step[j]
        f = fun(t, xp, u, theta)[0]
        for j in range(n):
            if group[j] == g:
                xp[j] = x[j]
                for k in range(col_ptr[j], col_ptr[j + 1]):
                    i = rows[k]
                    jac[i, j] = (f[i] - f0[i]) / step[j]
    return jac


def sparsity_pattern(nonzero: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compressed-column pattern and greedy column groups of a boolean Jacobian pattern.

    Parameters
    ----------
    nonzero : ndarray of bool, shape (n, n)
        ``nonzero[i, j]``: entry ``(i, j)`` may be non-zero.

    Returns
    -------
    col_ptr, rows, group : ndarray of int64
        As :func:`grouped_fd_jacobian` takes them.  Columns are grouped
        greedily, the columns with most non-zeros first (the largest-first
        ordering of Coleman and More, 1983; ties in column order): a column
        joins the first group none of whose columns shares a row with it.
        Placing the densest columns first usually leaves fewer groups, hence
        fewer evaluations, than column order does.

    Raises
    ------
    ValueError
        If ``nonzero`` is not a square matrix.
    """
    nonzero = np.asarray(nonzero, dtype=bool)
    if nonzero.ndim != 2 or nonzero.shape[0] != nonzero.shape[1]:
        raise ValueError(f"nonzero must be a square boolean matrix, got shape {nonzero.shape}")
    n = nonzero.shape[0]
    counts = nonzero.sum(axis=0)
    col_ptr = np.concatenate(([0], np.cumsum(counts))).astype(np.int64)
    rows = np.concatenate(
        [np.flatnonzero(nonzero[:, j]) for j in range(n)] or [np.zeros(0, dtype=np.int64)]
    )
    group = np.empty(n, dtype=np.int64)
    taken: list[np.ndarray] = []  # rows covered by each group so far
    for j in np.argsort(-counts, kind="stable"):
        for g, covered in enumerate(taken):
            if not np.any(covered & nonzero[:, j]):
                covered |= nonzero[:, j]
                group[j] = g
                break
        else:
            group[j] = len(taken)
            taken.append(nonzero[:, j].copy())
    return col_ptr, rows.astype(np.int64), group


def dense_pattern(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(col_ptr, rows, group)`` of a dense ``n x n`` Jacobian, one column per group.

    Parameters
    ----------
    n : int
        Number of states.

    Returns
    -------
    col_ptr, rows, group : ndarray of int64
        As :func:`sparsity_pattern` returns them.
    """
    return sparsity_pattern(np.ones((n, n), dtype=bool))


def check_pattern(
    pattern: Any, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``pattern`` as three contiguous int64 arrays, checked against ``n`` states.

    Parameters
    ----------
    pattern : tuple of array_like
        ``(col_ptr, rows, group)``.
    n : int
        Number of states.

    Returns
    -------
    col_ptr, rows, group : ndarray of int64

    Raises
    ------
    ValueError
        If the arrays are not a compressed-column pattern of an ``n x n``
        matrix with one group number per column (what the compiled
        Jacobian would read out of bounds on).
    """
    try:
        col_ptr, rows, group = (
            np.ascontiguousarray(np.asarray(a).reshape(-1)) for a in pattern
        )
    except (TypeError, ValueError) as exc:
        raise ValueError(
            "pattern must be a tuple (col_ptr, rows, group) of integer arrays, as "
            f"sparsity_pattern returns; got {type(pattern).__name__}"
        ) from exc
    for name, arr in (("col_ptr", col_ptr), ("rows", rows), ("group", group)):
        if arr.size and not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"pattern's {name} must hold integers, got dtype {arr.dtype}")
    col_ptr, rows, group = (a.astype(np.int64) for a in (col_ptr, rows, group))
    if col_ptr.shape != (n + 1,) or col_ptr[0] != 0 or np.any(np.diff(col_ptr) < 0):
        raise ValueError(
            f"pattern's col_ptr must be {n + 1} non-decreasing offsets from 0, got {col_ptr}"
        )
    if rows.shape != (int(col_ptr[-1]),) or np.any((rows < 0) | (rows >= n)):
        raise ValueError(
            f"pattern's rows must hold col_ptr[-1] = {int(col_ptr[-1])} row indices in "
            f"[0, {n}), got {rows.size} in [{rows.min(initial=0)}, {rows.max(initial=0)}]"
        )
    if group.shape != (n,) or np.any(group < 0):
        raise ValueError(f"pattern's group must hold {n} non-negative group numbers")
    return col_ptr, rows, group


def fd_jacobian(
    evaluate: Any,
    t: float,
    x: Any,
    u: Any = None,
    theta: Any = None,
    pattern: Any = None,
) -> np.ndarray:
    """Forward-difference Jacobian of a compiled evaluation, from Python, with checked arguments.

    Calls :func:`dense_fd_jacobian`, or :func:`grouped_fd_jacobian` with a
    ``pattern``: the same compiled code the compiled BDF runs.

    Parameters
    ----------
    evaluate : numba dispatcher
        ``evaluate(t, x, u, theta) -> (dx, y)``
        (:data:`~fjctl.integrators.EVALUATION_TYPE`).
    t : float
        Time.
    x : array_like, shape (n,)
        State.
    u : array_like, optional
        Inputs passed to ``evaluate`` (default none).
    theta : array_like, optional
        Parameters passed to ``evaluate`` (default none).
    pattern : tuple of ndarray, optional
        ``(col_ptr, rows, group)`` from :func:`sparsity_pattern`; default
        every entry.

    Returns
    -------
    ndarray, shape (n, n)

    Raises
    ------
    TypeError
        If ``evaluate`` is not a numba-compiled function.
    ValueError
        If ``x`` is not a vector or ``pattern`` is not a pattern for ``n``
        states.

    Examples
    --------
    >>> import numba
    >>> import numpy as np
    >>> @numba.njit
    ... def evaluate(t, x, u, theta):
    ...     return np.array([x[1], -theta[0] * x[0]]), np.zeros(0)
    >>> fd_jacobian(evaluate, 0.0, [1.0, 0.0], theta=[4.0]).round(6)
    array([[ 0.,  1.],
           [-4.,  0.]])
    """
    from numba.core.dispatcher import Dispatcher

    if not isinstance(evaluate, Dispatcher):
        raise TypeError(
            "evaluate must be a numba-compiled function (numba.njit), "
            f"got {type(evaluate).__name__}"
        )
    x = np.asarray(x, dtype=float)
    if x.ndim != 1:
        raise ValueError(f"x must be a state vector (1-D), got shape {x.shape}")
    x = np.ascontiguousarray(x)
    u_arr = _vector(u)
    th = _vector(theta)
    if pattern is None:
        return dense_fd_jacobian(evaluate, float(t), x, u_arr, th)
    col_ptr, rows, group = check_pattern(pattern, x.size)
    return grouped_fd_jacobian(evaluate, float(t), x, u_arr, th, col_ptr, rows, group)


def _vector(v: Any) -> np.ndarray:
    if v is None:
        return np.zeros(0)
    return np.ascontiguousarray(np.asarray(v, dtype=float).reshape(-1))
