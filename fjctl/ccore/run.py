"""Run a compiled diagram's whole integration in C.

:func:`integrate` calls the C ports of SciPy's RK45 and BDF
(:mod:`fjctl.ccore.integrate`, in a library compiled once per machine:
:func:`integrator_library`) on a :class:`fjctl.ccore.diagram.CDiagram`'s
right-hand side, and returns the states at the requested times with the
solver's statistics and its stop reason; :func:`outputs` evaluates the
diagram's outputs at those states, also in C.  BDF takes its Jacobian by
grouped forward differences over the sparsity pattern that
:func:`jacobian_pattern` finds numerically.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from .build import Library, build_library
from .diagram import CDiagram
from .integrate import CDEF, STATUS, integrator_source

__all__ = ["Integration", "integrate", "integrator_library", "jacobian_pattern", "outputs",
           "sparsity_pattern"]

#: The C integrators by SciPy method name (their code in ``fjctl_integrate``'s switch).
METHODS = ("RK45", "BDF")


def integrator_library() -> Library:
    """The C integrators, compiled once per machine (and compiler) and cached.

    Returns
    -------
    Library
        ``fj_rk45_solve``, ``fj_bdf_solve`` and their work sizes
        (:data:`fjctl.ccore.integrate.CDEF`).
    """
    return build_library(integrator_source(), CDEF, name="integrators")


@dataclass(frozen=True)
class Integration:
    """What one C integration returned.

    Attributes
    ----------
    status : str
        ``"success"``, ``"step_too_small"``, ``"out_of_bounds"``,
        ``"non_finite"``, ``"budget"``, ``"wall_time"`` or ``"bad_input"``.
    x : ndarray, shape (nstates, n_eval)
        States at the first ``n_eval`` requested times.
    n_eval : int
        Requested times reached.
    t, t_last : float
        Time reached (that of an offending state) and of the last accepted
        state inside its bounds.
    index : int
        The offending state (-1 for none).
    value, last_value : float
        Its value at ``t`` and at ``t_last``.
    stats : dict of str to int
        ``n_steps``, ``n_rejected``, ``n_rhs``, ``n_jac_rhs``, ``n_jac``,
        ``n_lu``.
    x_stop : ndarray, shape (nstates,)
        The last accepted state (at ``t`` after a budget or a step-size
        failure).
    """

    status: str
    x_stop: np.ndarray
    x: np.ndarray
    n_eval: int
    t: float
    t_last: float
    index: int
    value: float
    last_value: float
    stats: dict[str, int]


def _ptr(ffi: Any, kind: str, array: np.ndarray) -> Any:
    return ffi.cast(kind, array.ctypes.data)


def integrate(
    compiled: CDiagram,
    t_eval: np.ndarray,
    x0: np.ndarray,
    theta: np.ndarray,
    *,
    method: str = "RK45",
    rtol: float = 1e-6,
    atol: np.ndarray,
    max_step: float = np.inf,
    bound: np.ndarray | None = None,
    max_rhs: int = 0,
    pattern: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    max_wall_time: float | None = None,
) -> Integration:
    """Integrate a compiled diagram from ``t_eval[0]`` to ``t_eval[-1]`` in C.

    Parameters
    ----------
    compiled : CDiagram
    t_eval : ndarray, shape (n_eval,)
        Increasing output times; the first is the initial time.
    x0 : ndarray, shape (nstates,)
    theta : ndarray
        :meth:`CDiagram.pack` of the parameters.
    method : {"RK45", "BDF"}
    rtol : float
    atol : ndarray, shape (nstates,)
    max_step : float
    bound : ndarray, shape (nstates,), optional
        ``|x_i| <= bound_i`` for every accepted state (``inf``: none).
    max_rhs : int
        Budget of right-hand-side calls (0: none).
    pattern : tuple of ndarray, optional
        BDF's Jacobian pattern, from :func:`jacobian_pattern` (default dense).
    max_wall_time : float, optional
        Wall-time budget (s), checked about every 4096 right-hand-side calls
        (``FJ_POLL_EVERY``) by a call back into Python; when it is spent the
        status is ``"wall_time"``.

    Returns
    -------
    Integration
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS} for the C integrators, got {method!r}")
    integrators = integrator_library()
    ffi, lib = integrators.ffi, integrators.lib
    diagram = compiled.library
    n = compiled.nstates
    t_eval = np.ascontiguousarray(t_eval, dtype=float)
    x0 = np.ascontiguousarray(x0, dtype=float)
    atol = np.ascontiguousarray(np.broadcast_to(atol, (n,)), dtype=float)
    bounds = np.ascontiguousarray(np.full(n, np.inf) if bound is None else bound, dtype=float)
    context = np.zeros(-(-int(diagram.lib.fjctl_loop_size()) // 8))
    diagram.lib.fjctl_loop_init(diagram.ffi.cast("void *", context.ctypes.data),
                                _ptr(diagram.ffi, "double *", np.ascontiguousarray(theta)))
    address = int(diagram.ffi.cast("uintptr_t", diagram.ffi.addressof(diagram.lib,
                                                                        "fjctl_loop_rhs")))
    rhs = ffi.cast("fj_rhs_fn", address)
    x_eval = np.zeros((t_eval.size, n))
    opt = ffi.new("fj_ivp_options *")
    opt.rtol, opt.max_step, opt.max_rhs = float(rtol), float(max_step), int(max_rhs)
    opt.atol = _ptr(ffi, "double *", atol)
    opt.bound = _ptr(ffi, "double *", bounds)
    keep: list[Any] = []
    if max_wall_time is not None:
        deadline = time.perf_counter() + float(max_wall_time)

        def spent(_: Any) -> int:
            return int(time.perf_counter() > deadline)

        poll = ffi.callback("int(void *)", spent)
        keep.append(poll)
        opt.poll = poll
    if method == "BDF" and pattern is not None:
        arrays = [np.ascontiguousarray(a, dtype=np.intc) for a in pattern]
        keep += arrays
        opt.col_ptr, opt.rows, opt.group = (_ptr(ffi, "int *", a) for a in arrays)
    size = lib.fj_rk45_work_size(n) if method == "RK45" else lib.fj_bdf_work_size(n)
    work = np.zeros(int(size))
    stats = ffi.new("fj_ivp_stats *")
    solve = lib.fj_rk45_solve if method == "RK45" else lib.fj_bdf_solve
    code = solve(rhs, ffi.cast("void *", context.ctypes.data), n, float(t_eval[0]),
                 _ptr(ffi, "double *", x0), float(t_eval[-1]), int(t_eval.size),
                 _ptr(ffi, "double *", t_eval), _ptr(ffi, "double *", x_eval), opt,
                 _ptr(ffi, "double *", work), stats)
    del keep
    compiled.raise_pending()
    count = int(stats.n_eval)
    status = STATUS.get(int(code), f"code {int(code)}")
    if status == "budget" and stats.interrupted:
        status = "wall_time"
    return Integration(
        status=status,
        x_stop=work[:n].copy(),
        x=x_eval[:count].T.copy(),
        n_eval=count,
        t=float(stats.t),
        t_last=float(stats.t_last),
        index=int(stats.index),
        value=float(stats.value),
        last_value=float(stats.last_value),
        stats={k: int(getattr(stats, k)) for k in
               ("n_steps", "n_rejected", "n_rhs", "n_jac_rhs", "n_jac", "n_lu")},
    )


def outputs(compiled: CDiagram, t_eval: np.ndarray, x: np.ndarray, theta: np.ndarray
            ) -> np.ndarray:
    """The diagram's outputs at the states ``x`` (shape ``(nstates, N)``), in C.

    Parameters
    ----------
    compiled : CDiagram
    t_eval : ndarray, shape (N,)
    x : ndarray, shape (nstates, N)
    theta : ndarray

    Returns
    -------
    ndarray, shape (noutputs, N)
    """
    ffi, lib = compiled.library.ffi, compiled.library.lib
    t_eval = np.ascontiguousarray(t_eval, dtype=float)
    states = np.ascontiguousarray(x.T)
    y = np.zeros((t_eval.size, max(compiled.noutputs, 1)))
    lib.fjctl_outputs(int(t_eval.size), _ptr(ffi, "double *", t_eval),
                      _ptr(ffi, "double *", states),
                      _ptr(ffi, "double *", np.ascontiguousarray(theta)),
                      _ptr(ffi, "double *", y))
    compiled.raise_pending()
    return y[:, : compiled.noutputs].T.copy()


def sparsity_pattern(nonzero: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Compressed-column pattern and greedy column groups of a boolean Jacobian pattern.

    Columns are grouped greedily, the columns with most non-zeros first (the
    largest-first ordering of Coleman and More, 1983; ties in column order):
    a column joins the first group none of whose columns shares a row with
    it (Curtis, Powell and Reid, 1974), so one evaluation perturbs them all.

    Parameters
    ----------
    nonzero : ndarray of bool, shape (n, n)

    Returns
    -------
    col_ptr, rows, group : ndarray of int
    """
    nonzero = np.asarray(nonzero, dtype=bool)
    if nonzero.ndim != 2 or nonzero.shape[0] != nonzero.shape[1]:
        raise ValueError(f"nonzero must be a square boolean matrix, got shape {nonzero.shape}")
    n = nonzero.shape[0]
    counts = nonzero.sum(axis=0)
    col_ptr = np.concatenate(([0], np.cumsum(counts))).astype(np.intc)
    rows = np.concatenate([np.flatnonzero(nonzero[:, j]) for j in range(n)]
                          or [np.zeros(0, dtype=np.intc)]).astype(np.intc)
    group = np.empty(n, dtype=np.intc)
    taken: list[np.ndarray] = []
    for j in np.argsort(-counts, kind="stable"):
        for g, covered in enumerate(taken):
            if not np.any(covered & nonzero[:, j]):
                covered |= nonzero[:, j]
                group[j] = g
                break
        else:
            group[j] = len(taken)
            taken.append(nonzero[:, j].copy())
    return col_ptr, rows, group


def _fd_jacobian(compiled: CDiagram, t: float, x: np.ndarray, theta: np.ndarray) -> np.ndarray:
    f0, _ = compiled.evaluate(t, x, (), theta)
    jac = np.empty((x.size, x.size))
    for j in range(x.size):
        probe = x.copy()
        h = np.sqrt(np.finfo(float).eps) * max(abs(x[j]), 1.0)
        probe[j] = x[j] + h
        jac[:, j] = (compiled.evaluate(t, probe, (), theta)[0] - f0) / (probe[j] - x[j])
    return jac


def jacobian_pattern(compiled: CDiagram, t: float, x: Any, theta: np.ndarray,
                     samples: int = 2, seed: int = 0
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sparsity pattern and column groups of the Jacobian, found numerically.

    Entry ``(i, j)`` is in the pattern when derivative ``i`` turns NaN with
    state ``j`` set to NaN (NaN propagates through every arithmetic
    dependence, even one whose value underflows, as the fast RBF network's
    Gaussians do far from their centres), or when it is non-zero in a
    forward-difference Jacobian at ``x`` or at ``samples`` seeded random
    perturbations of it (10 % relative, plus 1e-3 of ``max(|x|, 1)``: this
    catches dependences through branches, which NaN does not follow).  BDF
    uses the Jacobian only in its Newton iteration matrix, so an entry missed
    here could slow the iterations but not change the accuracy, which the
    error estimate controls.

    Parameters
    ----------
    compiled : CDiagram
    t : float
    x : array_like, shape (nstates,)
    theta : ndarray
    samples : int
    seed : int

    Returns
    -------
    col_ptr, rows, group : ndarray of int
        See :func:`sparsity_pattern`.
    """
    x = np.ascontiguousarray(x, dtype=float)
    rng = np.random.default_rng(seed)
    with np.errstate(all="ignore"):
        nonzero = _fd_jacobian(compiled, t, x, theta) != 0
        unknown = ~np.isfinite(compiled.evaluate(t, x, (), theta)[0])
        for j in range(x.size):
            probe = x.copy()
            probe[j] = np.nan
            nonzero[:, j] |= ~np.isfinite(compiled.evaluate(t, probe, (), theta)[0]) | unknown
        for _ in range(samples):
            size = np.maximum(np.abs(x), 1.0)
            noise = rng.standard_normal((2, x.size))
            nonzero |= _fd_jacobian(compiled, t, x * (1 + 0.1 * noise[0])
                                    + 1e-3 * size * noise[1], theta) != 0
    return sparsity_pattern(nonzero)
