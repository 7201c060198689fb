"""Simulation of a closed loop.

:func:`simulate` runs :func:`control.input_output_response` with solver
settings chosen for the stiff elastic modes (``K = 1e4``), fuses the
diagram into one compiled system when every block is an fjctl block, and
raises :class:`SimulationError` when a state leaves its bound (a diverging
loop), a budget of evaluations or wall time runs out, the solver fails, or a
state or output becomes non-finite.  :func:`signal` picks a signal out of
a response.
"""

from __future__ import annotations

import difflib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np
import scipy.integrate

from .._validate import as_float
from ._outcome import (
    PerformanceWarning,
    SimulationError,
    _blocks_text,
    _finish,
    _largest_state,
    _simulate_sampled,
    _state_scales,
    _stopped_error,
    _subsystems,
    _warn_once,
    _worst_state,
)
from .sampled import sample_times
from .wiring import base_name, checked_params, closed_loop_x0

__all__ = [
    "PerformanceWarning",
    "SimulationError",
    "SolverSettings",
    "kinks_per_second",
    "signal",
    "simulate",
]


#: Methods of :class:`SolverSettings`: SciPy's, plus "auto".
_METHODS = ("auto", "RK45", "RK23", "DOP853", "Radau", "BDF", "LSODA")
# Default budgets (see SolverSettings): calls and wall seconds, a base plus
# a rate per simulated second.
_CALLS_BASE, _CALLS_PER_SECOND = 200_000, 500_000
_WALL_BASE, _WALL_PER_SECOND = 600.0, 120.0


@dataclass(frozen=True)
class SolverSettings:
    """Integrator settings recorded with every simulation.

    The defaults were chosen on the paper's loop.  The loop is stiff: the
    fast controller's damping pole (``K_d K / J`` ~ 6500 1/s), the 1 ms
    derivative filter and the EKF's gains hold an explicit method to small
    steps, and the fast RBF network, whose centres span +-1 while ``eta``
    and ``deta`` are far larger, adapts in short bursts whenever they pass
    through that window.  ``method="auto"`` therefore uses BDF, for a fused
    system the compiled port of :mod:`fjctl.integrators` with its sparse
    finite-difference Jacobian, the fastest of the methods on the paper's
    SMC+RBF+EKF scenario at the same accuracy
    (``benchmarks/bench_closed_loop.py --methods`` times them and compares
    the link positions with a run at ``rtol = 1e-9``).  It uses RK45 for a
    diagram that cannot be fused (a Jacobian would cost one interpreted
    call per state) and for a diagram with a block that has kinks in time
    at a high rate (``block.info["kinks_per_second"]`` above 100, as the
    sampled measurement noise of :func:`fjctl.signals.measurement_noise`
    has): BDF falls back to first order at every kink, which makes the
    noisy EKF loops of ``fjctl reproduce`` several times slower than RK45.
    ``rtol = 1e-6`` and an absolute tolerance small against the link errors
    (scaled per state by the blocks) keep every method there.

    The budgets stop a runaway run (a diverging loop, or one so stiff that
    its steps collapse) with a :class:`SimulationError`.  By default a run
    of ``T`` simulated seconds may make ``200,000 + 500,000 T`` right-hand
    side calls, several times what the heaviest loop of ``fjctl
    reproduce`` needs (the noisy EKF loop with per-sample covariances,
    under RK45), so only a run whose steps have collapsed reaches the
    budget.  Its wall time may be ``600 + 120 T`` seconds, a guard against
    hangs (an interpreted block costs many times a compiled call) rather
    than a performance limit.

    Parameters
    ----------
    method : str
        A :func:`scipy.integrate.solve_ivp` method, or ``"auto"`` (BDF for a
        fused system without high-rate kinks, RK45 otherwise).
    rtol : float
        Relative tolerance.
    atol : float
        Absolute tolerance.
    max_step : float
        Largest step (s); ``inf`` lets the solver choose.
    compiled : bool
        For a fused system and method RK45 or BDF, run the solver's step
        loop compiled (:mod:`fjctl.integrators`, a port of SciPy's): the
        same steps without the Python overhead of each step and call.
        ``False`` uses SciPy's own solver.
    max_rhs_calls : int, optional
        Budget of right-hand-side evaluations (with those of the compiled
        BDF's finite-difference Jacobians); default ``200,000 + 500,000 T``
        for ``T`` simulated seconds.
    max_wall_time : float, optional
        Budget of wall time for the integration (s, ``inf`` for none);
        default ``600 + 120 T``.

    Raises
    ------
    ValueError
        For an unknown method, a tolerance that is negative, zero (``rtol``)
        or not finite, a ``max_step`` that is not positive, or a budget that
        is not positive.
    TypeError
        For a value of the wrong type (a string for a tolerance, say).
    """

    method: str = "auto"
    rtol: float = 1e-6
    atol: float = 1e-8
    max_step: float = np.inf
    compiled: bool = True
    max_rhs_calls: int | None = None
    max_wall_time: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.method, str) or self.method not in _METHODS:
            raise ValueError(
                f"SolverSettings.method must be one of {sorted(_METHODS)}, got {self.method!r}"
            )
        rtol = as_float(self.rtol, "SolverSettings.rtol", finite=False)
        if not (np.isfinite(rtol) and rtol > 0):
            raise ValueError(f"SolverSettings.rtol must be finite and positive, got {rtol!r}")
        atol = as_float(self.atol, "SolverSettings.atol", finite=False)
        if not (np.isfinite(atol) and atol >= 0):
            raise ValueError(f"SolverSettings.atol must be finite and non-negative, got {atol!r}")
        max_step = as_float(self.max_step, "SolverSettings.max_step", finite=False)
        if not max_step > 0:
            raise ValueError(
                f"SolverSettings.max_step must be positive (inf for none), got {max_step!r}"
            )
        if not isinstance(self.compiled, (bool, np.bool_)):
            raise TypeError(
                f"SolverSettings.compiled must be a bool, got {type(self.compiled).__name__}"
            )
        if self.max_rhs_calls is not None and not (
            isinstance(self.max_rhs_calls, (int, np.integer))
            and not isinstance(self.max_rhs_calls, (bool, np.bool_))
        ):
            raise TypeError(
                "SolverSettings.max_rhs_calls must be an int or None, got "
                f"{type(self.max_rhs_calls).__name__}"
            )
        if self.max_rhs_calls is not None and self.max_rhs_calls <= 0:
            raise ValueError(
                f"SolverSettings.max_rhs_calls must be positive, got {self.max_rhs_calls}"
            )
        if self.max_wall_time is not None:
            wall = as_float(self.max_wall_time, "SolverSettings.max_wall_time", finite=False)
            if not wall > 0:
                raise ValueError(
                    f"SolverSettings.max_wall_time must be positive (inf for none), got {wall!r}"
                )
        for name, value in (("rtol", rtol), ("atol", atol), ("max_step", max_step)):
            object.__setattr__(self, name, value)

    def budgets(self, horizon: float) -> tuple[int, float]:
        """``(max_rhs_calls, max_wall_time)`` for a run of ``horizon`` simulated seconds.

        Parameters
        ----------
        horizon : float
            Simulated time span (s).

        Returns
        -------
        tuple of (int, float)
            The settings' budgets, or the defaults (see the class notes).
        """
        calls = (
            _CALLS_BASE + int(np.ceil(_CALLS_PER_SECOND * horizon))
            if self.max_rhs_calls is None else int(self.max_rhs_calls)
        )
        wall = (
            _WALL_BASE + _WALL_PER_SECOND * horizon
            if self.max_wall_time is None else float(self.max_wall_time)
        )
        return calls, wall

    def resolved(self, fused: bool, kinks_per_second: float = 0.0) -> str:
        """The method used: ``method``, or what ``"auto"`` stands for.

        Parameters
        ----------
        fused : bool
            Whether the simulated system is a fused one (with a compiled
            Jacobian).
        kinks_per_second : float
            Highest rate of kinks in time of any block (0 for smooth ones).

        Returns
        -------
        str
            ``method`` itself unless it is ``"auto"``; then ``"BDF"`` for a
            fused system with at most 100 kinks per second, else ``"RK45"``.
        """
        if self.method != "auto":
            return self.method
        return "BDF" if fused and kinks_per_second <= 100.0 else "RK45"

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments for :func:`scipy.integrate.solve_ivp` (tolerances as requested)."""
        out: dict[str, Any] = {"rtol": self.rtol, "atol": self.atol}
        if np.isfinite(self.max_step):
            out["max_step"] = self.max_step
        return out


def kinks_per_second(sys: ct.InputOutputSystem) -> float:
    """The highest rate of kinks in time among the blocks of ``sys``.

    :meth:`SolverSettings.resolved` uses it to choose the method ``"auto"``
    stands for.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A diagram, a fused system or a single block.

    Returns
    -------
    float
        The largest ``block.info["kinks_per_second"]`` (0 for blocks
        declaring none, and for blocks that are not fjctl blocks).
    """
    rates = [
        float(s.block.info.get("kinks_per_second", 0.0))
        for s in _subsystems(sys)
        if hasattr(s, "block") and hasattr(s.block, "info")
    ]
    return max(rates, default=0.0)


def _fusion_obstacle(sys: ct.InputOutputSystem) -> str | None:
    """Why ``sys`` cannot be fused (:func:`fjctl.fused.fuse`), or None when it can.

    Every python-control block can, continuous or discrete: fjctl's and
    linear blocks compiled, any other one called from the compiled loop in
    Python (:mod:`fjctl.foreign`).
    """
    from ..ccore.registry import classify
    from ..fused import FusedSystem

    if isinstance(sys, FusedSystem):
        return None
    if not isinstance(sys, ct.InterconnectedSystem):
        return f"{sys.name!r} is a single system, not a diagram"
    for sub in sys.syslist:
        try:
            classify(sub)
        except TypeError as exc:
            return str(exc)
    return None


def simulate(
    sys: ct.InputOutputSystem,
    T: float | Sequence[float] = 10.0,
    x0: Any = None,
    *,
    params: Mapping[str, Any] | None = None,
    rate: float | None = None,
    solver: SolverSettings | None = None,
    fused: bool | None = None,
    bounds: Mapping[str, float] | Any = None,
) -> ct.TimeResponseData:
    """Simulate a closed loop with :func:`control.input_output_response`.

    A run is stopped with :class:`SimulationError` when it diverges or runs
    away:

    * **State bounds.**  Every accepted state is compared with its bound,
      ``|x| <= bound``: the bounds blocks declare
      (:attr:`fjctl.blocks.KernelBlock.state_bound`; the plant's are one
      revolution, ``2 pi``, for ``q`` and ``theta``, and ``2 pi sqrt(K/J)``,
      at least 100 rad/s, for ``dq`` and ``dtheta``, see :func:`fjctl.plant.plant`), or those of
      ``bounds``.  A non-finite state always stops the run.  The message
      names the time, the block, the state, its value and its bound.  The
      compiled solvers check in their step loop, SciPy's after each step.
    * **Budgets.**  ``SolverSettings.max_rhs_calls`` right-hand-side calls
      and ``SolverSettings.max_wall_time`` seconds (defaults proportional to
      the simulated time, see :class:`SolverSettings`); the message says
      which budget, how much was used and the time reached.
    * **Solver failures** (a step size below the spacing of floating-point
      numbers, say) report the time reached and the state largest against
      its scale.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A diagram from :func:`closed_loop` (or any system without inputs).
    T : float or array_like
        Final time (s; output sampled at ``rate`` Hz from 0) or the output
        time points.
    x0 : array_like, optional
        Initial state; default ``closed_loop_x0(sys, params=params)``, so
        that initial states depending on the gains (the SMC's filtered
        ``dh_s/dt``, SMC+DO's filter and integral) are those of the
        parameters simulated.
    params : dict, optional
        Parameter overrides (prefixed keys such as ``"smc.eps_s"``).
    rate : float
        Output sample rate (Hz) when ``T`` is a final time.
    solver : SolverSettings, optional
        Integrator settings; default :class:`SolverSettings()`.
    fused : bool, optional
        Simulate the fused, compiled system (:func:`fjctl.fused.fuse`).
        Default: fuse every diagram of continuous-time blocks (a
        :class:`~fjctl.fused.FusedSystem` is simulated as it is).  fjctl's
        blocks and linear python-control blocks run compiled; any other
        python-control block is called from the compiled loop in Python,
        with a :class:`PerformanceWarning` (once per diagram and process).
        A diagram that cannot be fused runs interpreted, with the same
        warning.  ``False`` simulates the
        interconnected diagram, also the one a
        :class:`~fjctl.fused.FusedSystem` was fused from.
    bounds : dict or array_like or False, optional
        State bounds replacing the blocks' own: a dict by block name
        (``{"plant": 50.0}``: every state of the block), by block and state
        label (``"plant.q[0]"``) or by block and base (``"plant.dtheta"``:
        ``dtheta[0], dtheta[1], ...``), positive values, ``inf`` for no
        bound; or one positive value per state; or ``False`` for no bounds
        (non-finite states still stop the run).

    Returns
    -------
    control.TimeResponseData
        With extra attributes ``solver`` (the settings as used, as a dict:
        the effective ``rtol``, which SciPy and the compiled solvers raise
        to ``100 eps`` if smaller, the budgets ``max_rhs_calls`` and
        ``max_wall_time``, ``state_bounds``, the finite bounds by
        ``"block.label"``, and ``fusion``, which blocks ran how: see
        :meth:`fjctl.fused.FusedSystem.fusion_report`; an interpreted run
        lists every block under ``"python"`` and gives the ``"reason"``),
        ``rhs_calls`` (number of right-hand-side
        evaluations), ``jac_calls`` (evaluations of the compiled Jacobian by
        an implicit method; a solver's own finite differences count as
        right-hand-side calls), ``fused`` (bool) and ``wall_time`` (s).

    Raises
    ------
    SimulationError
        If a state leaves its bound or is non-finite, a budget is exhausted,
        the solver fails, or an output is non-finite (SciPy's solvers can
        report success on a NaN trajectory).
    ValueError
        For a non-finite, non-increasing or non-positive ``T``, a ``rate``
        that is not positive and finite, unknown ``params`` keys (the
        message lists the valid ones), a bad ``x0`` (wrong shape, not
        finite, outside its bounds) or bad ``bounds``.
    TypeError
        For strings or other non-numbers where numbers belong (``T``,
        ``x0``, ``rate``, ``params`` values, ``bounds``) and a ``solver``
        that is not a :class:`SolverSettings`.
    fjctl.fused.FusionError
        If the fused system's evaluation at the initial state differs from
        the interpreted diagram's (:meth:`fjctl.fused.FusedSystem.verify`):
        a fused result is never returned unchecked.
    """
    import time

    if solver is None:
        settings = SolverSettings()
    elif isinstance(solver, SolverSettings):
        settings = solver
    else:
        raise TypeError(f"solver must be a SolverSettings or None, got {type(solver).__name__}")
    if not isinstance(sys, ct.InputOutputSystem):
        raise TypeError(f"sys must be a control.InputOutputSystem, got {type(sys).__name__}")
    if fused is not None and not isinstance(fused, (bool, np.bool_)):
        raise TypeError(f"fused must be True, False or None, got {fused!r}")
    discrete = _sampling_period(sys)
    if discrete:
        times, stride = sample_times(T, discrete, rate)
        t_eval = times[::stride]
    else:
        t_eval = _time_points(T, _DEFAULT_RATE if rate is None else rate)
    if sys.ninputs:
        raise ValueError(
            f"simulate expects a system without inputs; {sys.name!r} has {sys.ninputs}"
        )
    from ..fused import FusedSystem, FusionError, fuse
    from ..integrators import COMPILED_METHODS
    from .compiled import c_obstacle, simulate_in_c, simulate_sampled_in_c

    if fused is False and isinstance(sys, FusedSystem):
        sys = sys.diagram
    params = checked_params(sys, params)
    x_init = closed_loop_x0(sys, params) if x0 is None else _numbers(x0, "x0").reshape(-1)
    if x_init.shape != (sys.nstates,) or not np.all(np.isfinite(x_init)):
        raise ValueError(
            f"x0 must be finite with shape ({sys.nstates},), got shape {np.shape(x0)}"
        )
    names = _state_names(sys)
    state_bound = _state_bounds(sys, bounds, names)
    outside = ~(np.abs(x_init) <= state_bound)
    if np.any(outside):
        i = int(np.argmax(outside))
        raise ValueError(
            f"x0: state {names[i]} = {x_init[i]:.6g} is outside its bound {state_bound[i]:.6g}; "
            "pass bounds={...} to simulate to widen it"
        )

    # A fused system runs the C of the diagram it came from, as that diagram would.
    diagram = sys.diagram if isinstance(sys, FusedSystem) else sys
    obstacle = _fusion_obstacle(sys)
    if obstacle is None and fused is not False and not isinstance(sys, FusedSystem):
        obstacle = c_obstacle(diagram)
    if fused and obstacle is not None:
        raise FusionError(f"simulate(..., fused=True): {sys.name!r} cannot run in C "
                          f"({obstacle})")
    use_fused = obstacle is None if fused is None else bool(fused)
    method = "" if discrete else settings.resolved(bool(use_fused), kinks_per_second(sys))
    compiled = bool(use_fused and settings.compiled and method in COMPILED_METHODS)
    if compiled:
        # The whole loop in one C translation unit, integrated in C.
        return simulate_in_c(diagram, t_eval, x_init, params, settings, method,
                             state_bound, names)
    if discrete and use_fused:
        # The whole loop in one C translation unit, stepped in C.
        return simulate_sampled_in_c(diagram, times, stride, x_init, params, settings,
                                     state_bound, names)
    target = sys
    if use_fused:
        target = sys if isinstance(sys, FusedSystem) else fuse(sys)
        # The compiled wiring must reproduce the interpreted diagram: one
        # evaluation of each at the initial state, cheap beside a
        # simulation, before the integration trusts the fused one.
        target.verify(float(t_eval[0]), x_init, params)
        fusion = target.fusion_report()
        if fusion["python"]:
            _warn_once(
                (target.diagram.name, *fusion["python"]),
                f"simulate: in {sys.name!r}, {_blocks_text(fusion['python'])} fjctl cannot "
                "compile: the compiled loop calls it in Python at every evaluation "
                "(resp.solver['fusion'] lists what runs how)",
            )
    else:
        subsystems = [s.name for s in _subsystems(sys)]
        fusion = {"compiled": [], "linear": [], "python": subsystems,
                  "python_states": int(sys.nstates), "cached": False,
                  "reason": "fused=False" if fused is False else obstacle}
        if fused is None and isinstance(sys, ct.InterconnectedSystem):
            _warn_once(
                (sys.name, "interpreted"),
                f"simulate: {sys.name!r} runs interpreted by python-control, block by block "
                f"in Python ({obstacle}); simulate(..., fused=False) says so on purpose",
            )

    horizon = float(t_eval[-1] - t_eval[0])
    max_calls, max_wall = settings.budgets(horizon)
    from ..integrators import IntegrationLimits, IntegrationStopped

    limits = IntegrationLimits(state_bound, max_calls, max_wall)
    if discrete:
        from .sampled import step_interpreted

        def step(times: np.ndarray, stride: int, x0: np.ndarray, params: dict[str, Any],
                 limits: Any) -> tuple[ct.TimeResponseData, int]:
            return step_interpreted(sys, times, stride, x0, params, limits)

        return _simulate_sampled(sys, step, times, stride, x_init, params, limits, names,
                                 horizon, fusion, discrete)
    solve_kwargs = settings.kwargs()
    # Absolute tolerance per state: Z-type states are K times an angle and
    # covariances are products of state scales (blocks declare the scales).
    scales = _state_scales(sys)
    solve_kwargs["atol"] = settings.atol * scales
    jac_calls = calls = 0
    solvers: list[Any] = []
    solve_ivp_method: Any = _guarded(_SCIPY_METHODS[method], solvers, limits)
    if use_fused and method in ("LSODA", "BDF", "Radau"):
        # Implicit methods get the Jacobian of the compiled evaluation
        # instead of approximating it with one Python call per state.
        def jacobian(t: float, y: Any) -> np.ndarray:
            nonlocal jac_calls
            jac_calls += 1
            return target.jacobian(t, y)

        solve_kwargs["jac"] = jacobian
    inner = target._rhs
    start = time.perf_counter()

    def counting_rhs(t: float, x: Any, u: Any) -> np.ndarray:
        nonlocal calls
        # budgets of a solver in Python: every call counts; the clock is
        # read only every 64 calls, so that timing costs little against them
        if calls >= max_calls or (calls & 63 == 0 and time.perf_counter() - start > max_wall):
            t_reached = float(solvers[-1].t) if solvers else float(t)
            limits.check_budgets(t_reached, calls, time.perf_counter() - start)
        calls += 1
        return inner(t, x, u)

    target._rhs = counting_rhs
    try:
        with np.errstate(all="ignore"):
            resp = ct.input_output_response(
                target,
                t_eval,
                0,
                x_init,
                params=dict(params or {}),
                solve_ivp_method=solve_ivp_method,
                solve_ivp_kwargs=solve_kwargs,
                t_eval=t_eval,
                return_x=True,
            )
    except IntegrationStopped as exc:
        last = getattr(solvers[-1], "_last_accepted", None) if solvers else None
        raise _stopped_error(sys, exc, names, horizon, solvers, scales, last) from exc
    except RuntimeError as exc:
        # a solver failure ("Required step size is less than spacing between
        # numbers"): where it happened, and the state that looks worst
        # (a state that turns non-finite in continuous time ends here: the
        # solvers reject a step to it, down to the smallest step size)
        where = _largest_state(solvers, names, scales)
        worst = _worst_state(solvers, names, scales)
        raise SimulationError(
            f"{sys.name}: {exc}{where}", reason="solver",
            t=float(solvers[-1].t) if solvers else None,
            state=None if worst is None else names[worst],
            value=None if worst is None else float(solvers[-1].y[worst]),
        ) from exc
    finally:
        del target._rhs
    wall = time.perf_counter() - start
    record: dict[str, Any] = {
        "fusion": fusion,
        "max_rhs_calls": max_calls,
        "max_wall_time": max_wall,
        "state_bounds": {
            name: float(b) for name, b in zip(names, state_bound, strict=True) if np.isfinite(b)
        },
    }
    return _finish(sys, resp, method, settings, calls, jac_calls, bool(use_fused), wall, False,
                   record)


#: Output sample rate (Hz) of a continuous-time run when ``rate`` is None.
_DEFAULT_RATE = 1000.0


def _sampling_period(sys: ct.InputOutputSystem) -> float:
    """``sys.dt`` of a discrete-time loop, 0.0 for a continuous one."""
    dt = sys.dt
    if dt is None or dt is False or dt == 0:
        return 0.0
    if dt is True:
        raise ValueError(
            f"{sys.name!r} is discrete-time with an unspecified sampling period (dt=True); "
            "simulate needs the period: build its blocks with dt=Ts"
        )
    return float(dt)


#: SciPy's solver classes by name (the methods of SolverSettings but "auto").
_SCIPY_METHODS: dict[str, type] = {
    "RK45": scipy.integrate.RK45,
    "RK23": scipy.integrate.RK23,
    "DOP853": scipy.integrate.DOP853,
    "Radau": scipy.integrate.Radau,
    "BDF": scipy.integrate.BDF,
    "LSODA": scipy.integrate.LSODA,
}


def _time_points(T: Any, rate: Any) -> np.ndarray:
    """The output times of :func:`simulate` from ``T`` and ``rate``, validated."""
    rate_f = as_float(rate, "rate", finite=False)
    if not (np.isfinite(rate_f) and rate_f > 0):
        raise ValueError(f"rate must be a positive, finite sample rate (Hz), got {rate!r}")
    if np.ndim(T) == 0:
        t_final = as_float(T, "T", finite=False)
        if not np.isfinite(t_final) or t_final <= 0:
            raise ValueError(f"T must be a positive final time or an array of times, got {T!r}")
        samples = int(round(t_final * rate_f)) + 1
        if samples < 2:
            raise ValueError(
                f"T * rate must give at least two output times, got T = {T!r}, rate = {rate!r}"
            )
        if samples > _MAX_SAMPLES:
            raise ValueError(
                f"T * rate gives {samples} output times (more than {_MAX_SAMPLES}); "
                "lower rate or pass the output times as T"
            )
        return np.linspace(0.0, t_final, samples)
    t_eval = _numbers(T, "T")
    if t_eval.ndim != 1 or t_eval.size < 2:
        raise ValueError(f"T must be a 1-D array of at least two times, got shape {t_eval.shape}")
    finite = np.isfinite(t_eval)
    if not np.all(finite):
        i = int(np.argmin(finite))
        raise ValueError(f"T must be finite: T[{i}] = {t_eval[i]}")
    if np.any(np.diff(t_eval) <= 0):
        raise ValueError("T must be strictly increasing with at least two points")
    return t_eval


#: Most output times :func:`simulate` makes from a final time and a rate.
_MAX_SAMPLES = 100_000_000


def _numbers(value: Any, name: str) -> np.ndarray:
    """``value`` as a float array; TypeError naming ``name`` for strings or other objects."""
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:  # ragged nested sequences
        raise TypeError(f"{name} must be numbers, got {value!r}") from exc
    if arr.dtype.kind not in "iuf":
        raise TypeError(f"{name} must be real numbers, got {arr.dtype} ({value!r})")
    return arr.astype(float)


def _state_names(sys: ct.InputOutputSystem) -> list[str]:
    """``"block.label"`` of every state of ``sys``, in state order."""
    names = [f"{s.name}.{lab}" for s in _subsystems(sys) for lab in s.state_labels]
    return names if len(names) == sys.nstates else list(sys.state_labels)


def _state_bounds(sys: ct.InputOutputSystem, bounds: Any, names: list[str]) -> np.ndarray:
    """Per-state bounds: the blocks' ``state_bound`` (inf if none), or ``bounds``."""
    if bounds is None:
        parts = []
        for s in _subsystems(sys):
            declared = getattr(getattr(s, "block", None), "state_bound", None)
            parts.append(np.full(s.nstates, np.inf) if declared is None
                         else np.asarray(declared, dtype=float))
        out = np.concatenate(parts) if parts else np.zeros(0)
        return out if out.shape == (sys.nstates,) else np.full(sys.nstates, np.inf)
    if bounds is False:
        return np.full(sys.nstates, np.inf)
    if isinstance(bounds, Mapping):
        out = _state_bounds(sys, None, names)
        for key, value in bounds.items():
            if not isinstance(key, str):
                raise TypeError(f"bounds keys must be strings, got {key!r}")
            rows = [i for i, n in enumerate(names)
                    if key in (n, n.split(".", 1)[0], base_name(n))]
            if not rows:
                blocks = sorted({n.split(".", 1)[0] for n in names})
                bases = sorted({base_name(n) for n in names})
                close = difflib.get_close_matches(key, blocks + bases + names, n=3)
                hint = f" (did you mean {', '.join(map(repr, close))}?)" if close else ""
                more = "..." if len(bases) > 8 else ""
                raise ValueError(
                    f"bounds: no block or state {key!r}{hint}; keys are a block name "
                    f"({blocks}), a block and state base ({bases[:8]}{more}) "
                    "or a block and state label (such as 'plant.q[0]')"
                )
            bound = as_float(value, f"bounds[{key!r}]", finite=False)
            if not bound > 0:
                raise ValueError(f"bounds[{key!r}] must be positive (inf for none), got {value!r}")
            out[rows] = bound
        return out
    arr = _numbers(bounds, "bounds").reshape(-1) if np.ndim(bounds) else None
    if arr is None or arr.shape != (sys.nstates,):
        raise ValueError(
            f"bounds must be a dict, False or one value per state ({sys.nstates}), got {bounds!r}"
        )
    if not np.all(arr > 0):
        raise ValueError("bounds must be positive (inf for none)")
    return arr


def _guarded(base: type, solvers: list[Any], limits: Any) -> type:
    """SciPy's solver class ``base``, recorded in ``solvers`` and bounded by ``limits``.

    Every accepted state is checked (``limits.check_state``); the budgets
    are checked in the right-hand side :func:`simulate` passes.
    """

    class Guarded(_recording(base, solvers)):  # type: ignore[misc]
        def _step_impl(self) -> tuple[bool, str | None]:
            try:
                success, message = super()._step_impl()
            except ValueError as exc:
                # SciPy's implicit methods factorise a Jacobian that a NaN
                # derivative made non-finite (scipy.linalg's finiteness check)
                raise RuntimeError(f"solver step failed: {exc}") from exc
            if success:
                limits.check_state(float(self.t), self.y)
            return success, message

    Guarded.__name__ = f"Guarded{base.__name__}"
    return Guarded


def _recording(base: type, solvers: list[Any]) -> type:
    """``base`` (an OdeSolver class) that appends each instance to ``solvers``.

    python-control does not return the solver, whose counters say how many
    evaluations and Jacobians a compiled solver made.  Each instance keeps
    ``_last_accepted``, ``(t, y)`` at the start of its latest step (of its
    latest batch of steps, for a compiled solver).
    """

    class Recorded(base):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            solvers.append(self)
            self._last_accepted: tuple[float, np.ndarray] | None = None

        def _step_impl(self) -> tuple[bool, str | None]:
            # the state a step starts from, accepted (finite, within its
            # bounds): a SimulationError for a non-finite state reports it
            self._last_accepted = (float(self.t), np.array(self.y, dtype=float))
            return super()._step_impl()

    return Recorded


def signal(resp: ct.TimeResponseData, name: str) -> np.ndarray:
    """Rows of ``resp.outputs`` for ``name``: a label or an indexed base.

    ``signal(resp, "q")`` returns shape ``(n, N)`` (``q[0]``, ``q[1]``, ...);
    ``signal(resp, "q[1]")`` returns shape ``(N,)``.

    Parameters
    ----------
    resp : control.TimeResponseData
        A response from :func:`simulate`.
    name : str
        An output label (``"q[1]"``) or the base of indexed labels (``"q"``).

    Returns
    -------
    ndarray, shape (n, N) or (N,)

    Raises
    ------
    KeyError
        If no output has that label or base (the message lists the outputs).
    """
    labels = list(resp.output_labels)
    if name in labels:
        return np.asarray(resp.outputs)[labels.index(name)]
    rows = [i for i, lab in enumerate(labels) if base_name(lab) == name]
    if not rows:
        raise KeyError(f"no output {name!r}; outputs are {labels}")
    return np.asarray(resp.outputs)[rows]
