"""Sampled-data (digital) implementation: discrete-time fjctl blocks.

Every real flexible-joint robot runs its controller and estimator on a
computer, once per sampling period ``Ts``.  The blocks of this package are
discrete-time :class:`control.NonlinearIOSystem` s with ``dt = Ts``, in
python-control's convention: ``updfcn(t, x, u, params)`` returns the state
at the next sample.  They are built by the ordinary factories with
``dt=Ts``: :func:`fjctl.plant.plant` (the continuous plant sampled with a
zero-order hold), :func:`fjctl.smc.smc_controller` and the baselines (the
control laws evaluated once per period), :func:`fjctl.ekf.ekf` (predict over
one period, update with the sample), and :func:`fjctl.closed_loop` wires
them into one loop of one timebase.

Modules: :mod:`~fjctl.digital.zoh` (the integrator over one period),
:mod:`~fjctl.digital.plant` (the ZOH-sampled plant),
:mod:`~fjctl.digital.controllers` (the discrete control laws),
:mod:`~fjctl.digital.ekf` and :mod:`~fjctl.digital.expm` (the discrete
EKFs; the package's ``expm`` is that module, its function
:func:`fjctl.digital.expm.expm`), :mod:`~fjctl.digital.stability` (the
largest stable sampling period).
"""

from .controllers import describe, discrete_controller
from .ekf import continuous_covariances, discrete_covariances, discrete_ekf
from .plant import diagnose_period, intersample_labels, intersample_series, sampled_plant
from .stability import (
    SamplingLimit,
    SamplingPeriodWarning,
    check_sampling_period,
    equilibrium,
    sampled_loop_matrix,
    sampling_limit,
    spectral_radius,
)
from .zoh import failure_reason, period_integrator, period_samples, period_solver

__all__ = [
    "SamplingLimit",
    "SamplingPeriodWarning",
    "check_sampling_period",
    "continuous_covariances",
    "describe",
    "diagnose_period",
    "discrete_controller",
    "discrete_covariances",
    "discrete_ekf",
    "equilibrium",
    "failure_reason",
    "intersample_labels",
    "intersample_series",
    "period_integrator",
    "period_samples",
    "period_solver",
    "sampled_loop_matrix",
    "sampled_plant",
    "sampling_limit",
    "spectral_radius",
]
