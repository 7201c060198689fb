"""Compiled integrators: SciPy's RK45 and BDF with their step loops in numba.

A fused closed loop (:mod:`fjctl.fused`) evaluates its right-hand side in
compiled code, but :func:`scipy.integrate.solve_ivp` runs Python around
every call (the call itself, python-control's input interpolation, the
solver's array bookkeeping) and BDF more Python around every step; on a
stiff loop that overhead would be most of the wall time.

This package ports the step loops of :class:`scipy.integrate.RK45`
(Dormand-Prince 5(4), quartic dense output, Hairer's initial step) and
:class:`scipy.integrate.BDF` (variable order 1-5 with NDF coefficients,
quasi-constant step size, simplified Newton iterations with a reused
Jacobian) to numba, statement for statement, and wraps them in
:class:`scipy.integrate.OdeSolver` subclasses.  They are therefore passed
to :func:`scipy.integrate.solve_ivp` -- and through
:func:`control.input_output_response`, which forwards ``solve_ivp_method``
-- like SciPy's own methods.

The compiled loops call the system's compiled evaluation ``evaluate(t, x,
u, TH) -> (dx, y)`` (and, for BDF, optionally an analytic Jacobian
``jacobian(t, x, u, TH)``; by default forward differences grouped by the
Jacobian's sparsity) through a function pointer, ``TH`` being a flat
parameter vector and ``u`` empty: numba compiles each loop once, for any
system, and caches it on disk.  A loop that called the evaluation directly
would be compiled again for every system, and each compilation would
optimise and emit the whole evaluation again.
:meth:`fjctl.fused.FusedSystem.ode_method` binds the loops to a fused
system without inputs, with the parameters in force at the start of the
integration.  The ports differ from SciPy's in arithmetic details only
(LAPACK ``getrf`` through numba's binding, sums in loop order), so step
sequences agree with SciPy's except where a decision is within round-off
of its threshold; ``tests/test_integrators.py`` checks both against SciPy.

Modules:

* :mod:`~fjctl.integrators.solvers`: the solver classes,
  :func:`compiled_method`, :func:`compiled_loop`;
* :mod:`~fjctl.integrators.rk45`, :mod:`~fjctl.integrators.bdf`: the
  compiled step loops and dense outputs;
* :mod:`~fjctl.integrators.stepping`: :func:`step_samples`, the
  compiled loop over the samples of a discrete-time loop;
* :mod:`~fjctl.integrators.jacobian`: the forward-difference Jacobian,
  dense and grouped, and the sparsity patterns;
* :mod:`~fjctl.integrators.linalg`: LU factorisation and solve;
* :mod:`~fjctl.integrators.limits`: :class:`IntegrationLimits`,
  :class:`IntegrationStopped`;
* :mod:`~fjctl.integrators.common`: numba types, status codes, helpers;
* :mod:`~fjctl.integrators.caching`: numba's disk cache, keyed by all of
  the package's sources.
"""

import importlib
from typing import Any

# Submodules load on first use (PEP 562): most of them compile or load
# numba code, which the C core's paths (IntegrationLimits, the method names)
# never need.
_WHERE = {
    "PACKAGE_DIR": "caching", "disk_cache_enabled": "caching", "source_digest": "caching",
    "source_files": "caching",
    "EVALUATION_TYPE": "common", "JACOBIAN_TYPE": "common",
    "FD_STEP_SCALE": "jacobian", "dense_fd_jacobian": "jacobian", "dense_pattern": "jacobian",
    "fd_jacobian": "jacobian", "grouped_fd_jacobian": "jacobian",
    "sparsity_pattern": "jacobian",
    "COMPILED_METHODS": "limits", "IntegrationLimits": "limits",
    "IntegrationStopped": "limits",
    "PAUSE_EVALUATIONS": "solvers", "CompiledBDF": "solvers", "CompiledRK45": "solvers",
    "compiled_loop": "solvers", "compiled_method": "solvers",
    "step_samples": "stepping", "stepping_loop": "stepping",
}


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_WHERE])


__all__ = [
    "COMPILED_METHODS",
    "CompiledBDF",
    "CompiledRK45",
    "EVALUATION_TYPE",
    "FD_STEP_SCALE",
    "IntegrationLimits",
    "IntegrationStopped",
    "JACOBIAN_TYPE",
    "PACKAGE_DIR",
    "PAUSE_EVALUATIONS",
    "compiled_loop",
    "compiled_method",
    "dense_fd_jacobian",
    "dense_pattern",
    "disk_cache_enabled",
    "fd_jacobian",
    "grouped_fd_jacobian",
    "source_digest",
    "source_files",
    "sparsity_pattern",
    "step_samples",
    "stepping_loop",
]
