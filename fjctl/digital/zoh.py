"""One sampling period of a continuous model with its input held (zero-order hold).

A sampled-data block's update maps the state at a sample ``t`` to the
state at the next sample ``t + Ts``: it integrates a continuous kernel
``rhs(t, x, u, theta)`` (``dx/dt``) over ``[t, t + Ts]`` with ``u`` held
constant.  This module supplies that integration as plain array functions:
the interpreted twin of the C runtime's period integrator
(``fjctl/ccore/runtime/zoh.c``), which the sampled blocks' C calls and the
tests compare with this one.

Factories
---------
:func:`period_integrator`
    ``step(t, x, u, theta, Ts, rtol, atol) -> x(t + Ts)``.
:func:`period_samples`
    ``samples(t, x, u, theta, Ts, rtol, atol, m) -> X``, shape ``(m, nx)``:
    the state at ``t + j Ts / m``, ``j = 1..m`` (the last row is
    ``x(t + Ts)``).
:func:`period_solver`
    ``solve(t, x, u, theta, Ts, rtol, atol, m) -> (X, status, steps)``:
    the same with the outcome (:data:`OK` or the reason of a failure, see
    :func:`failure_reason`) and the number of attempted steps.

Each takes an optional ``forcing(t, theta)``: a continuous-time function
whose value is added to ``u[forcing_offset:]`` at every time the
integrator evaluates ``rhs``, so a disturbance acts as a function of time
inside the period while the rest of ``u`` is held; and an optional
``breakpoints(theta)``, the instants where ``forcing`` jumps.

Failure
-------
A failed period never returns a plausible number: ``step`` and
``samples`` return an all-NaN state (every row of ``X`` NaN) when the state
becomes non-finite, when the cap of ``max_steps`` attempted steps is hit,
when the step size falls below ten units in the last place of ``t`` (a
singularity, or an input the tolerance cannot follow), or for arguments
that are not ``Ts > 0``, ``rtol > 0``, ``atol > 0``, ``m >= 1``.
:func:`period_solver` returns the reason as an integer status;
:func:`failure_reason` turns it into text.  A discrete simulation stops on
the NaN state (non-finite state) and names the block; calling the block's
solver with the same arguments tells why.

Notes
-----
The method is the embedded Runge-Kutta pair of Dormand and Prince [1]_,
``RK5(4)7M``: seven stages, the fifth-order solution is propagated (local
extrapolation) and the embedded fourth-order one estimates the local
error; the last stage is the first of the next step (FSAL), so an
accepted step costs six evaluations of ``rhs``.  It is the pair of
MATLAB's ``ode45`` and SciPy's ``RK45``: well tested, efficient at the
moderate to tight tolerances a sampled plant needs, and with the same
coefficients, error norm and step control as SciPy's ``RK45`` this port can
be checked against it step by step.  A higher-order pair (DOP853) would
take fewer steps at very tight tolerances but costs twelve evaluations a
step; over one short sampling period, where the period itself often
bounds the step, the cheaper step wins.

Error control, as in SciPy's ``RK45`` (Hairer, Norsett and Wanner [2]_,
II.4): the error estimate ``err = h sum_i E_i k_i`` is measured in the
root-mean-square norm

``||err|| = sqrt(mean_i (err_i / (atol + rtol max(|y_i|, |y_new,i|)))^2)``

and a step is accepted when ``||err|| < 1``.  The next step is ``h *
min(10, 0.9 ||err||^(-1/5))`` after an accepted step (no growth right
after a rejection) and ``h * max(0.2, 0.9 ||err||^(-1/5))`` after a
rejected one.  The first step is the estimate of [2]_ (II.4, the
algorithm of SciPy's ``select_initial_step``).  Steps end exactly on the
intersample instants and on ``t + Ts``: a step that would pass an instant is
clipped to it, and one that would leave less than one percent of itself
before the instant is stretched to it (no sliver step).

Discontinuities of ``forcing`` (a pulse edge) are declared by
``breakpoints(theta)``: steps end on every breakpoint inside the period,
the stages of a step that ends on one are evaluated at the left limit
(the largest float below the edge), and the next step starts from the
right limit (one extra evaluation instead of FSAL).  Each step then
integrates a smooth piece, at the method's full accuracy.  An undeclared
jump is left to the error control, which shrinks the steps around it; the
embedded estimate can be fooled by a jump between its stages, so the
error there may exceed the tolerance by an order of magnitude or more.

References
----------
.. [1] J. R. Dormand and P. J. Prince, "A family of embedded Runge-Kutta
   formulae", Journal of Computational and Applied Mathematics 6(1),
   19-26, 1980.
.. [2] E. Hairer, S. P. Norsett and G. Wanner, *Solving Ordinary
   Differential Equations I: Nonstiff Problems*, 2nd ed., Springer, 1993.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

__all__ = [
    "BAD_ARGUMENT",
    "DEFAULT_MAX_STEPS",
    "MAX_STEPS",
    "NONFINITE",
    "OK",
    "STEP_UNDERFLOW",
    "failure_reason",
    "period_integrator",
    "period_samples",
    "period_solver",
]

#: Status of :func:`period_solver`: the period was integrated.
OK = 0
#: The state (or its derivative) became non-finite and no smaller step helped.
NONFINITE = 1
#: The cap of attempted steps (``max_steps``) was hit.
MAX_STEPS = 2
#: The step size fell below ten units in the last place of ``t``.
STEP_UNDERFLOW = 3
#: ``Ts``, ``rtol`` or ``atol`` not positive, or ``m < 1``.
BAD_ARGUMENT = 4

_REASONS = {
    OK: "the period was integrated",
    NONFINITE: "the state or its derivative became non-finite (the model blows up "
               "within the period)",
    MAX_STEPS: "the cap on the number of steps per period (max_steps) was hit (a stiff "
               "model, or a tolerance too tight for the period)",
    STEP_UNDERFLOW: "the step size fell below ten units in the last place of t (a "
                    "singularity, or a tolerance the model cannot meet)",
    BAD_ARGUMENT: "Ts, rtol and atol must be positive and m at least 1",
}

#: Default cap on the attempted steps (accepted and rejected) of one period.
DEFAULT_MAX_STEPS = 100_000

# Dormand-Prince RK5(4)7M (Dormand and Prince 1980, Table 2; the
# coefficients of SciPy's RK45).
_C2, _C3, _C4, _C5 = 1.0 / 5.0, 3.0 / 10.0, 4.0 / 5.0, 8.0 / 9.0
_A21 = 1.0 / 5.0
_A31, _A32 = 3.0 / 40.0, 9.0 / 40.0
_A41, _A42, _A43 = 44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0
_A51, _A52, _A53, _A54 = 19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0
_A61, _A62, _A63, _A64, _A65 = (9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0,
                                49.0 / 176.0, -5103.0 / 18656.0)
# Fifth-order weights (the seventh stage has weight 0: FSAL).
_B1, _B3, _B4, _B5, _B6 = 35.0 / 384.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0
# Fifth minus fourth order: the local error estimate's weights.
_E1, _E3, _E4, _E5, _E6, _E7 = (-71.0 / 57600.0, 71.0 / 16695.0, -71.0 / 1920.0,
                                17253.0 / 339200.0, -22.0 / 525.0, 1.0 / 40.0)

# Step-size control (SciPy's RK45): safety factor, bounds on the change of
# one step, and the exponent -1/(q + 1) of the embedded order q = 4.
_SAFETY = 0.9
_MIN_FACTOR = 0.2
_MAX_FACTOR = 10.0
_EXPONENT = -1.0 / 5.0
_EPS = 2.220446049250313e-16
def _rms_scaled(v: Any, scale: Any) -> float:
    total = 0.0
    for i in range(v.shape[0]):
        r = v[i] / scale[i]
        total += r * r
    return np.sqrt(total / v.shape[0]) if v.shape[0] > 0 else 0.0
def _all_finite(v: Any) -> bool:
    for i in range(v.shape[0]):
        if not np.isfinite(v[i]):
            return False
    return True
def _min_step(t: float, Ts: float) -> float:
    # Ten units in the last place of t (SciPy's bound), and never below
    # 1e-14 Ts at t = 0, where the last place of t says nothing.
    return max(10.0 * _EPS * abs(t), 1e-14 * Ts)


def _evaluator(
    rhs: Callable[..., Any], forcing: Callable[..., Any] | None, offset: int
) -> Callable[..., Any]:
    """``fun(t, y, u, ue, theta)``: ``rhs`` with ``forcing(t)`` added to ``u[offset:]``."""
    if forcing is None:
        def fun(t, y, u, ue, theta):
            return rhs(t, y, u, theta)
    else:
        def fun(t, y, u, ue, theta):
            f = forcing(t, theta)
            # ue is the caller's scratch copy of u: only the forced entries change.
            for i in range(f.shape[0]):
                ue[offset + i] = u[offset + i] + f[i]
            return rhs(t, y, ue, theta)
    return fun


def _check_factory(rhs: Any, forcing: Any, forcing_offset: Any, max_steps: Any) -> None:
    if not callable(rhs):
        raise TypeError(f"rhs must be a callable rhs(t, x, u, theta), got {type(rhs).__name__}")
    if forcing is not None and not callable(forcing):
        raise TypeError(f"forcing must be None or a callable forcing(t, theta), "
                        f"got {type(forcing).__name__}")
    for label, value, low in (("forcing_offset", forcing_offset, 0), ("max_steps", max_steps, 1)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{label} must be an integer >= {low}, got {value!r}")


def period_solver(
    rhs: Callable[..., Any],
    *,
    forcing: Callable[..., Any] | None = None,
    forcing_offset: int = 0,
    breakpoints: Callable[..., Any] | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> Callable[..., Any]:
    """The Dormand-Prince integration of ``rhs`` over one period, with its outcome.

    Parameters
    ----------
    rhs : callable
        ``rhs(t, x, u, theta) -> dx/dt``, a continuous kernel.  It must
        return a new array, not ``x`` or a view of it (the integrator reuses
        its stage buffers), as fjctl's kernels do.
    forcing : callable, optional
        ``forcing(t, theta) -> f``, a continuous-time input added to
        ``u[forcing_offset : forcing_offset + len(f)]`` wherever ``rhs`` is
        evaluated.  None: ``u`` is held as given.
    forcing_offset : int
        First entry of ``u`` that ``forcing`` adds to.
    breakpoints : callable, optional
        ``breakpoints(theta) -> times``, a 1-D array of the instants where
        ``forcing`` jumps (a pulse's edges).  Steps end on those inside the
        period; a step ending on one evaluates its last stages at the left
        limit, the next starts from the right limit, so a jump costs one
        evaluation and no loss of accuracy.  Without it a jump is left to
        the error control, which shrinks the steps around it but whose
        estimate a discontinuity can fool (errors of tens of tolerances).
    max_steps : int
        Cap on the attempted steps (accepted and rejected) of one period; a
        constant of the returned function.

    Returns
    -------
    callable
        ``solve(t, x, u, theta, Ts, rtol, atol, m) -> (X, status, steps)``:
        ``X`` of shape ``(m, len(x))`` holds the state at ``t + j Ts / m``,
        ``j = 1..m`` (exactly ``t + Ts`` for ``j = m``); ``status`` is
        :data:`OK` or the reason of a failure (then ``X`` is all NaN; see
        :func:`failure_reason`); ``steps`` counts the attempted steps.
        ``Ts``, ``rtol`` and ``atol`` are floats, ``m`` an int.

    Raises
    ------
    TypeError
        For a ``rhs`` or ``forcing`` that is not callable.
    ValueError
        For a negative ``forcing_offset`` or ``max_steps < 1``.

    Notes
    -----
    The method, error norm and step control are described in
    :mod:`fjctl.digital.zoh`.

    Examples
    --------
    >>> import numpy as np
    >>> from fjctl.digital.zoh import OK, period_solver
    >>> solve = period_solver(lambda t, x, u, theta: -x + u)
    >>> X, status, steps = solve(0.0, np.array([1.0]), np.array([0.0]), (), 1.0,
    ...                          1e-10, 1e-12, 2)
    >>> status == OK, bool(np.allclose(X[:, 0], np.exp([-0.5, -1.0]), rtol=1e-8))
    (True, True)
    """
    _check_factory(rhs, forcing, forcing_offset, max_steps)
    if breakpoints is not None and not callable(breakpoints):
        raise TypeError(f"breakpoints must be None or a callable breakpoints(theta), "
                        f"got {type(breakpoints).__name__}")
    fun = _evaluator(rhs, forcing, int(forcing_offset))
    cap = int(max_steps)
    if breakpoints is None:
        def breaks(theta):
            return np.empty(0)
    else:
        breaks = breakpoints

    def solve(t, x, u, theta, Ts, rtol, atol, m):
        n = x.shape[0]
        X = np.full((max(m, 1), n), np.nan)
        if not (Ts > 0.0 and rtol > 0.0 and atol > 0.0 and m >= 1):
            return X, BAD_ARGUMENT, 0
        if not _all_finite(x):
            return X, NONFINITE, 0
        t_end = t + Ts
        # The forcing's discontinuities inside (t, t + Ts], in order.
        raw = breaks(theta)
        count = 0
        inside = np.empty(raw.shape[0])
        for i in range(raw.shape[0]):
            if t < raw[i] <= t_end:
                inside[count] = raw[i]
                count += 1
        cuts = np.sort(inside[:count]) if count > 1 else inside[:count]
        ue = u.copy()
        # One work buffer (views of it cost no allocation): the state, the
        # stage state, the candidate, the error and the error scale.
        work = np.empty(5 * n)
        y, ys, yn, err, scale = (work[:n], work[n:2 * n], work[2 * n:3 * n],
                                 work[3 * n:4 * n], work[4 * n:])
        for i in range(n):
            y[i] = x[i]
        tc = t
        cut = 0
        # An edge a sliver after the period's start is an edge at its start:
        # t = k Ts rounds to just short of an edge placed on a sample (an
        # onset of 1.5 s at Ts = 0.15 ms), and a step across the sliver would
        # underflow.  The state does not move across it; the period starts
        # past the edge, from the forcing's right limit.
        while cut < count and cuts[cut] - t <= _min_step(t, Ts):
            tc = cuts[cut]
            cut += 1
        f = fun(tc, y, u, ue, theta)
        if not _all_finite(f):
            return X, NONFINITE, 0
        for i in range(n):
            scale[i] = atol + abs(y[i]) * rtol
        # Initial step (Hairer, Norsett and Wanner II.4; SciPy's select_initial_step).
        d0 = _rms_scaled(y, scale)
        d1 = _rms_scaled(f, scale)
        span = Ts / m
        if cut < count:
            span = min(span, cuts[cut] - tc)
        if d0 < 1e-5 or d1 < 1e-5:
            h0 = 1e-6
        else:
            h0 = 0.01 * d0 / d1
        h0 = min(h0, span)
        for i in range(n):
            ys[i] = y[i] + h0 * f[i]
        f1 = fun(tc + h0, ys, u, ue, theta)
        for i in range(n):
            err[i] = f1[i] - f[i]
        d2 = _rms_scaled(err, scale) / h0 if _all_finite(f1) else np.inf
        if d1 <= 1e-15 and d2 <= 1e-15:
            h1 = max(1e-6, h0 * 1e-3)
        else:
            h1 = (0.01 / max(d1, d2)) ** (1.0 / 5.0)
        h_abs = min(100.0 * h0, h1, span)
        steps = 0
        for j in range(m):
            t_sample = t_end if j == m - 1 else t + Ts * (j + 1) / m
            while tc < t_sample:
                # The next instant a step must end on: a breakpoint or the sample.
                at_break = cut < count and cuts[cut] <= t_sample
                t_bound = cuts[cut] if at_break else t_sample
                rejected = False
                nonfinite = False
                while True:
                    if steps >= cap:
                        return np.full((m, n), np.nan), MAX_STEPS, steps
                    if h_abs < _min_step(tc, Ts):
                        status = NONFINITE if nonfinite else STEP_UNDERFLOW
                        return np.full((m, n), np.nan), status, steps
                    steps += 1
                    t_new = tc + h_abs
                    # Land exactly on the instant; no sliver step before it.
                    if t_new + 0.01 * h_abs >= t_bound:
                        t_new = t_bound
                    h = t_new - tc
                    # A step ending on a discontinuity of the forcing sees its
                    # left limit there (the value just before the edge).
                    t_last = np.nextafter(t_new, -np.inf) if t_new == t_bound and at_break \
                        else t_new
                    # Stage states in one buffer, element by element: array
                    # expressions would allocate temporaries at every stage.
                    k1 = f
                    for i in range(n):
                        ys[i] = y[i] + h * (_A21 * k1[i])
                    k2 = fun(tc + _C2 * h, ys, u, ue, theta)
                    for i in range(n):
                        ys[i] = y[i] + h * (_A31 * k1[i] + _A32 * k2[i])
                    k3 = fun(tc + _C3 * h, ys, u, ue, theta)
                    for i in range(n):
                        ys[i] = y[i] + h * (_A41 * k1[i] + _A42 * k2[i] + _A43 * k3[i])
                    k4 = fun(tc + _C4 * h, ys, u, ue, theta)
                    for i in range(n):
                        ys[i] = y[i] + h * (_A51 * k1[i] + _A52 * k2[i] + _A53 * k3[i]
                                            + _A54 * k4[i])
                    k5 = fun(tc + _C5 * h, ys, u, ue, theta)
                    for i in range(n):
                        ys[i] = y[i] + h * (_A61 * k1[i] + _A62 * k2[i] + _A63 * k3[i]
                                            + _A64 * k4[i] + _A65 * k5[i])
                    k6 = fun(t_last, ys, u, ue, theta)
                    for i in range(n):
                        yn[i] = y[i] + h * (_B1 * k1[i] + _B3 * k3[i] + _B4 * k4[i]
                                            + _B5 * k5[i] + _B6 * k6[i])
                    k7 = fun(t_last, yn, u, ue, theta)
                    for i in range(n):
                        err[i] = h * (_E1 * k1[i] + _E3 * k3[i] + _E4 * k4[i] + _E5 * k5[i]
                                      + _E6 * k6[i] + _E7 * k7[i])
                        scale[i] = atol + max(abs(y[i]), abs(yn[i])) * rtol
                    error_norm = _rms_scaled(err, scale)
                    if not (np.isfinite(error_norm) and _all_finite(yn)):
                        # A step into a blow-up: retry smaller, and report
                        # NONFINITE if no step is small enough.
                        nonfinite = True
                        rejected = True
                        h_abs *= _MIN_FACTOR
                        continue
                    if error_norm < 1.0:
                        if error_norm == 0.0:
                            factor = _MAX_FACTOR
                        else:
                            factor = min(_MAX_FACTOR, _SAFETY * error_norm ** _EXPONENT)
                        if rejected:
                            factor = min(1.0, factor)
                        # A step clipped short to land on an instant says
                        # nothing against the step proposed before it.
                        h_abs = max(h_abs, h * factor) if h < h_abs else h * factor
                        break
                    h_abs *= max(_MIN_FACTOR, _SAFETY * error_norm ** _EXPONENT)
                    rejected = True
                tc = t_new
                for i in range(n):
                    y[i] = yn[i]
                if t_new == t_bound and at_break:
                    # Past the edge: the next step starts from the right limit.
                    while cut < count and cuts[cut] <= tc:
                        cut += 1
                    f = fun(tc, y, u, ue, theta)
                else:
                    f = k7
            for i in range(n):
                X[j, i] = y[i]
        return X, OK, steps
    return solve


def period_samples(
    rhs: Callable[..., Any],
    *,
    forcing: Callable[..., Any] | None = None,
    forcing_offset: int = 0,
    breakpoints: Callable[..., Any] | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> Callable[..., Any]:
    """The states at ``m`` equally spaced instants of one period (NaN on failure).

    Parameters
    ----------
    rhs, forcing, forcing_offset, breakpoints, max_steps
        As for :func:`period_solver`.

    Returns
    -------
    callable
        ``samples(t, x, u, theta, Ts, rtol, atol, m) -> X`` of shape
        ``(m, len(x))``: the state at ``t + j Ts / m``, ``j = 1..m``.  The
        steps end on every instant, so each row is accurate to the
        tolerance (no interpolation).  All NaN if the period fails.

    Raises
    ------
    TypeError, ValueError
        As for :func:`period_solver`.
    """
    solve = period_solver(rhs, forcing=forcing, forcing_offset=forcing_offset,
                          breakpoints=breakpoints, max_steps=max_steps)

    def samples(t, x, u, theta, Ts, rtol, atol, m):
        return solve(t, x, u, theta, Ts, rtol, atol, m)[0]
    return samples


def period_integrator(
    rhs: Callable[..., Any],
    *,
    forcing: Callable[..., Any] | None = None,
    forcing_offset: int = 0,
    breakpoints: Callable[..., Any] | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> Callable[..., Any]:
    """The zero-order-hold step: the state one period later (NaN on failure).

    Parameters
    ----------
    rhs, forcing, forcing_offset, breakpoints, max_steps
        As for :func:`period_solver`.

    Returns
    -------
    callable
        ``step(t, x, u, theta, Ts, rtol, atol) -> x(t + Ts)``, the solution
        of ``dx/dt = rhs(s, x, u (+ forcing(s)), theta)`` on ``[t, t + Ts]``
        from ``x``; an all-NaN state if the period fails (call the
        :func:`period_solver` of the same ``rhs`` for the reason).

    Raises
    ------
    TypeError, ValueError
        As for :func:`period_solver`.

    Examples
    --------
    >>> import numpy as np
    >>> from fjctl.digital.zoh import period_integrator
    >>> step = period_integrator(lambda t, x, u, theta: np.array([x[1], u[0]]))
    >>> x1 = step(0.0, np.zeros(2), np.array([2.0]), (), 0.5, 1e-10, 1e-12)
    >>> bool(np.allclose(x1, [0.25, 1.0], rtol=1e-10))
    True
    """
    solve = period_solver(rhs, forcing=forcing, forcing_offset=forcing_offset,
                          breakpoints=breakpoints, max_steps=max_steps)

    def step(t, x, u, theta, Ts, rtol, atol):
        return solve(t, x, u, theta, Ts, rtol, atol, 1)[0][0]
    return step


def failure_reason(status: int) -> str:
    """What a status of :func:`period_solver` means.

    Parameters
    ----------
    status : int
        :data:`OK`, :data:`NONFINITE`, :data:`MAX_STEPS`,
        :data:`STEP_UNDERFLOW` or :data:`BAD_ARGUMENT`.

    Returns
    -------
    str

    Raises
    ------
    ValueError
        For an unknown status.
    """
    try:
        return _REASONS[int(status)]
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"status must be one of {sorted(_REASONS)}, got {status!r}") from None
