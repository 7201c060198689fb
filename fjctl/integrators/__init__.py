"""Compiled integrators: SciPy's RK45 and BDF with their step loops in numba.

See :mod:`fjctl.integrators.solvers`.
"""

from .solvers import (
    COMPILED_METHODS,
    EVALUATION_TYPE,
    JACOBIAN_TYPE,
    CompiledBDF,
    CompiledRK45,
    IntegrationLimits,
    IntegrationStopped,
    compiled_loop,
    compiled_method,
    dense_pattern,
    grouped_fd_jacobian,
    sparsity_pattern,
)

__all__ = [
    "COMPILED_METHODS",
    "CompiledBDF",
    "CompiledRK45",
    "EVALUATION_TYPE",
    "IntegrationLimits",
    "IntegrationStopped",
    "JACOBIAN_TYPE",
    "compiled_loop",
    "compiled_method",
    "dense_pattern",
    "grouped_fd_jacobian",
    "sparsity_pattern",
]
