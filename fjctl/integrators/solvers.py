"""The compiled solvers: :class:`scipy.integrate.OdeSolver` subclasses around the step loops.

:class:`CompiledRK45` and :class:`CompiledBDF` validate SciPy's options,
hold the solver state between calls and call the compiled loop of
:mod:`~fjctl.integrators.rk45` or :mod:`~fjctl.integrators.bdf`, which
advances up to ``chunk`` accepted steps per ``step`` call; the dense output
of a call is piecewise, one SciPy interpolant per internal step.
:func:`compiled_method` binds them to a compiled evaluation and its
parameters, :func:`compiled_loop` gives the loops themselves.
"""

from __future__ import annotations

import functools
import time
import warnings
from typing import Any, ClassVar

import numba
import numpy as np
from scipy.integrate import RK45, DenseOutput, OdeSolver

from .bdf import ALPHA, ERROR_CONST, GAMMA, MAX_ORDER, bdf_advance, bdf_dense_eval, no_jacobian
from .common import (
    BOOL,
    CACHE,
    CUBE,
    EPS,
    EVALUATION_TYPE,
    F8,
    FINISHED,
    I8,
    IVEC,
    JACOBIAN_TYPE,
    MAT,
    OUT_OF_BOUNDS,
    STEP_TOO_SMALL,
    VEC,
)
from .jacobian import dense_pattern
from .limits import COMPILED_METHODS, IntegrationLimits, IntegrationStopped
from .rk45 import rk45_advance, rk_dense_eval

__all__ = [
    "COMPILED_METHODS",
    "CompiledBDF",
    "CompiledRK45",
    "PAUSE_EVALUATIONS",
    "compiled_loop",
    "compiled_method",
]

#: Evaluations after which a compiled loop returns to Python at the next
#: accepted step, so that the wall-time budget is checked while a stiff
#: integration crawls.  Normal steps return sooner, after ``chunk``
#: accepted steps.
PAUSE_EVALUATIONS = 20_000

#: numba signatures of the compiled loops, by method.  The loops take the
#: evaluation as a function pointer (a value of type EVALUATION_TYPE), not
#: as a dispatcher: with a dispatcher argument numba specialises the loop
#: for each system, compiling it again -- and, with it, optimising and
#: emitting the whole evaluation it calls again -- for every closed loop.
#: Explicit signatures fix the one specialisation, which numba caches on disk.
LOOP_SIGNATURES = {
    "RK45": numba.types.Tuple((I8, I8, F8, F8))(
        EVALUATION_TYPE, BOOL, F8, VEC, VEC, F8, F8, F8, F8, VEC, VEC,
        MAT, VEC, VEC, VEC, MAT, MAT, I8, VEC, VEC, MAT, CUBE, IVEC,
        VEC, I8, I8,
    ),
    "BDF": numba.types.Tuple((I8, I8, F8, I8, I8, F8, BOOL))(
        EVALUATION_TYPE, JACOBIAN_TYPE, BOOL, BOOL, F8, MAT, I8, I8, F8, MAT, MAT,
        numba.types.int32[::1], BOOL, F8, F8, F8, VEC, F8, VEC, IVEC, IVEC, IVEC,
        VEC, VEC, VEC, I8, VEC, VEC, VEC, IVEC, CUBE, IVEC,
        VEC, I8, I8,
    ),
}


def compiled_loop(method: str) -> Any:
    """The compiled step loop of ``method``.

    :func:`~fjctl.integrators.rk45.rk45_advance` or
    :func:`~fjctl.integrators.bdf.bdf_advance`, compiled with the one
    signature of :data:`LOOP_SIGNATURES`.

    Compiled on first use in a process, or loaded from numba's disk cache
    (one specialisation: the evaluation is a function pointer of
    :data:`EVALUATION_TYPE`, so every system shares it).

    Parameters
    ----------
    method : {"RK45", "BDF"}

    Returns
    -------
    numba dispatcher
    """
    if method not in LOOP_SIGNATURES:
        raise ValueError(f"method must be one of {COMPILED_METHODS}, got {method!r}")
    return _compiled_loop(method)


@functools.cache
def _compiled_loop(method: str) -> Any:
    py_func = rk45_advance if method == "RK45" else bdf_advance
    return numba.njit(LOOP_SIGNATURES[method], cache=CACHE, error_model="numpy")(py_func)


class _PiecewiseDense(DenseOutput):
    """Dense output of one ``step`` call: one SciPy interpolant per internal step."""

    def __init__(self, t_old: float, t: float, evaluate: Any, n: int) -> None:
        super().__init__(t_old, t)
        self._evaluate = evaluate
        self._n = n

    def _call_impl(self, t: np.ndarray) -> np.ndarray:
        ts = np.atleast_1d(np.asarray(t, dtype=float))
        order = np.argsort(ts, kind="stable")
        out = np.empty((ts.size, self._n))  # one row per time
        self._evaluate(np.ascontiguousarray(ts[order]), out)
        y = np.empty((self._n, ts.size))
        y[:, order] = out.T
        return y[:, 0] if np.ndim(t) == 0 else y


class _CompiledSolver(OdeSolver):
    """Common part of the compiled solvers: validation, binding and counters.

    Subclasses are made by :func:`compiled_method`, which sets the class
    attributes ``_evaluate`` (the compiled evaluation), ``_jacobian`` (an
    analytic Jacobian or None), ``_jac_setup`` and ``_theta_source``.
    """

    t: float
    y: np.ndarray
    _evaluate: ClassVar[Any] = None
    _jacobian: ClassVar[Any] = None
    _jac_setup: ClassVar[Any] = None
    _theta_source: ClassVar[Any] = np.zeros(0)
    #: Accepted steps advanced in compiled code per ``step`` call.
    chunk: ClassVar[int] = 256

    def __init__(
        self, fun: Any, t0: float, y0: Any, t_bound: float, vectorized: bool = False,
        max_step: float = np.inf, rtol: float = 1e-3, atol: Any = 1e-6,
        first_step: float | None = None, limits: IntegrationLimits | None = None,
        **extraneous: Any,
    ) -> None:
        if self._evaluate is None:
            raise TypeError(
                f"{type(self).__name__} must be bound to a fused system: use "
                "fjctl.integrators.compiled_method(evaluate, method) or FusedSystem.ode_method"
            )
        extraneous.pop("jac", None)  # the compiled Jacobian is used instead
        if extraneous:
            raise TypeError(f"unexpected solver options: {sorted(extraneous)}")
        super().__init__(fun, t0, y0, t_bound, vectorized, support_complex=False)
        if self.direction < 0:
            raise ValueError("the compiled solvers integrate forward in time only (t_bound > t0)")
        if not np.isinf(max_step) and not max_step > 0:
            raise ValueError(f"max_step must be positive, got {max_step!r}")
        if first_step is not None:
            raise ValueError("first_step is not supported by the compiled solvers")
        self.max_step = float(max_step)
        rtol = float(rtol)
        if rtol < 100 * EPS:  # as scipy.integrate._ivp.common.validate_tol
            warnings.warn(f"rtol is too low, setting it to {100 * EPS}", stacklevel=3)
            rtol = 100 * EPS
        self.rtol = rtol
        atol_arr = np.broadcast_to(np.asarray(atol, dtype=float), (self.n,)).copy()
        if np.any(atol_arr < 0):
            raise ValueError("atol must be non-negative")
        self.atol = atol_arr
        self.y = np.array(self.y, dtype=np.float64)
        # Read now, not when the class was made: input_output_response
        # updates the system's parameters just before it integrates.
        theta = type(self)._theta_source
        self._theta = np.ascontiguousarray(
            np.asarray(theta() if callable(theta) else theta, dtype=float).reshape(-1)
        )
        # fun, Jacobian, LU; [3]: index of a state out of bounds; [4]:
        # evaluations inside finite-difference Jacobians
        self.counters = np.zeros(5, dtype=np.int64)
        if limits is None:
            limits = IntegrationLimits()
        elif not isinstance(limits, IntegrationLimits):
            raise TypeError(f"limits must be IntegrationLimits, got {type(limits).__name__}")
        self.limits = limits
        self._bound = limits.bound_vector(self.n)
        self._started: float | None = None  # wall clock, from the first step
        self._dense: DenseOutput | None = None
        self._start_pending = True  # the first compiled call initialises
        self._failed = False

    def _sync_counters(self) -> None:
        self.nfev, self.njev, self.nlu = (int(c) for c in self.counters[:3])

    @property
    def evaluations(self) -> int:
        """Evaluations so far, the finite-difference Jacobians' included (the budgeted count)."""
        return int(self.counters[0] + self.counters[4])

    def _fev_limits(self) -> tuple[int, int]:
        """``(fev_pause, fev_budget)`` for the next compiled call; starts the clock."""
        if self._started is None:
            self._started = time.perf_counter()
        budget = self.limits.rhs_budget()
        return min(budget, self.evaluations + PAUSE_EVALUATIONS), budget

    def _check_limits(self, status: int, t: float, y: np.ndarray) -> None:
        """Raise :class:`IntegrationStopped` for a state out of bounds or a spent budget."""
        if status == OUT_OF_BOUNDS:
            i = int(self.counters[3])
            reason = "bound" if np.isfinite(y[i]) else "non-finite"
            raise IntegrationStopped(
                reason, t, index=i, value=float(y[i]), bound=float(self._bound[i])
            )
        assert self._started is not None
        if status == FINISHED:
            return
        self.limits.check_budgets(t, self.evaluations, time.perf_counter() - self._started)

    def _dense_output_impl(self) -> DenseOutput:
        assert self._dense is not None
        return self._dense


class CompiledRK45(_CompiledSolver):
    """:class:`scipy.integrate.RK45` with its step loop compiled (see the module doc).
    """

    def __init__(self, fun: Any, t0: float, y0: Any, t_bound: float, **options: Any) -> None:
        super().__init__(fun, t0, y0, t_bound, **options)
        # f and the initial step are computed by the first compiled call
        self.f = np.zeros(self.n)
        self.h_abs = 0.0
        stages = RK45.n_stages
        self._tableau = tuple(
            np.ascontiguousarray(a, dtype=float) for a in (RK45.A, RK45.B, RK45.C, RK45.E, RK45.P)
        )
        self._K = np.empty((stages + 1, self.n))
        m = self.chunk
        self._t_old = np.empty(m)
        self._t_new = np.empty(m)
        self._y_old = np.empty((m, self.n))
        self._q = np.empty((m, self.n, RK45.P.shape[1]))

    def _step_impl(self) -> tuple[bool, str | None]:
        if self._failed:
            return False, self.TOO_SMALL_STEP
        A, B, C, E, P = self._tableau
        loop = compiled_loop("RK45")  # compiled (or loaded) before the clock starts
        fev_pause, fev_budget = self._fev_limits()
        status, steps, t, h_abs = loop(
            self._evaluate, self._start_pending, float(self.t), self.y, self.f, self.h_abs,
            float(self.t_bound), self.max_step, self.rtol, self.atol, self._theta,
            A, B, C, E, P, self._K, self.chunk, self._t_old, self._t_new, self._y_old,
            self._q, self.counters, self._bound, fev_pause, fev_budget,
        )
        self._sync_counters()
        self._check_limits(status, float(t), self.y)
        self._start_pending = False
        self.h_abs = float(h_abs)
        if steps == 0:
            return False, self.TOO_SMALL_STEP
        self.t = float(t)
        t_old, t_new = self._t_old[:steps].copy(), self._t_new[:steps].copy()
        y_old, q = self._y_old[:steps].copy(), self._q[:steps].copy()

        def evaluate(ts: np.ndarray, out: np.ndarray) -> None:
            rk_dense_eval(ts, t_old, t_new, y_old, q, out)

        self._dense = _PiecewiseDense(float(t_old[0]), self.t, evaluate, self.n)
        # the steps before a failure are kept; the next call fails at once
        self._failed = status == STEP_TOO_SMALL
        return True, None


#: Constructor arguments of both compiled solvers, appended to their docstrings.
_CONSTRUCTOR_DOC = """
    Parameters
    ----------
    fun : callable
        The right-hand side :func:`scipy.integrate.solve_ivp` passes; not
        called (the compiled loop calls the bound derivative instead).
    t0 : float
        Initial time.
    y0 : array_like, shape (n,)
        Initial state.
    t_bound : float
        Final time, larger than ``t0``.
    **options
        ``rtol``, ``atol`` (scalar or per state), ``max_step`` and
        ``vectorized`` (ignored), as for SciPy's solver; ``jac`` is ignored.
        ``limits`` (:class:`IntegrationLimits`): state bounds and budgets,
        checked in the compiled loop (bounds, evaluations) and after each
        compiled call (wall time); exceeding one raises
        :class:`IntegrationStopped`.

    Raises
    ------
    TypeError
        If the class is not bound (use :func:`compiled_method`), an option
        is unknown or ``limits`` is not :class:`IntegrationLimits`.
    ValueError
        If ``t_bound <= t0``, ``max_step`` is not positive, ``atol`` is
        negative or ``first_step`` is given.
"""


class CompiledBDF(_CompiledSolver):
    """:class:`scipy.integrate.BDF` with its step loop compiled (see the module doc).

    The Jacobian is the bound analytic one, or forward differences of the
    evaluation grouped by its sparsity (``jac`` options are ignored); it is
    evaluated at the start and again only when Newton's iterations
    fail to converge, as in SciPy.
    """

    def __init__(self, fun: Any, t0: float, y0: Any, t_bound: float, **options: Any) -> None:
        super().__init__(fun, t0, y0, t_bound, **options)
        TH = self._theta
        self.newton_tol = max(10 * EPS / self.rtol, min(0.03, self.rtol**0.5))
        if self._jacobian is None:
            # forward differences grouped by the pattern jac_setup finds
            self.jac_args = tuple(
                np.ascontiguousarray(a, dtype=np.int64)
                for a in self._jac_setup(float(t0), self.y, TH)
            )
        else:
            self.jac_args = (np.zeros(0, dtype=np.int64),) * 3
        # the derivative, the initial step, D[1] and the Jacobian are
        # computed by the first compiled call
        self.h_abs = 0.0
        self.J = np.zeros((self.n, self.n))
        self.D = np.zeros((MAX_ORDER + 3, self.n))
        self.D[0] = self.y
        self.order = 1
        self.n_equal_steps = 0
        self._LU = np.empty((self.n, self.n))
        self._piv = np.empty(self.n, dtype=np.int32)
        self._have_lu = False
        m = self.chunk
        self._t_old = np.empty(m)
        self._t_new = np.empty(m)
        self._h = np.empty(m)
        self._orders = np.empty(m, dtype=np.int64)
        self._d = np.zeros((m, MAX_ORDER + 1, self.n))

    def _step_impl(self) -> tuple[bool, str | None]:
        if self._failed:
            return False, self.TOO_SMALL_STEP
        analytic = self._jacobian is not None
        loop = compiled_loop("BDF")  # compiled (or loaded) before the clock starts
        fev_pause, fev_budget = self._fev_limits()
        status, steps, t, order, n_equal, h_abs, have_lu = loop(
            self._evaluate, self._jacobian if analytic else no_jacobian, analytic,
            self._start_pending, float(self.t), self.D, self.order, self.n_equal_steps,
            self.h_abs, self.J, self._LU, self._piv, self._have_lu, float(self.t_bound),
            self.max_step, self.rtol, self.atol, self.newton_tol, self._theta, *self.jac_args,
            ALPHA, GAMMA, ERROR_CONST, self.chunk, self._t_old, self._t_new, self._h,
            self._orders, self._d, self.counters, self._bound, fev_pause, fev_budget,
        )
        self._sync_counters()
        self._check_limits(status, float(t), self.D[0])
        self._start_pending = False
        self.order, self.n_equal_steps = int(order), int(n_equal)
        self.h_abs, self._have_lu = float(h_abs), bool(have_lu)
        if steps == 0:
            return False, self.TOO_SMALL_STEP
        self.t = float(t)
        self.y = self.D[0].copy()
        t_old, t_new = self._t_old[:steps].copy(), self._t_new[:steps].copy()
        h, orders, d = self._h[:steps].copy(), self._orders[:steps].copy(), self._d[:steps].copy()

        def evaluate(ts: np.ndarray, out: np.ndarray) -> None:
            bdf_dense_eval(ts, t_old, t_new, h, orders, d, out)

        self._dense = _PiecewiseDense(float(t_old[0]), self.t, evaluate, self.n)
        self._failed = status == STEP_TOO_SMALL
        return True, None


for _solver in (CompiledRK45, CompiledBDF):
    _solver.__doc__ = (_solver.__doc__ or "") + _CONSTRUCTOR_DOC


def compiled_method(
    evaluate: Any,
    method: str,
    theta: Any = (),
    *,
    jacobian: Any = None,
    jac_setup: Any = None,
) -> type[_CompiledSolver]:
    """An :class:`~scipy.integrate.OdeSolver` class bound to a compiled evaluation.

    Parameters
    ----------
    evaluate : numba dispatcher
        ``evaluate(t, x, u, TH) -> (dx, y)`` (:data:`EVALUATION_TYPE`): the
        compiled derivative ``dx`` (and outputs ``y``, unused), called with
        an empty ``u``.  A fused system's ``fused_eval``.
    method : {"RK45", "BDF"}
        The SciPy method to run compiled.
    theta : array_like or callable
        The parameter vector ``TH`` passed to ``evaluate``, or a function
        without arguments returning it when the solver is created (a fused
        system's parameters change when a simulation overrides them).
    jacobian : numba dispatcher, optional
        ``jacobian(t, x, u, TH) -> ndarray (n, n)`` (:data:`JACOBIAN_TYPE`),
        for BDF.  By default BDF takes forward differences of ``evaluate``,
        grouped by the sparsity pattern ``jac_setup`` returns.
    jac_setup : callable, optional
        ``jac_setup(t0, y0, TH) -> (col_ptr, rows, group)``, called once when
        a BDF solver without ``jacobian`` is created (a fused system detects
        its Jacobian's sparsity there); by default :func:`dense_pattern`.

    Returns
    -------
    type
        A subclass of :class:`CompiledRK45` or :class:`CompiledBDF`, to pass
        as ``method`` to :func:`scipy.integrate.solve_ivp` (or as
        ``solve_ivp_method`` to :func:`control.input_output_response`).

    Raises
    ------
    ValueError
        If ``method`` has no compiled port.
    TypeError
        If ``evaluate`` or ``jacobian`` is not a numba dispatcher.
    """
    from numba.core.dispatcher import Dispatcher

    bases = {"RK45": CompiledRK45, "BDF": CompiledBDF}
    if method not in bases:
        raise ValueError(f"method must be one of {COMPILED_METHODS}, got {method!r}")
    for name, fn in (("evaluate", evaluate), ("jacobian", jacobian)):
        if fn is not None and not isinstance(fn, Dispatcher):
            raise TypeError(
                f"{name} must be a numba-compiled function (numba.njit), got {type(fn).__name__}"
            )
    if jac_setup is None:
        def jac_setup(t0: float, y0: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray, ...]:
            return dense_pattern(y0.size)
    attrs = {
        "_evaluate": staticmethod(evaluate),
        "_jacobian": None if jacobian is None else staticmethod(jacobian),
        "_jac_setup": staticmethod(jac_setup),
        "_theta_source": staticmethod(theta) if callable(theta) else np.asarray(theta, float),
    }
    return type(f"Compiled{method}Bound", (bases[method],), attrs)

