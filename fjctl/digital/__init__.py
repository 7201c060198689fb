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
"""
