"""The C integrators: their sources, their cffi declarations, and a caller for tests.

``fjctl/ccore/runtime/`` holds C99 ports of SciPy's RK45 and BDF
(``rk45.c``, ``bdf.c``) and what they share (``fj_ivp.h``).  A generated
diagram translation unit pastes :func:`integrator_source` (the header once,
then each integrator, its ``#include`` of the header removed) above its own
code and calls ``fj_rk45_solve`` or ``fj_bdf_solve`` with its right-hand
side; :data:`CDEF` declares the public functions for cffi's ABI mode.

:func:`solve` calls a loaded library's integrator from Python with numpy
arrays and returns a :class:`CSolution`: what the tests use to compare the C
integrators with :func:`scipy.integrate.solve_ivp`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

__all__ = [
    "CDEF",
    "METHODS",
    "STATUS",
    "CSolution",
    "integrator_source",
    "runtime_text",
    "solve",
]

#: Integrators in the runtime, by SciPy method name: the C file of each.
METHODS = {"RK45": "rk45.c", "BDF": "bdf.c"}

#: The shared header every integrator includes.
HEADER = "fj_ivp.h"

#: Status codes of ``fj_*_solve``, by value (``FJ_IVP_*`` in ``fj_ivp.h``).
STATUS = {
    0: "success",
    1: "step_too_small",
    2: "out_of_bounds",
    3: "non_finite",
    4: "budget",
    5: "bad_input",
}

#: cffi declarations of the public C interface (``fj_ivp.h``, ``rk45.c``, ``bdf.c``).
CDEF = """
#define FJ_IVP_SUCCESS 0
#define FJ_IVP_STEP_TOO_SMALL 1
#define FJ_IVP_OUT_OF_BOUNDS 2
#define FJ_IVP_NON_FINITE 3
#define FJ_IVP_BUDGET 4
#define FJ_IVP_BAD_INPUT 5

typedef void (*fj_rhs_fn)(void *ctx, double t, const double *x, double *dx);
typedef void (*fj_jac_fn)(void *ctx, double t, const double *x, double *jac);
typedef int (*fj_poll_fn)(void *poll_ctx);

typedef struct fj_ivp_options {
    double rtol;
    const double *atol;
    double max_step;
    const double *bound;
    long long max_rhs;
    fj_jac_fn jac;
    const int *col_ptr;
    const int *rows;
    const int *group;
    double *step_times;
    long long step_capacity;
    fj_poll_fn poll;
    void *poll_ctx;
} fj_ivp_options;

typedef struct fj_ivp_stats {
    double t;
    double t_last;
    double h;
    long long n_steps;
    long long n_rejected;
    long long n_rhs;
    long long n_jac_rhs;
    long long n_jac;
    long long n_lu;
    int n_eval;
    int index;
    double value;
    double last_value;
    int interrupted;
    long long next_poll;
} fj_ivp_stats;

size_t fj_rk45_work_size(int n);
int fj_rk45_solve(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0,
                  double t_end, int n_eval, const double *t_eval, double *y_eval,
                  const fj_ivp_options *opt, double *work, fj_ivp_stats *stats);

size_t fj_bdf_work_size(int n);
int fj_bdf_solve(fj_rhs_fn rhs, void *ctx, int n, double t0, const double *y0,
                 double t_end, int n_eval, const double *t_eval, double *y_eval,
                 const fj_ivp_options *opt, double *work, fj_ivp_stats *stats);

size_t fj_fd_jacobian_work_size(int n);
int fj_fd_jacobian(fj_rhs_fn rhs, void *ctx, int n, double t, const double *x,
                   const int *col_ptr, const int *rows, const int *group,
                   double *jac, double *work);
"""

#: The one line by which an integrator includes the shared header.
_INCLUDE = re.compile(r'^#include "fj_ivp\.h"[ \t]*\n', re.MULTILINE)

_STAT_FIELDS = ("n_steps", "n_rejected", "n_rhs", "n_jac_rhs", "n_jac", "n_lu")


def runtime_text(name: str) -> str:
    """Text of one file of ``fjctl/ccore/runtime/`` (installed as package data).

    Parameters
    ----------
    name : str
        File name: ``"fj_ivp.h"``, ``"rk45.c"`` or ``"bdf.c"``.

    Returns
    -------
    str
    """
    return (resources.files("fjctl.ccore") / "runtime" / name).read_text(encoding="utf-8")


def integrator_source(*methods: str) -> str:
    """C source of the integrators ``methods``, ready to paste into one translation unit.

    Parameters
    ----------
    *methods : str
        Keys of :data:`METHODS` (``"RK45"``, ``"BDF"``); default both.

    Returns
    -------
    str
        ``fj_ivp.h``, then each integrator's file without its ``#include
        "fj_ivp.h"`` line.

    Raises
    ------
    ValueError
        If a method has no C integrator.
    """
    chosen = methods or tuple(METHODS)
    unknown = [m for m in chosen if m not in METHODS]
    if unknown:
        raise ValueError(f"no C integrator for {unknown}; known: {sorted(METHODS)}")
    parts = [runtime_text(HEADER)]
    for method in dict.fromkeys(chosen):
        text = runtime_text(METHODS[method])
        stripped, count = _INCLUDE.subn("", text, count=1)
        if count != 1:  # pragma: no cover - guards an edit of the runtime
            raise RuntimeError(f"{METHODS[method]} does not include {HEADER} on its own line")
        parts.append(stripped)
    return "\n".join(parts)


@dataclass(frozen=True)
class CSolution:
    """Result of :func:`solve`.

    Attributes
    ----------
    status : str
        A value of :data:`STATUS` (``"success"``, ``"out_of_bounds"``, ...).
    code : int
        The C status code.
    t : float
        ``stats.t``: ``t_end``, the time of an offending state, or of the
        last accepted step.
    t_last : float
        Time of the last accepted state inside its bounds.
    h : float
        The step size proposed for the next step.
    y : ndarray, shape (n, n_eval)
        States at ``t_eval``, as :func:`scipy.integrate.solve_ivp` lays them
        out; only the first ``n_eval`` columns are written.
    n_eval : int
        Points written.
    index : int
        Index of the offending state, or -1.
    value, last_value : float
        Its value at ``t`` and at ``t_last``.
    stats : dict of str to int
        ``n_steps``, ``n_rejected``, ``n_rhs``, ``n_jac_rhs``, ``n_jac`` and
        ``n_lu``.
    step_times : ndarray
        End times of the first accepted steps (up to ``record_steps`` of
        them).
    """

    status: str
    code: int
    t: float
    t_last: float
    h: float
    y: np.ndarray
    n_eval: int
    index: int
    value: float
    last_value: float
    stats: dict[str, int]
    step_times: np.ndarray


def solve(
    library: Any,
    method: str,
    rhs: Any,
    t_span: tuple[float, float],
    y0: Any,
    t_eval: Any,
    *,
    ctx: Any = None,
    rtol: float = 1e-3,
    atol: Any = 1e-6,
    max_step: float = np.inf,
    bound: Any = None,
    max_rhs: int = 0,
    jac: Any = None,
    pattern: tuple[Any, Any, Any] | None = None,
    record_steps: int = 0,
) -> CSolution:
    """Run ``fj_rk45_solve`` or ``fj_bdf_solve`` of a loaded library on numpy arrays.

    Parameters
    ----------
    library : fjctl.ccore.Library
        A library built with :data:`CDEF` among its declarations.
    method : {"RK45", "BDF"}
    rhs : cdata
        Pointer to a C function ``void (void *ctx, double t, const double *x,
        double *dx)`` (``library.lib.<name>``).
    t_span : (float, float)
        ``(t0, t_end)``.
    y0 : array_like, shape (n,)
    t_eval : array_like
        Non-decreasing output times inside ``t_span``.
    ctx : cdata, optional
        Passed to ``rhs`` (and ``jac``); default ``NULL``.
    rtol : float
    atol : float or array_like
        Scalar or one per state.
    max_step : float
    bound : array_like, optional
        ``|y_i| <= bound_i`` (``inf``: none); default no bounds.
    max_rhs : int
        Budget of right-hand-side calls; 0 for none.
    jac : cdata, optional
        BDF: pointer to ``void (void *ctx, double t, const double *x,
        double *jac)`` (row-major); default forward differences.
    pattern : tuple of array_like, optional
        BDF forward differences: ``(col_ptr, rows, group)`` as
        :func:`fjctl.integrators.sparsity_pattern` returns them.
    record_steps : int
        Record the end times of up to this many accepted steps.

    Returns
    -------
    CSolution

    Raises
    ------
    ValueError
        If ``method`` is unknown.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {sorted(METHODS)}, got {method!r}")
    ffi, lib = library.ffi, library.lib
    y0_arr = np.ascontiguousarray(y0, dtype=float).reshape(-1)
    n = y0_arr.size
    te = np.ascontiguousarray(t_eval, dtype=float).reshape(-1)
    y_out = np.full((te.size, max(n, 1)), np.nan)
    atol_arr = np.array(np.broadcast_to(np.asarray(atol, float), (n,)))
    keep: list[Any] = []  # buffers that must outlive the call

    def ptr(ctype: str, arr: np.ndarray) -> Any:
        keep.append(arr)
        return ffi.cast(ctype, ffi.from_buffer(arr)) if arr.size else ffi.NULL

    opt = ffi.new("fj_ivp_options *")
    opt.rtol = float(rtol)
    opt.atol = ptr("const double *", atol_arr)
    opt.max_step = float(max_step)
    if bound is not None:
        opt.bound = ptr("const double *", np.ascontiguousarray(bound, dtype=float).reshape(-1))
    opt.max_rhs = int(max_rhs)
    if jac is not None:
        opt.jac = jac
    if pattern is not None:
        col_ptr, rows, group = (np.ascontiguousarray(a, dtype=np.int32) for a in pattern)
        opt.col_ptr = ptr("const int *", col_ptr)
        opt.rows = ptr("const int *", rows)
        opt.group = ptr("const int *", group)
    step_times = np.full(max(int(record_steps), 1), np.nan)
    if record_steps > 0:
        opt.step_times = ptr("double *", step_times)
        opt.step_capacity = int(record_steps)
    size = lib.fj_rk45_work_size(n) if method == "RK45" else lib.fj_bdf_work_size(n)
    work = np.zeros(max(int(size), 1))
    stats = ffi.new("fj_ivp_stats *")
    solver = lib.fj_rk45_solve if method == "RK45" else lib.fj_bdf_solve
    code = solver(
        rhs, ffi.NULL if ctx is None else ctx, n, float(t_span[0]), ptr("const double *", y0_arr),
        float(t_span[1]), te.size, ptr("const double *", te), ptr("double *", y_out), opt,
        ptr("double *", work), stats,
    )
    return CSolution(
        status=STATUS.get(int(code), f"unknown ({code})"),
        code=int(code),
        t=float(stats.t),
        t_last=float(stats.t_last),
        h=float(stats.h),
        y=y_out[:, :n].T.copy(),
        n_eval=int(stats.n_eval),
        index=int(stats.index),
        value=float(stats.value),
        last_value=float(stats.last_value),
        stats={name: int(getattr(stats, name)) for name in _STAT_FIELDS},
        step_times=step_times[: min(int(stats.n_steps), max(int(record_steps), 0))].copy(),
    )
