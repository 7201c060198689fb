r"""The largest stable sampling period of a sampled-data loop.

A controller designed in continuous time keeps its stability when it runs
digitally only if its sampling period ``Ts`` is short against the loop's
fastest closed-loop dynamics.  For the paper's gains that is the fast
(elastic) subsystem (15) under the fast law (27): ``J/K s^2 + K_d s +
(1 + K_p) = 0`` has a pole near ``-6,500 1/s``, so the loop needs ``Ts``
of a fraction of a millisecond, far below the 5.0-6.8 ms EKF cycle the
paper times.  The stability conditions (51), (57)-(59) say nothing about
``Ts``; this module gives the bound for given gains and robot.

Method
------
The loop is linearised at rest on a constant reference ``q*`` (the
equilibrium of the continuous loop: ``q = q*``, ``theta = q* + K^{-1}
G(q*)``, speeds zero, the controller's states from its own initializer).
There the sampled-data loop is, to first order, a linear discrete system
whose matrix follows from the blocks themselves, without simulating:

* the plant (1)-(3) sampled with a zero-order hold, exactly:
  ``[[Phi, Gamma], [0, I]] = expm([[A_p, B_p], [0, 0]] Ts)`` with ``A_p,
  B_p`` the Jacobians of the continuous plant (central differences);
* the discrete controller at ``Ts`` (:mod:`fjctl.digital`): ``x_c[k+1] =
  f(x_c, y_k)``, ``u_k = g(x_c, y_k)``, linearised by central differences
  of its own kernels, so whatever discretisation and options the
  controller was built with (a one-sample delay, say) are those analysed,
  quantised encoders excepted (piecewise constant, they have no
  derivative: the loop is analysed with exact measurements);
* the loop ``[[Phi + Gamma D_c, Gamma C_c], [B_c, A_c]]``.

The loop is stable when the spectral radius ``rho(Ts)`` of that matrix is
below one (neutral modes of adaptive weights aside: :func:`spectral_radius`).
:func:`sampling_limit` finds the first ``Ts`` at which ``rho`` crosses one
on a logarithmic grid and refines it by bisection;
:func:`check_sampling_period` is the check :func:`fjctl.closed_loop` makes
when a loop is built with ``dt=Ts``.  A linearisation holds near the
equilibrium; tests cross-check the limit by simulating the nonlinear
sampled loop on both sides of it.

Thin boundary layers
--------------------
The analysis is a small-signal one, and ``sat`` of width ``w`` is linear
only for ``|s| << w``.  The fast sliding variable (23) moves by ``A_f K``
(4e6 for Section 7) per radian of link position, so with a layer a hundred
times thinner than the paper's the fast law is linear only over
perturbations far below those of the differences here (about ``6e-6`` of
each state's scale), and its term ``eps' sat(s_f)`` is at most
``eps' pi / 2`` anyway (``1.6e-4 N m`` in Section 7).  The result then
describes a secant of the law, not the loop: for boundary layers much
thinner than the paper's, simulate the loop, or read the chattering map
(:mod:`fjctl.experiments.chattering_map`).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import scipy.linalg

from .._validate import as_float_array, as_period

__all__ = [
    "SamplingLimit",
    "SamplingPeriodWarning",
    "check_sampling_period",
    "equilibrium",
    "sampled_loop_matrix",
    "sampling_limit",
    "spectral_radius",
]


class SamplingPeriodWarning(UserWarning):
    """A sampled-data loop built with a sampling period beyond its stability limit."""


#: Signals a controller may take from the plant (full-state feedback).
_PLANT_SIGNALS = ("q", "dq", "theta", "dtheta")
#: Signals a controller may take from the reference.
_REFERENCE_SIGNALS = ("qd", "dqd", "ddqd")


def _rebuilt(controller: Any, dt: float) -> Any:
    """``controller`` built again by its factory with ``dt``, with its name and parameters."""
    from ..contract import RECIPE_KEY, Recipe

    block = getattr(controller, "block", None)
    recipe = None if block is None else block.info.get(RECIPE_KEY)
    if not isinstance(recipe, Recipe):
        raise TypeError(
            f"controller {getattr(controller, 'name', controller)!r} must be a block made by an "
            "fjctl factory (smc_controller, smc_do_controller, spc_ffc_controller), which can "
            "be rebuilt at each sampling period"
        )
    # Quantised encoders have no derivative to linearise (their readings are
    # piecewise constant): the loop is analysed with exact measurements.
    kwargs = {**recipe.kwargs, "dt": dt}
    if kwargs.get("quantisation") is not None:
        kwargs["quantisation"] = None
    sys = recipe.factory(*recipe.args, **kwargs)
    # the gains and options as the given block has them; its period is the new one
    period_key = f"{sys.name}.Ts"
    sys.params = {**sys.params, **{k: np.array(v, copy=True) for k, v in controller.params.items()
                                   if k != period_key and k in sys.params}}
    return sys


def _analysable(controller: Any) -> bool:
    """Whether ``controller`` is an fjctl factory's block fed by the plant and reference only."""
    from ..blocks import base_name
    from ..contract import RECIPE_KEY

    block = getattr(controller, "block", None)
    if block is None or block.info.get(RECIPE_KEY) is None or "robot" not in block.info:
        return False
    return all(base_name(lab) in _PLANT_SIGNALS + _REFERENCE_SIGNALS for lab in block.inputs)


def _central_jacobian(f: Any, x: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """``df/dx`` by central differences, steps ``cbrt(eps) * scale`` per entry.

    The slope over a perturbation of about ``6e-6`` of each state's scale:
    the laws' slope while they are linear over that amplitude, as they are
    with the paper's boundary layer (see the module notes for thin ones).
    """
    step = np.cbrt(np.finfo(float).eps) * scale
    columns = []
    for j in range(x.size):
        hi, lo = x.copy(), x.copy()
        hi[j] += step[j]
        lo[j] -= step[j]
        columns.append((np.asarray(f(hi)) - np.asarray(f(lo))) / (2.0 * step[j]))
    return np.column_stack(columns) if columns else np.zeros((np.asarray(f(x)).size, 0))


def equilibrium(robot: Any, q_star: Any) -> tuple[np.ndarray, np.ndarray]:
    """The plant state at rest on ``q*`` and the inputs that hold it there.

    At rest ``G(q) + Z = 0`` (1) with ``Z = K (q - theta)``, and ``-Z = u``
    (2): ``theta = q* + K^{-1} G(q*)``, ``u = G(q*)``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The plant's robot.
    q_star : array_like, shape (n,)
        Link positions (rad).

    Returns
    -------
    x : ndarray, shape (4n,)
        ``[q*, 0, theta*, 0]``.
    u : ndarray, shape (3n,)
        The plant's inputs ``[u, d_link, d_motor]`` (no disturbance).
    """
    q_star = _operating_point(robot, q_star)
    from ..plant import plant as make_plant

    n = robot.n
    plant = make_plant(robot)
    theta = plant.block.pack({})
    rhs: Any = plant.block.raw_update
    # At rest: G(q) + Z = 0 with Z = K (q - theta), and the motor torque u = -Z.
    x = np.concatenate([q_star, np.zeros(n), q_star, np.zeros(n)])
    u = np.zeros(3 * n)
    gravity = -np.asarray(rhs(0.0, x, u, theta))[n:2 * n]
    # with theta = q the link acceleration is -M^{-1} G: solve for G instead
    mass = _central_jacobian(
        lambda load: rhs(0.0, x, np.concatenate([np.zeros(n), load,
                                                                   np.zeros(n)]), theta)[n:2 * n],
        np.zeros(n), np.ones(n))
    G = np.linalg.solve(mass, gravity)  # d(ddq)/d(d_link) = M^{-1}
    Z = -G
    x_star = np.concatenate([q_star, np.zeros(n), q_star - Z / robot.K, np.zeros(n)])
    u_star = np.concatenate([-Z, np.zeros(2 * n)])
    return x_star, u_star


@dataclass(frozen=True)
class SamplingLimit:
    """The largest stable sampling period of a loop, and how it was found.

    Attributes
    ----------
    Ts_max : float
        Largest stable period (s): ``rho(Ts) < 1`` for the grid points and
        bisection steps below it (``inf`` if stable over the whole range,
        ``0`` if unstable already at its shortest period, as the continuous
        loop then is).
    spectral_radius : float
        ``rho`` just below ``Ts_max``.
    periods, radii : ndarray
        The grid of periods scanned and their spectral radii.
    q_star : ndarray
        The operating point.
    controller : str
        Name of the controller analysed.
    """

    Ts_max: float
    spectral_radius: float
    periods: np.ndarray = field(repr=False)
    radii: np.ndarray = field(repr=False)
    q_star: np.ndarray = field(repr=False)
    controller: str = ""

    def summary(self) -> str:
        """One line: the limit and the operating point."""
        if math.isinf(self.Ts_max):
            limit = "stable over the whole range of periods"
        elif self.Ts_max == 0.0:
            limit = (f"unstable at rest at every period from {self.periods[0]:g} s "
                     f"(spectral radius {self.spectral_radius:.6g}): so is the continuous loop")
        else:
            limit = f"Ts_max = {self.Ts_max * 1e3:.4g} ms"
        return (f"{self.controller}: {limit} (linearised sampled loop at rest on "
                f"q* = {np.array2string(self.q_star, precision=4)})")


def sampled_loop_matrix(
    controller: Any, Ts: float, *, robot: Any = None, q_star: Any = None,
    params: Any = None,
) -> np.ndarray:
    """The matrix of the sampled-data loop linearised at rest on ``q*``.

    Parameters
    ----------
    controller : KernelSystem
        A controller made by an fjctl factory (continuous or discrete):
        rebuilt with ``dt=Ts`` (its parameters kept) and linearised.
    Ts : float
        Sampling period (s).
    robot : FlexibleJointRobot, optional
        The plant's robot; default the controller's own (nominal) robot.
    q_star : array_like, shape (n,), optional
        The operating point (rad); default the paper's trajectory (74) at
        ``t = 0``.
    params : dict, optional
        Parameter overrides of the controller (prefixed keys).

    Returns
    -------
    ndarray, shape (4n + nc, 4n + nc)
        ``[[Phi + Gamma D_c, Gamma C_c], [B_c, A_c]]`` (module notes), plant
        states first.
    """
    Ts = as_period(Ts, "Ts")
    robot = _robot_of(controller) if robot is None else robot
    q_star = _operating_point(robot, q_star)
    ctrl = _rebuilt(controller, Ts)
    if params:
        ctrl.params = {**ctrl.params, **{k: v for k, v in params.items() if k in ctrl.params}}
    return _loop_matrix(ctrl, robot, q_star, Ts)


def _robot_of(controller: Any) -> Any:
    robot = getattr(getattr(controller, "block", None), "info", {}).get("robot")
    if robot is None:
        raise TypeError(f"controller {getattr(controller, 'name', controller)!r} does not say "
                        "which robot it controls; pass robot=")
    return robot


def _operating_point(robot: Any, q_star: Any) -> np.ndarray:
    if q_star is None:
        from ..reference import paper_trajectory_74

        traj = paper_trajectory_74()
        if traj.n != robot.n:
            return np.zeros(robot.n)
        return np.asarray(traj.evaluate_many(np.zeros(1))[0][:, 0], dtype=float)
    q = as_float_array(q_star, "q_star")
    if q.shape != (robot.n,):
        raise ValueError(f"q_star must have shape ({robot.n},), got {q.shape}")
    return q


def _loop_matrix(ctrl: Any, robot: Any, q_star: np.ndarray, Ts: float) -> np.ndarray:
    from ..blocks import base_name
    from ..plant import plant as make_plant

    n = robot.n
    x_p, u_star = equilibrium(robot, q_star)
    plant = make_plant(robot)
    theta_p = plant.block.pack({})
    f_p: Any = plant.block.raw_update
    scale_p = np.maximum(np.abs(x_p), 1e-2)
    A_p = _central_jacobian(lambda x: f_p(0.0, x, u_star, theta_p), x_p, scale_p)
    B_p = _central_jacobian(
        lambda u: f_p(0.0, x_p, np.concatenate([u, u_star[n:]]), theta_p), u_star[:n],
        np.maximum(np.abs(u_star[:n]), 1.0))
    nx = 4 * n
    augmented = np.zeros((nx + n, nx + n))
    augmented[:nx, :nx], augmented[:nx, nx:] = A_p * Ts, B_p * Ts
    zoh = scipy.linalg.expm(augmented)
    Phi, Gamma = zoh[:nx, :nx], zoh[:nx, nx:]

    block = ctrl.block
    theta_c = block.pack(ctrl.params)
    labels = list(block.inputs)
    bases = [base_name(lab) for lab in labels]
    unknown = sorted({b for b in bases if b not in _PLANT_SIGNALS + _REFERENCE_SIGNALS})
    if unknown:
        raise ValueError(f"controller {ctrl.name!r} has inputs {unknown} that a full-state "
                         f"loop does not provide (expected among "
                         f"{_PLANT_SIGNALS + _REFERENCE_SIGNALS})")
    y_star = np.zeros(len(labels))
    plant_rows = np.zeros((len(labels), nx))
    for i, (lab, b) in enumerate(zip(labels, bases, strict=True)):
        j = int(lab.split("[", 1)[1].rstrip("]")) if "[" in lab else 0
        if b in _PLANT_SIGNALS:
            row = _PLANT_SIGNALS.index(b) * n + j
            plant_rows[i, row] = 1.0
            y_star[i] = x_p[row]
        elif b == "qd":
            y_star[i] = q_star[j]
    init = block.info.get("initializer")
    x_c = np.asarray(init(y_star, ctrl.params), dtype=float) if init is not None \
        else np.asarray(block.x0, dtype=float)
    out_u = [k for k, lab in enumerate(block.outputs) if base_name(lab) == "u"]
    g = block.raw_output
    nc = x_c.size
    scale_c = np.maximum(np.abs(x_c), 1e-2)
    scale_y = np.maximum(np.abs(y_star), 1e-2)
    D_c = _central_jacobian(lambda y: np.asarray(g(0.0, x_c, y, theta_c))[out_u], y_star,
                            scale_y) @ plant_rows
    u_at_rest = np.asarray(g(0.0, x_c, y_star, theta_c))[out_u]
    if nc:
        f_c = block.raw_update
        C_c = _central_jacobian(lambda x: np.asarray(g(0.0, x, y_star, theta_c))[out_u], x_c,
                                scale_c)
        A_c = _central_jacobian(lambda x: f_c(0.0, x, y_star, theta_c), x_c, scale_c)
        B_c = _central_jacobian(lambda y: f_c(0.0, x_c, y, theta_c), y_star, scale_y) @ plant_rows
    else:
        C_c, A_c, B_c = np.zeros((n, 0)), np.zeros((0, 0)), np.zeros((0, nx))
    tolerance = 1e-6 * max(1.0, float(np.abs(u_star).max()))
    if not np.allclose(u_at_rest, u_star[:n], rtol=1e-6, atol=tolerance):
        warnings.warn(
            f"controller {ctrl.name!r} does not hold the plant at rest on q* (its torque "
            f"{u_at_rest} against the {u_star[:n]} gravity needs): the loop is linearised "
            "about a point that is not its equilibrium", SamplingPeriodWarning, stacklevel=3)
    top = np.hstack([Phi + Gamma @ D_c, Gamma @ C_c])
    bottom = np.hstack([B_c, A_c])
    return np.vstack([top, bottom])


#: Eigenvalues this close to one are neutral modes (see :func:`spectral_radius`).
NEUTRAL_TOLERANCE = 1e-9


def spectral_radius(matrix: Any) -> tuple[float, int]:
    """Largest ``|lambda|`` of the non-neutral modes, and the number of neutral ones.

    An adaptive controller has neutral modes, eigenvalues at exactly one:
    the RBF weights of (35) have ``n m`` entries, but the torque sees only
    the ``n`` outputs ``W^T phi``, so the other directions of ``W`` change
    nothing and stay where they are.  They neither grow nor decay, and
    they say nothing about the sampling period; modes with ``|lambda - 1|
    <= NEUTRAL_TOLERANCE`` are therefore counted apart.

    Parameters
    ----------
    matrix : array_like, shape (m, m)
        A discrete-time system matrix.

    Returns
    -------
    radius : float
        ``max |lambda|`` over the other modes (0 if none).
    neutral : int
        Number of neutral modes.
    """
    A = np.asarray(matrix, dtype=float)
    if A.size == 0:
        return 0.0, 0
    lam = np.linalg.eigvals(A)
    neutral = np.abs(lam - 1.0) <= NEUTRAL_TOLERANCE
    rest = np.abs(lam[~neutral])
    return (float(rest.max()) if rest.size else 0.0), int(neutral.sum())


def _spectral_radius(matrix: np.ndarray) -> float:
    return spectral_radius(matrix)[0]


def sampling_limit(
    controller: Any, *, robot: Any = None, q_star: Any = None, params: Any = None,
    Ts_min: float = 1e-6, Ts_max: float = 0.1, points: int = 41, rtol: float = 1e-3,
) -> SamplingLimit:
    """The largest sampling period at which the linearised sampled loop is stable.

    Parameters
    ----------
    controller : KernelSystem
        A controller made by an fjctl factory (its gains and options are
        those analysed; see :func:`sampled_loop_matrix`).
    robot : FlexibleJointRobot, optional
        The plant's robot (default the controller's).
    q_star : array_like, optional
        Operating point (default trajectory (74) at ``t = 0``).
    params : dict, optional
        Parameter overrides of the controller.
    Ts_min, Ts_max : float
        Range of periods scanned (s), logarithmically.
    points : int
        Grid points of the scan.
    rtol : float
        Relative accuracy of the bisection.

    Returns
    -------
    SamplingLimit

    Raises
    ------
    ValueError
        For a bad range or grid.
    TypeError
        For a controller not made by an fjctl factory.
    """
    lo_end, hi_end = as_period(Ts_min, "Ts_min"), as_period(Ts_max, "Ts_max")
    if not 0 < lo_end < hi_end:
        raise ValueError(f"need 0 < Ts_min < Ts_max, got Ts_min={Ts_min!r}, Ts_max={Ts_max!r}")
    if not isinstance(points, (int, np.integer)) or points < 2:
        raise ValueError(f"points must be an integer >= 2, got {points!r}")
    robot = _robot_of(controller) if robot is None else robot
    q = _operating_point(robot, q_star)

    def rho(Ts: float) -> float:
        return _spectral_radius(sampled_loop_matrix(controller, Ts, robot=robot, q_star=q,
                                                    params=params))

    periods = np.geomspace(lo_end, hi_end, int(points))
    radii = np.array([rho(float(T)) for T in periods])
    if radii[0] >= 1.0:
        # unstable at rest even at the shortest period: so is the continuous
        # loop, linearised (a plant far from the controller's model, say);
        # no period makes it stable
        return SamplingLimit(0.0, float(radii[0]), periods, radii, q, controller.name)
    unstable = np.nonzero(radii >= 1.0)[0]
    if unstable.size == 0:
        return SamplingLimit(math.inf, float(radii[-1]), periods, radii, q, controller.name)
    hi = float(periods[unstable[0]])
    lo = float(periods[unstable[0] - 1])
    rho_lo = float(radii[unstable[0] - 1])
    while hi - lo > rtol * lo:
        mid = math.sqrt(lo * hi)
        r = rho(mid)
        if r < 1.0:
            lo, rho_lo = mid, r
        else:
            hi = mid
    return SamplingLimit(lo, rho_lo, periods, radii, q, controller.name)


def check_sampling_period(controller: Any, Ts: float, *, robot: Any = None,
                          params: Any = None) -> float | None:
    """Warn if the loop of ``controller`` sampled at ``Ts`` is unstable when linearised.

    The check :func:`fjctl.closed_loop` makes for ``dt=Ts``: one spectral
    radius at ``Ts``, and the limit only when it is exceeded.

    Parameters
    ----------
    controller : KernelSystem
        An fjctl controller; others are not checked (None is returned).
    Ts : float
        Sampling period (s).
    robot : FlexibleJointRobot, optional
        The plant's robot.
    params : dict, optional
        Parameter overrides of the controller.

    Returns
    -------
    float or None
        The spectral radius at ``Ts`` (None when not checked).

    Warns
    -----
    SamplingPeriodWarning
        When the spectral radius is at least one, with the largest stable
        period.
    """
    if not _analysable(controller):
        return None
    rho = _spectral_radius(sampled_loop_matrix(controller, Ts, robot=robot, params=params))
    if rho >= 1.0:
        found = sampling_limit(controller, robot=robot, params=params,
                               Ts_max=max(10 * Ts, 1e-3))
        where = f"the largest stable period is about {found.Ts_max * 1e3:.3g} ms" \
            if found.Ts_max > 0 else found.summary()
        warnings.warn(
            f"the sampled loop of {controller.name!r} at Ts = {Ts * 1e3:.4g} ms is unstable "
            f"when linearised at rest (spectral radius {rho:.4g} >= 1); {where} "
            "(fjctl.digital.stability.sampling_limit)", SamplingPeriodWarning, stacklevel=3)
    return rho
