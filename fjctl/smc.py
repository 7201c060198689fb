r"""Singularly perturbed sliding-mode controllers, Sections 3 and 4.

Three python-control blocks:

* :func:`slow_smc` -- the slow (rigid-body) controller (22), or (36) with
  RBF compensation: ``e = q_d - q`` (18), ``s_s = A_s e + de`` (19),

  .. math::

      u_s = (M + J)[\epsilon_s \mathrm{sat}(s_s) + B_s s_s + A_s \dot e + \ddot q_d]
            + C \dot q + G + (M + J)\hat\delta_s ;

* :func:`fast_smc` -- the fast (elastic) controller (27), or (37) with RBF
  compensation: ``eta = Z - h_s`` (13), ``s_f = A_f eta + deta`` (23),

  .. math::

      u_f = \epsilon' \mathrm{sat}(s_f) + K_p \eta + K_d \dot\eta + J\mu\hat\delta_f ;

* :func:`smc_controller` -- the composite controller ``u = u_s + u_f`` (8) as
  one block: with ``rbf=True`` the paper's "SMC+RBF", with ``rbf=False`` its
  plain "SMC".

All three evaluate the *nominal* model: ``M``, ``C``, ``G``, ``K``, ``J`` of the
robot given to the factory are block parameters (``<name>.p``, ``.K``, ``.J``,
``.scale``), while the plant block carries its own (perturbed) copy.

The rate of the fast variable
-----------------------------
``deta = dZ - dh_s/dt`` needs the time derivative of the slow manifold
``h_s`` (11), which contains ``du_s/dt`` and hence the link jerk; the paper
does not say how it is obtained.  Two choices (``deta=``):

``"filtered"`` (default)
    A first-order filtered derivative: a state ``w`` (labels ``hs_filt[i]``)
    with ``dw/dt = (h_s - w) / tau`` and ``dh_s/dt ~= (h_s - w) / tau``
    (``tau = 1 ms`` by default), exact up to a lag ``tau``, far below the
    slow time scale.  Start it at ``w(0) = h_s(0)`` with
    :func:`initial_state`; from ``w(0) = 0`` the first milliseconds see
    ``dh_s/dt ~= h_s(0) / tau``, a large start-up torque spike.
``"dZ"``
    ``deta ~= dZ = K (dq - dtheta)``, neglecting ``dh_s/dt``: the classical
    composite-control simplification (fast feedback on the joint velocity
    difference), stateless and cheap.  It relies on the fast transient of
    ``Z``, whose rate scales with ``K``, dominating ``dZ``.  During tracking
    it does not: on the slow manifold ``dZ ~= dh_s/dt ~= -du_s/dt``, so
    ``u_f`` carries a slow torque ``K_d dh_s/dt``, roughly
    ``-K_d d/dt (M ddq + C dq + G)``: a parasitic jerk feedback with a time
    constant of about ``K_d`` seconds.  With the gains of Section 7
    (``K_d = 0.065``) and trajectory (74) that torque is of the order of
    ``u_s`` itself: on the 20 % perturbed arm the steady tracking error of
    plain SMC grows about fivefold against ``"filtered"``, and SMC+RBF loses
    tracking altogether.  The mode is sound when ``K_d`` is of the size (27)
    derives, ``J mu (A_f + B_f)`` (0.0065 for Section 7).

States and signals
------------------
RBF weights are states (``W_s[i,j]``, ``W_f[i,j]``, row-major), starting at
zero unless ``x0`` says otherwise; output functions have no side effects.
Signals are indexed (``q[0]``, ``u_s[1]``), so the blocks wire by name into
:func:`control.interconnect` diagrams with :func:`fjctl.plant.plant` and
:func:`fjctl.reference.reference_system`.

Kernels
-------
As everywhere in fjctl, each block is a pair of kernels ``update(t, x, u,
theta)``, ``output(t, x, u, theta)`` on float64 arrays, the interpreted
twin of the block's C (:mod:`fjctl.ccore.emitters`).  The control-law arithmetic lives in
:mod:`fjctl.laws` (:func:`~fjctl.laws.slow_law`,
:func:`~fjctl.laws.fast_law` and their stages), shared by all three blocks
and by the baselines.  The parameters of each block are declared by
:func:`smc_contract` (:mod:`fjctl.contract`); ``sys.block.info["contract"]``
holds a block's contract, and ``print(contract.describe())`` lists its
parameters in ``theta`` order.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_float_array, as_name, as_positive_vector, as_timebase, check_bool
from .blocks import (
    KernelBlock,
    KernelSystem,
    indexed,
    input_vector,
    interpreted_pair,
    kernel_block_of,
    kernels_from_evaluate,
)
from .contract import (
    MODEL,
    Contract,
    States,
    block_factory,
    combine,
    model_args,
    model_dims,
    model_values,
)
from .gains import PAPER_GAINS, PaperGains
from .laws import (
    DERIVATIVE_FILTER,
    FAST_BOUND,
    FAST_GAINS,
    FAST_LEAKAGE,
    FAST_RBF,
    SLOW_BOUND,
    SLOW_GAINS,
    SLOW_LEAKAGE,
    SLOW_RBF,
    fast_law,
    fast_stage,
    robust_adaptation,
    slow_law,
    slow_stage,
)
from .rbf import RBFConfig, RobustAdaptation
from .robot import FlexibleJointRobot
from .saturation import saturation_code

__all__ = [
    "DETA_MODES",
    "fast_law",
    "fast_smc",
    "initial_state",
    "input_vector",
    "slow_law",
    "slow_smc",
    "smc_contract",
    "smc_controller",
]


FloatArray = NDArray[np.float64]

#: Ways of obtaining ``deta`` for (23), (27); see the module notes.
DETA_MODES: tuple[str, ...] = ("dZ", "filtered")

_SLOW_INPUTS = ("qd", "dqd", "ddqd", "q", "dq")
_FAST_INPUTS = ("q", "dq", "theta", "dtheta", "u_s")
_SMC_INPUTS = ("qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta")

_SLOW_WEIGHTS = States("W_s", "slow RBF weights W_s, (35), row-major", ("n", "m_s"))
_FAST_WEIGHTS = States("W_f", "fast RBF weights W_f, (35), row-major", ("n", "m_f"))
_FILTER_STATES = States("hs_filt", "filtered h_s (11) of the dh_s/dt estimate")


# -- declarations ----------------------------------------------------------------------


def smc_contract(
    block_type: str,
    *,
    rbf: bool,
    filtered: bool = False,
    bounded_s: bool = False,
    bounded_f: bool = False,
) -> Contract:
    """The declared parameters and states of a sliding-mode controller block.

    Parameters
    ----------
    block_type : {"slow_smc", "fast_smc", "smc"}
        The slow law (22)/(36), the fast law (27)/(37), or both (8).
    rbf : bool
        With the RBF networks (33)-(35) and their leakage rates.
    filtered : bool
        The ``"filtered"`` ``deta`` mode (a fast law's derivative filter).
    bounded_s, bounded_f : bool
        A weight bound (projection) on the slow / fast network.

    Returns
    -------
    Contract
        :data:`fjctl.contract.MODEL` first, then the gains of each law,
        then the optional groups (their positions do not shift the fixed
        ones).

    Examples
    --------
    >>> from fjctl.smc import smc_contract
    >>> c = smc_contract("smc", rbf=False, filtered=True)
    >>> c.keys[:6], c.index("K_d"), c.index("tau_f")
    (('p', 'K', 'J', 'scale', 'A_s', 'B_s'), 11, 13)
    """
    if block_type not in ("slow_smc", "fast_smc", "smc"):
        raise ValueError(f"block_type must be 'slow_smc', 'fast_smc' or 'smc', got {block_type!r}")
    slow, fast = block_type != "fast_smc", block_type != "slow_smc"
    filtered = fast and filtered

    def only(flag: bool, group: Any) -> Any:
        return group if flag else None

    return combine(
        block_type,
        MODEL,
        only(slow, SLOW_GAINS),
        only(fast, FAST_GAINS),
        only(slow and rbf, SLOW_RBF),
        only(fast and rbf, FAST_RBF),
        only(filtered, DERIVATIVE_FILTER),
        only(slow and rbf, SLOW_LEAKAGE),
        only(slow and rbf and bounded_s, SLOW_BOUND),
        only(fast and rbf, FAST_LEAKAGE),
        only(fast and rbf and bounded_f, FAST_BOUND),
        states=(only(slow and rbf, _SLOW_WEIGHTS), only(fast and rbf, _FAST_WEIGHTS),
                only(filtered, _FILTER_STATES)),
    )


# -- kernel factories ------------------------------------------------------------------


def _slow_kernels(rk: Any, kind: int, contract: Contract) -> tuple[Any, Any, Any]:
    slow = slow_stage(rk, kind)
    named = contract.named
    def evaluate(t, x, u, theta):
        P = named(theta)
        n = P.J.shape[0]
        u_s, s_s, comp, e, dw = slow(
            x, u[:n], u[n : 2 * n], u[2 * n : 3 * n], u[3 * n : 4 * n], u[4 * n :], P,
        )
        return robust_adaptation(P, "s", dw, x, s_s), np.concatenate((u_s, s_s, comp, e))

    return kernels_from_evaluate(evaluate)


def _fast_kernels(rk: Any, kind: int, contract: Contract) -> tuple[Any, Any, Any]:
    fast = fast_stage(rk, kind)
    named = contract.named
    nodes = _nodes(contract, "T_f")
    def evaluate(t, x, u, theta):
        P = named(theta)
        n = P.K.shape[0]
        nw = n * nodes(P)
        u_f, s_f, eta, comp, d_weights, dw = fast(
            x[:nw], x[nw:], u[:n], u[n : 2 * n], u[2 * n : 3 * n], u[3 * n : 4 * n], u[4 * n :],
            P,
        )
        d_weights = robust_adaptation(P, "f", d_weights, x[:nw], s_f)
        return np.concatenate((d_weights, dw)), np.concatenate((u_f, s_f, eta, comp))

    return kernels_from_evaluate(evaluate)


def _smc_kernels(rk: Any, kind: int, contract: Contract,
                 feedforward: bool = False) -> tuple[Any, Any, Any]:
    slow, fast = slow_stage(rk, kind), fast_stage(rk, kind)
    named = contract.named
    slow_nodes, fast_nodes = _nodes(contract, "T_s"), _nodes(contract, "T_f")
    def evaluate(t, x, u, theta):
        P = named(theta)
        n = P.K.shape[0]
        n_s, n_f = n * slow_nodes(P), n * fast_nodes(P)
        q, dq = u[3 * n : 4 * n], u[4 * n : 5 * n]
        u_s, s_s, comp_s, e, dw_s = slow(
            x[:n_s], u[:n], u[n : 2 * n], u[2 * n : 3 * n], q, dq, P,
        )
        # The feed-forward: the estimated link torque d_hat is cancelled by the
        # slow torque, and moves the slow manifold h_s (11) by d_hat.
        d_hat = u[7 * n : 8 * n] if feedforward else None
        # h_s (11) is evaluated at the full slow torque, RBF term included.
        u_f, s_f, eta, comp_f, dw_f, dw = fast(
            x[n_s : n_s + n_f], x[n_s + n_f :], q, dq, u[5 * n : 6 * n], u[6 * n : 7 * n], u_s,
            P, d_hat,
        )
        if d_hat is not None:
            u_s = u_s - d_hat
        dw_s = robust_adaptation(P, "s", dw_s, x[:n_s], s_s)
        dw_f = robust_adaptation(P, "f", dw_f, x[n_s : n_s + n_f], s_f)
        return (
            np.concatenate((dw_s, dw_f, dw)),
            np.concatenate((u_s + u_f, u_s, u_f, s_s, s_f, eta, comp_s, comp_f, e)),
        )

    return kernels_from_evaluate(evaluate)


def _nodes(contract: Contract, centres: str) -> Callable[[Any], int]:
    """Nodes per joint of the network whose centres are ``centres`` (0 if it has none)."""
    if centres not in contract:
        return lambda P: 0
    return lambda P: int(getattr(P, centres).shape[1])


_KERNELS: dict[str, Callable[[Any, int, Contract], tuple[Any, Any, Any]]] = {
    "slow_smc": _slow_kernels,
    "fast_smc": _fast_kernels,
    "smc": _smc_kernels,
}


# -- validation helpers ----------------------------------------------------------------


def _check_robot(robot: Any) -> FlexibleJointRobot:
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    return robot


def _check_rbf(rbf: Any) -> RBFConfig | None:
    if rbf is not None and not isinstance(rbf, RBFConfig):
        raise TypeError(f"rbf must be None or an RBFConfig, got {type(rbf).__name__}")
    return rbf


def _check_deta(deta: Any) -> bool:
    """True for the filtered mode."""
    if deta not in DETA_MODES:
        raise ValueError(f"deta must be one of {', '.join(map(repr, DETA_MODES))}, got {deta!r}")
    return bool(deta == "filtered")


def _rbf_values(rbf: RBFConfig, n: int, suffix: str) -> dict[str, Any]:
    return {
        f"T_{suffix}": np.array(rbf.centres),
        f"U_{suffix}": rbf.width_vector(n),
        f"gamma_{suffix}": rbf.gain_vector(n),
    }


def _check_adaptation(adaptation: Any, name: str, use_rbf: bool) -> RobustAdaptation:
    """``adaptation`` validated (None: the paper's law (35))."""
    if adaptation is None:
        return RobustAdaptation()
    if not isinstance(adaptation, RobustAdaptation):
        raise TypeError(
            f"{name} must be None or a fjctl.rbf.RobustAdaptation, got {type(adaptation).__name__}"
        )
    if adaptation.active and not use_rbf:
        raise ValueError(
            f"{name} modifies the RBF adaptation law, but the block has no RBF network"
        )
    return adaptation


def _adaptation_values(adaptation: RobustAdaptation, n: int, suffix: str) -> dict[str, Any]:
    """Values of ``sigma_<suffix>``, ``sigma_e_<suffix>`` (and ``W_max_<suffix>``)."""
    return {f"{key}_{suffix}": value for key, value in adaptation.vectors(n).items()}


def _initial(x0: Any, states: list[str]) -> FloatArray:
    x = np.zeros(len(states)) if x0 is None else as_float_array(x0, "x0", finite=False)
    if x.shape != (len(states),) or not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be finite with shape ({len(states)},), got shape {x.shape}")
    return x


def _build(
    robot: FlexibleJointRobot,
    contract: Contract,
    values: dict[str, Any],
    *,
    dims: dict[str, int],
    name: str,
    kind: int,
    key: tuple[Any, ...],
    inputs: tuple[str, ...],
    outputs: tuple[str, ...],
    x0: Any,
    info: dict[str, Any],
    feedforward: bool = False,
) -> KernelSystem:
    """Assemble a controller block (the factories differ only in these pieces)."""
    as_name(name, "name")
    n = robot.n
    dims = {**model_dims(robot), **dims}
    params = contract.values(dims, **model_values(robot), **values)
    states = contract.state_labels(dims)
    make = _KERNELS[contract.block_type]

    def factory(rk: Any) -> tuple[Any, Any, Any]:
        if feedforward:
            return _smc_kernels(rk, kind, contract, feedforward=True)
        return make(rk, kind, contract)

    update, output = interpreted_pair(key, lambda: factory(robot.kernels())[:2])
    block = KernelBlock(
        name=name,
        states=states,
        inputs=[lab for base in inputs for lab in indexed(base, n)],
        outputs=[lab for base in outputs for lab in indexed(base, n)],
        update=update if states else None,
        output=output,
        params=params,
        feedthrough=True,
        kernel_key=key,
        x0=_initial(x0, states),
        validators=contract.validators(name),
        info={"robot": robot, "contract": contract, "kernels": factory,
              # for the digital controller built on this block (fjctl.digital)
              "smc_initial_state": initial_state, **info},
    )
    sys = KernelSystem(block)
    if info.get("deta") == "filtered":
        # The filter's natural start depends on the inputs at t = 0 (and on
        # the gains a simulation overrides); diagram builders
        # (fjctl.closedloop.closed_loop_x0) call this hook.
        def initializer(u0: Any, params: Mapping[str, Any] | None = None) -> FloatArray:
            return initial_state(sys, u0, params=params)

        block.info["initializer"] = initializer
    return sys


# -- public factories ------------------------------------------------------------------


@block_factory
def slow_smc(
    robot: FlexibleJointRobot,
    *,
    A_s: ArrayLike,
    B_s: ArrayLike,
    eps_s: ArrayLike,
    saturation: str = "atan",
    saturation_factor: ArrayLike = 1.0,
    rbf: RBFConfig | None = None,
    adaptation: RobustAdaptation | None = None,
    name: str = "slow_smc",
    x0: ArrayLike | None = None,
) -> KernelSystem:
    """Slow sliding-mode controller (22), or (36) with RBF compensation.

    ``e = q_d - q`` (18), ``s_s = A_s e + de`` (19) and

    ``u_s = (M + J)[eps_s sat(s_s) + B_s s_s + A_s de + ddq_d] + C dq + G
    + (M + J) delta_hat_s``,

    which imposes the reaching law (21) on the rigid model (12); with RBF the
    network (33)-(35) on ``E_i = [e_i, de_i]`` supplies ``delta_hat_s``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot (its ``M``, ``C``, ``G``, ``J`` become parameters).
    A_s, B_s, eps_s : float or array_like, shape (n,)
        Positive diagonals of the surface (19) and reaching-law (21) gains.
    saturation : str
        Saturation function of (21), one of
        :data:`fjctl.saturation.SATURATION_KINDS`.
    saturation_factor : float or array_like, shape (n,)
        Positive saturation factor(s).
    rbf : RBFConfig, optional
        RBF network (36), e.g. ``RBFConfig.paper_slow()``; none by default.
    adaptation : RobustAdaptation, optional
        Robust modification of the weight law (35) (sigma-, e-modification,
        projection; beyond the paper).  None (default): the paper's law.
    name : str
        Block name (prefix of parameter keys).
    x0 : array_like, optional
        Natural initial state (the weights ``W_s``); zeros by default.

    Returns
    -------
    KernelSystem
        Inputs ``qd[i], dqd[i], ddqd[i], q[i], dq[i]``; outputs ``u_s[i]``,
        ``s_s[i]``, ``rbf_s[i]`` (the compensation ``(M + J) delta_hat_s``,
        zero without RBF), ``e[i]``; states ``W_s[i,j]`` with RBF (none
        without).  Parameters ``<name>.p, .K, .J, .scale`` (nominal model),
        ``.A_s, .B_s, .eps_s, .sat_factor_s`` and, with RBF,
        ``.T_s`` (shape (2, m)), ``.U_s``, ``.gamma_s``, ``.sigma_s``,
        ``.sigma_e_s`` (zero unless ``adaptation`` says otherwise) and, with
        a weight bound, ``.W_max_s``.

    Raises
    ------
    TypeError
        If ``robot`` is not a FlexibleJointRobot, ``rbf`` not an RBFConfig or
        ``adaptation`` not a RobustAdaptation.
    ValueError
        For a non-positive, non-finite or wrongly shaped gain (named), an
        unknown saturation name (the valid names are listed), a bad ``x0``,
        or an active ``adaptation`` without ``rbf``.
    """
    robot = _check_robot(robot)
    rbf = _check_rbf(rbf)
    kind = saturation_code(saturation)
    n, use_rbf = robot.n, rbf is not None
    robust = _check_adaptation(adaptation, "adaptation", use_rbf)
    bounded = robust.bounded  # _check_adaptation refuses a bound without RBF
    values: dict[str, Any] = {"A_s": A_s, "B_s": B_s, "eps_s": eps_s,
                              "sat_factor_s": saturation_factor}
    if rbf is not None:
        values.update(_rbf_values(rbf, n, "s"))
        values.update(_adaptation_values(robust, n, "s"))
    return _build(
        robot,
        smc_contract("slow_smc", rbf=use_rbf, bounded_s=bounded),
        values,
        dims={"m_s": rbf.nodes if rbf is not None else 0},
        name=name,
        kind=kind,
        key=("slow_smc", robot.module.__name__, kind, use_rbf, bounded),
        inputs=_SLOW_INPUTS,
        outputs=("u_s", "s_s", "rbf_s", "e"),
        x0=x0,
        info={"controller": "slow_smc", "rbf": use_rbf, "deta": None, "saturation": saturation,
              "adaptation_s": robust},
    )


@block_factory
def fast_smc(
    robot: FlexibleJointRobot,
    *,
    A_f: ArrayLike,
    B_f: ArrayLike,
    eps_prime: ArrayLike,
    K_p: ArrayLike,
    K_d: ArrayLike,
    saturation: str = "atan",
    saturation_factor: ArrayLike = 1.0,
    rbf: RBFConfig | None = None,
    adaptation: RobustAdaptation | None = None,
    deta: str = "filtered",
    filter_time_constant: ArrayLike = 1.0e-3,
    name: str = "fast_smc",
    x0: ArrayLike | None = None,
) -> KernelSystem:
    """Fast sliding-mode controller (27), or (37) with RBF compensation.

    ``Z = K (q - theta)`` (3), ``eta = Z - h_s`` (13) with ``h_s`` of (11) at
    the slow torque ``u_s`` (an input), ``s_f = A_f eta + deta`` (23) and

    ``u_f = eps' sat(s_f) + K_p eta + K_d deta + J mu delta_hat_f``

    with ``mu = K^-1``; with RBF the network (33)-(35) on
    ``E_i = [eta_i, deta_i]`` supplies ``delta_hat_f``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot.
    A_f : float or array_like, shape (n,)
        Positive diagonal of the fast surface gain (23).
    B_f : float or array_like, shape (n,)
        Positive diagonal of the fast reaching-law gain (25).  (27) does not
        use it (the paper folds it into ``K_p``, ``K_d``); it is validated and
        kept in ``sys.block.info["B_f"]`` for the stability conditions.
    eps_prime, K_p, K_d : float or array_like, shape (n,)
        Positive diagonals of ``eps'``, ``K_p``, ``K_d`` of (27).
    saturation : str
        Saturation function of (25).
    saturation_factor : float or array_like, shape (n,)
        Positive saturation factor(s).
    rbf : RBFConfig, optional
        RBF network (37), e.g. ``RBFConfig.paper_fast()``; none by default.
    adaptation : RobustAdaptation, optional
        Robust modification of the weight law (35), driven by ``s_f``
        (beyond the paper).  None (default): the paper's law.
    deta : {"dZ", "filtered"}
        How ``deta = dZ - dh_s/dt`` is obtained (see the module notes);
        default ``"filtered"``.
    filter_time_constant : float or array_like, shape (n,)
        ``tau`` of the ``"filtered"`` mode (s).
    name : str
        Block name.
    x0 : array_like, optional
        Natural initial state ``[W_f, hs_filt]``; zeros by default.  In the
        filtered mode use :func:`initial_state` to start at ``w = h_s(0)``.

    Returns
    -------
    KernelSystem
        Inputs ``q[i], dq[i], theta[i], dtheta[i], u_s[i]``; outputs
        ``u_f[i], s_f[i], eta[i], rbf_f[i]`` (``rbf_f`` is ``J mu
        delta_hat_f``); states ``W_f[i,j]`` (RBF) then ``hs_filt[i]``
        (filtered mode).  Parameters ``<name>.p, .K, .J, .scale``, ``.A_f,
        .eps_prime, .K_p, .K_d, .sat_factor_f``, with RBF ``.T_f, .U_f,
        .gamma_f``, in the filtered mode ``.tau_f``, with RBF ``.sigma_f,
        .sigma_e_f`` and, with a weight bound, ``.W_max_f``.

    Raises
    ------
    TypeError
        If ``robot``, ``rbf`` or ``adaptation`` has the wrong type.
    ValueError
        For an invalid gain (named), saturation name, ``deta`` mode or
        ``x0``, or an active ``adaptation`` without ``rbf``.

    Notes
    -----
    In the ``"dZ"`` mode the neglected ``dh_s/dt`` is not small against the
    *slow* part of ``dZ``: on the slow manifold ``dZ ~= dh_s/dt``, so ``u_f``
    carries ``K_d dh_s/dt``, a slow torque that a large ``K_d`` makes
    comparable to ``u_s`` (see the module notes).  The ``"filtered"`` mode
    removes it.
    """
    robot = _check_robot(robot)
    rbf = _check_rbf(rbf)
    kind = saturation_code(saturation)
    filtered = _check_deta(deta)
    n, use_rbf = robot.n, rbf is not None
    robust = _check_adaptation(adaptation, "adaptation", use_rbf)
    bounded = robust.bounded  # _check_adaptation refuses a bound without RBF
    b_f = as_positive_vector(B_f, n, "B_f")
    values: dict[str, Any] = {"A_f": A_f, "eps_prime": eps_prime, "K_p": K_p, "K_d": K_d,
                              "sat_factor_f": saturation_factor}
    if rbf is not None:
        values.update(_rbf_values(rbf, n, "f"))
        values.update(_adaptation_values(robust, n, "f"))
    if filtered:
        values["tau_f"] = filter_time_constant
    return _build(
        robot,
        smc_contract("fast_smc", rbf=use_rbf, filtered=filtered, bounded_f=bounded),
        values,
        dims={"m_f": rbf.nodes if rbf is not None else 0},
        name=name,
        kind=kind,
        key=("fast_smc", robot.module.__name__, kind, use_rbf, filtered, bounded),
        inputs=_FAST_INPUTS,
        outputs=("u_f", "s_f", "eta", "rbf_f"),
        x0=x0,
        info={"controller": "fast_smc", "rbf": use_rbf, "deta": deta, "B_f": b_f,
              "saturation": saturation, "adaptation_f": robust},
    )


@block_factory
def smc_controller(
    robot: FlexibleJointRobot,
    gains: PaperGains = PAPER_GAINS,
    *,
    rbf: bool = True,
    adaptation_s: RobustAdaptation | None = None,
    adaptation_f: RobustAdaptation | None = None,
    deta: str = "filtered",
    saturation: str | None = None,
    filter_time_constant: ArrayLike = 1.0e-3,
    name: str = "smc",
    x0: ArrayLike | None = None,
    dt: float = 0.0,
    delay: bool = False,
    quantisation: ArrayLike | None = None,
    disturbance_feedforward: bool = False,
    **overrides: Any,
) -> KernelSystem:
    """The composite controller ``u = u_s + u_f`` (8) with (36) and (37), one block.

    With ``rbf=True`` this is the paper's "SMC+RBF", with ``rbf=False`` its
    "SMC" ((22) and (27)).  The slow torque is computed first; ``h_s`` (11)
    of the fast law is evaluated at that torque, RBF term included.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot.
    gains : PaperGains
        Gains; default :data:`fjctl.gains.PAPER_GAINS` (Section 7).
    rbf : bool
        Include the RBF networks (slow: ``centres, U, gamma_s``; fast:
        ``centres, U, gamma_f`` of ``gains``).
    adaptation_s, adaptation_f : RobustAdaptation, optional
        Robust modifications of the slow and fast weight laws (35) (sigma-,
        e-modification, projection; beyond the paper, see
        :class:`fjctl.rbf.RobustAdaptation`).  None (default): the paper's
        law.  The leakage rates are parameters (``smc.sigma_s``,
        ``smc.sigma_e_s``, ``smc.sigma_f``, ``smc.sigma_e_f``, zero by
        default), so ``params=`` overrides switch them on in a block built
        without them; a weight bound (``smc.W_max_s``, ``smc.W_max_f``)
        exists only in a block built with one.
    deta : {"dZ", "filtered"}
        How ``deta`` is obtained (see the module notes); default ``"filtered"``.
    saturation : str, optional
        Saturation function of (21) and (25); default ``gains.saturation``.
    filter_time_constant : float or array_like, shape (n,)
        ``tau`` of the ``"filtered"`` mode (s).
    name : str
        Block name (prefix of parameter keys, e.g. ``"smc.eps_s"``).
    x0 : array_like, optional
        Natural initial state ``[W_s, W_f, hs_filt]``; zeros by default (see
        :func:`initial_state`).
    dt : float
        Timebase: ``0`` (default) for the continuous controller; a sampling
        period ``Ts > 0`` (s) for the digital one, a discrete-time block
        that evaluates the laws once per period from the sampled signals
        and advances ``W_s``, ``W_f`` (forward Euler of (35)) and the
        ``dh_s/dt`` filter (exact ZOH) to the next sample (see
        :mod:`fjctl.digital.controllers`).
    delay : bool or int
        With ``dt > 0``: a one-sample computational delay (the torque
        computed at ``t_k`` is applied at ``t_{k+1}``; no feedthrough), or
        a delay of that many samples.
    quantisation : float or array_like, shape (n,), optional
        With ``dt > 0``: encoder resolution of the measured ``q`` and
        ``theta`` in rad per count (``2 pi / 2^N`` for a ``2^N``-count
        encoder), the parameter ``<name>.resolution``; None: none.
    disturbance_feedforward : bool
        Beyond the paper: use an estimated link-side torque ``d_hat`` (the
        disturbance state of :func:`fjctl.ekf.ekf` with
        ``disturbance=True``, an input ``d_hat[i]``) as a feed-forward.
        With ``M ddq + C dq + G + Z = d`` in (1), the slow torque becomes
        ``u_s = u_s(22) - d_hat`` and the fast law's slow manifold ``h_s``
        (11) is the one under the link torque ``d_hat``, ``h_s(u_s(22)) +
        d_hat`` (so ``eta`` (13) has no offset from ``d``).  Default False:
        the paper's law (8), unchanged.

    **overrides
        Fields of :class:`~fjctl.gains.PaperGains` to change, e.g.
        ``eps_s=40.0``.

    Returns
    -------
    KernelSystem
        Inputs ``qd[i], dqd[i], ddqd[i], q[i], dq[i], theta[i], dtheta[i]``
        (then ``d_hat[i]`` with ``disturbance_feedforward``);
        outputs ``u[i], u_s[i], u_f[i], s_s[i], s_f[i], eta[i], rbf_s[i],
        rbf_f[i], e[i]``; states ``W_s[i,j]``, ``W_f[i,j]`` (with RBF) and
        ``hs_filt[i]`` (filtered mode).  Parameters: those of
        :func:`slow_smc` and :func:`fast_smc` under one prefix (``B_f`` is
        not one; see :func:`fast_smc`).

    Raises
    ------
    TypeError
        For a wrong ``robot``, ``gains`` or ``adaptation_s`` /
        ``adaptation_f`` type, or an unknown override.
    ValueError
        For invalid gains, saturation name, ``deta`` mode or ``x0``, or an
        active adaptation option with ``rbf=False``.

    Notes
    -----
    In the default ``"filtered"`` mode, start the simulation from
    :func:`initial_state` (filter on the slow manifold) rather than from
    ``sys.x0``, which has ``hs_filt = 0``; the block declares it as
    ``sys.block.info["initializer"](u0, params=None)``, which
    :func:`fjctl.closedloop.closed_loop_x0` applies.  Pass the simulation's
    parameter overrides: ``h_s(0)`` depends on the gains through ``u_s``.

    Examples
    --------
    >>> import fjctl
    >>> from fjctl.smc import smc_controller, initial_state
    >>> robot = fjctl.models.paper_two_link()
    >>> ctrl = smc_controller(robot)                      # SMC+RBF, Section 7 gains
    >>> plain = smc_controller(robot, rbf=False, eps_s=40.0, name="smc40")
    >>> ctrl.params["smc.eps_s"]
    array([10., 10.])
    >>> x0 = initial_state(ctrl, {"qd": 0.1, "dqd": 0.0, "ddqd": 0.0, "q": 0.0,
    ...                           "dq": 0.0, "theta": 0.0, "dtheta": 0.0})
    >>> x0.shape
    (22,)
    """
    robot = _check_robot(robot)
    if not isinstance(gains, PaperGains):
        raise TypeError(f"gains must be a PaperGains, got {type(gains).__name__}")
    # imported here: the digital package builds on this module's blocks
    from .digital.controllers import check_delay, discrete_controller

    dt = float(as_timebase(dt, "dt"))
    if dt or check_delay(delay) or quantisation is not None:
        # the digital controller: the continuous block's declaration, sampled
        cont = smc_controller(
            robot, gains, rbf=rbf, adaptation_s=adaptation_s, adaptation_f=adaptation_f,
            deta=deta, saturation=saturation, filter_time_constant=filter_time_constant,
            name=name, x0=x0, disturbance_feedforward=disturbance_feedforward, **overrides)
        return discrete_controller(cont, cont.block.info["kernels"], dt=dt, delay=delay,
                                   quantisation=quantisation)
    if saturation is not None:
        overrides["saturation"] = saturation
    gains = gains.replace(**overrides) if overrides else gains
    kind = saturation_code(gains.saturation)
    filtered = _check_deta(deta)
    n, use_rbf = robot.n, check_bool(rbf, "rbf")
    feedforward = check_bool(disturbance_feedforward, "disturbance_feedforward")
    robust_s = _check_adaptation(adaptation_s, "adaptation_s", use_rbf)
    robust_f = _check_adaptation(adaptation_f, "adaptation_f", use_rbf)
    bounded_s, bounded_f = robust_s.bounded, robust_f.bounded
    # Each declared gain's argument names its PaperGains field (or it takes its default).
    values: dict[str, Any] = gains.declared_values(SLOW_GAINS + FAST_GAINS, n)
    dims = {"m_s": 0, "m_f": 0}
    if use_rbf:
        slow_rbf, fast_rbf = gains.slow_rbf(), gains.fast_rbf()
        values.update(_rbf_values(slow_rbf, n, "s"))
        values.update(_rbf_values(fast_rbf, n, "f"))
        values.update(_adaptation_values(robust_s, n, "s"))
        values.update(_adaptation_values(robust_f, n, "f"))
        dims = {"m_s": slow_rbf.nodes, "m_f": fast_rbf.nodes}
    if filtered:
        values["tau_f"] = filter_time_constant
    gains.diagonal("B_f", n)  # shape check: B_f is used by the stability conditions
    return _build(
        robot,
        smc_contract("smc", rbf=use_rbf, filtered=filtered, bounded_s=bounded_s,
                     bounded_f=bounded_f),
        values,
        dims=dims,
        name=name,
        kind=kind,
        key=("smc", robot.module.__name__, kind, use_rbf, filtered, bounded_s, bounded_f)
        + (("disturbance_feedforward",) if feedforward else ()),
        inputs=_SMC_INPUTS + (("d_hat",) if feedforward else ()),
        outputs=("u", "u_s", "u_f", "s_s", "s_f", "eta", "rbf_s", "rbf_f", "e"),
        x0=x0,
        info={"controller": "smc", "rbf": use_rbf, "deta": deta, "gains": gains,
              "saturation": gains.saturation, "adaptation_s": robust_s,
              "adaptation_f": robust_f, "disturbance_feedforward": feedforward},
        feedforward=feedforward,
    )


# -- initial state -----------------------------------------------------------------------


def _put(x: FloatArray, labels: list[str], base: str, value: Any) -> None:
    idx = [i for i, lab in enumerate(labels) if lab.startswith(f"{base}[")]
    if value is None:
        return
    if not idx:
        raise ValueError(f"the block has no {base} states")
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.shape != (len(idx),) or not np.all(np.isfinite(arr)):
        raise ValueError(f"{base} must be finite with {len(idx)} entries, got {arr.shape}")
    x[idx] = arr


def initial_state(
    sys: KernelSystem,
    inputs: Any,
    *,
    W_s: ArrayLike | None = None,
    W_f: ArrayLike | None = None,
    params: Mapping[str, Any] | None = None,
) -> FloatArray:
    """A controller's initial state with the derivative filter at ``w(0) = h_s(0)``.

    In the ``"filtered"`` mode ``dh_s/dt ~= (h_s - w) / tau``; starting at
    ``w = 0`` would feed ``h_s(0) / tau`` into ``deta`` (a start-up kick).
    This evaluates ``h_s`` (11) at the initial inputs (for
    :func:`smc_controller`, at the slow torque the block itself computes
    with the given ``W_s``).

    Parameters
    ----------
    sys : KernelSystem
        A block from :func:`slow_smc`, :func:`fast_smc` or
        :func:`smc_controller`.
    inputs : array_like or mapping
        The block's inputs at ``t = 0``: a vector in ``sys.input_labels``
        order, or a mapping from signal names to shape-(n,) values, e.g.
        ``{"qd": ..., "dqd": ..., "ddqd": ..., "q": ..., "dq": ...,
        "theta": ..., "dtheta": ...}``.
    W_s, W_f : array_like, shape (n, m), optional
        Initial RBF weights; by default those of ``sys.x0`` (zeros unless the
        factory was given ``x0``).
    params : mapping, optional
        Parameter overrides (prefixed keys) the simulation will use.

    Returns
    -------
    ndarray
        Initial state in ``sys.state_labels`` order.

    Raises
    ------
    TypeError
        If ``sys`` is not one of these controller blocks.
    ValueError
        For inputs or weights of the wrong shape.
    """
    block = kernel_block_of(sys)
    digital = block.info.get("initial_state")
    if digital is not None:  # a discrete controller (fjctl.digital.controllers)
        return np.asarray(digital(inputs, W_s=W_s, W_f=W_f, params=params))
    controller = block.info.get("controller")
    if controller not in ("slow_smc", "fast_smc", "smc"):
        raise TypeError(f"system {block.name!r} is not an fjctl sliding-mode controller")
    robot: FlexibleJointRobot = block.info["robot"]
    n = robot.n
    u = input_vector(sys, inputs, n)
    assert block.x0 is not None
    x = np.array(block.x0, dtype=float)
    _put(x, block.states, "W_s", W_s)
    _put(x, block.states, "W_f", W_f)
    if block.info["deta"] != "filtered":
        return x
    theta = block.pack(params or {})
    if controller == "fast_smc":
        u_s = u[4 * n : 5 * n]
    else:
        u_s = np.asarray(block.output(0.0, x, u, theta))[n : 2 * n]
    q = u[3 * n : 4 * n] if controller == "smc" else u[:n]
    dq = u[4 * n : 5 * n] if controller == "smc" else u[n : 2 * n]
    p, _, j, scale = model_args(theta)
    if block.info.get("disturbance_feedforward"):
        # the output's u_s is u_s(22) - d_hat; h_s is at u_s(22), moved by d_hat
        d_hat = u[7 * n : 8 * n]
        hs = robot.kernels().slow_manifold(q, dq, u_s + d_hat, p, j, scale) + d_hat
    else:
        hs = robot.kernels().slow_manifold(q, dq, u_s, p, j, scale)
    _put(x, block.states, "hs_filt", hs)
    return x
