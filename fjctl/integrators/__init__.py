"""What bounds an integration: state limits, budgets, and the methods run in C.

The integrators themselves are C (:mod:`fjctl.ccore`: SciPy's RK45 and BDF
step for step, and the per-period Dormand-Prince of a sampled loop);
this package holds what they and SciPy's solvers share on the Python side:

* :class:`IntegrationLimits`: the state bounds and the budgets of
  right-hand-side calls and wall time a simulation runs under;
* :class:`IntegrationStopped`: the exception a limit raises;
* :data:`COMPILED_METHODS`: the :func:`scipy.integrate.solve_ivp` methods
  :func:`fjctl.simulate` runs in C.
"""

from .limits import COMPILED_METHODS, IntegrationLimits, IntegrationStopped

__all__ = ["COMPILED_METHODS", "IntegrationLimits", "IntegrationStopped"]
