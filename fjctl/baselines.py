r"""Baseline controllers of the paper's Section 7.3: SMC + DO and SPC + FFC.

The paper compares its SMC + RBF + EKF with two controllers it cites but
does not state.  fjctl builds them from the literature they follow:

SMC + DO
    The paper's SMC ((22), (27); no RBF) with a disturbance observer whose
    estimate ``d_hat`` is subtracted from the slow torque.  The paper's
    reference [38] is not reproduced in its text; fjctl uses the standard
    *generalised-momentum* disturbance observer for robot manipulators
    (A. De Luca and R. Mattone, "Sensorless robot collision detection and
    hybrid force/motion control", ICRA 2005; the same first-order observer
    as the nonlinear disturbance observer of W.-H. Chen, D. J. Ballance,
    P. J. Gawthrop and J. O'Reilly, IEEE Trans. Ind. Electron. 47(4), 2000,
    with a constant gain).  Applied to the slow (rigid) model (28),
    ``(M + J) ddq + C dq + G = u + d`` with momentum ``p = (M + J) dq`` and
    ``dM/dt = C + C^T``:

    .. math::

        \hat d = K_o \left(p - \sigma\right), \qquad
        \dot\sigma = u + C^T \dot q - G + \hat d ,

    so that ``d(d_hat)/dt = K_o (d - d_hat)`` exactly: the estimate follows
    the lumped disturbance (model error and ``d1``) through a first-order
    lag of bandwidth ``K_o`` (rad/s), without acceleration measurements.
    ``u_s = u_s^{(22)} - d_hat``.

SPC + FFC
    Nonlinear feedforward plus linear singular-perturbation control, in the
    style of M. W. Spong, K. Khorasani and P. V. Kokotovic, "An integral
    manifold approach to the feedback control of flexible joint robots",
    IEEE J. Robotics Automation 3(4), 1987 (the paper's [37] follows this
    line): the slow torque is the rigid-model feedforward along the desired
    trajectory plus a linear PD on the link error, the fast torque a damping
    term on the elastic velocity,

    .. math::

        u_s = (M + J)(q_d)\,\ddot q_d + C(q_d, \dot q_d)\dot q_d + G(q_d)
              + K_P e + K_D \dot e, \qquad
        u_f = K_v (\dot q - \dot\theta).

Both are fjctl kernel blocks with the same inputs as
:func:`fjctl.smc.smc_controller`, so :func:`fjctl.closed_loop` takes them
as they are, with or without an estimator.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validate import as_float_array, as_name, as_timebase
from .blocks import (
    KernelBlock,
    KernelSystem,
    indexed,
    interpreted_pair,
    kernels_from_evaluate,
)
from .contract import (
    MODEL,
    Contract,
    Param,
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
    FAST_GAINS,
    FAST_RBF,
    SLOW_GAINS,
    SLOW_RBF,
    fast_stage,
    mass_plus_inertia,
    slow_stage,
)
from .robot import FlexibleJointRobot
from .saturation import saturation_code

__all__ = [
    "smc_do_contract",
    "smc_do_controller",
    "spc_ffc_contract",
    "spc_ffc_controller",
    "spc_ffc_default_gains",
]


_INPUTS = ("qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta")

#: The disturbance observer's bandwidth (the paper's SMC + DO comparison).
OBSERVER_GAIN: tuple[Param, ...] = (
    Param("K_o", "bandwidth of the momentum disturbance observer (rad/s)",
          argument="observer_gain"),
)

#: The SPC + FFC gains: link PD and fast damping.
SPC_FFC_GAINS: tuple[Param, ...] = (
    Param("K_P", "link proportional gain (N m/rad)"),
    Param("K_D", "link derivative gain (N m s/rad)"),
    Param("K_v", "fast damping on dq - dtheta (N m s/rad)"),
)


def smc_do_contract(filtered: bool) -> Contract:
    """Declared parameters and states of :func:`smc_do_controller`.

    Parameters
    ----------
    filtered : bool
        The ``"filtered"`` ``deta`` mode (adds ``tau_f`` and the ``hs_filt`` states).

    Returns
    -------
    Contract
    """
    return combine(
        "smc_do", MODEL, SLOW_GAINS, FAST_GAINS, OBSERVER_GAIN,
        DERIVATIVE_FILTER if filtered else None,
        states=(States("sigma", "momentum integral of the disturbance observer"),
                States("hs_filt", "filtered h_s (11) of the dh_s/dt estimate")
                if filtered else None),
    )


def spc_ffc_contract() -> Contract:
    """Declared parameters of :func:`spc_ffc_controller` (a stateless block).

    Returns
    -------
    Contract
        :data:`fjctl.contract.MODEL`, then ``K_P, K_D, K_v``.
    """
    return combine("spc_ffc", MODEL, SPC_FFC_GAINS)


def _smc_do_kernels(rk: Any, kind: int, contract: Contract) -> tuple[Any, Any, Any]:
    slow = slow_stage(rk, kind)
    fast = fast_stage(rk, kind)
    mj = mass_plus_inertia(rk)
    coriolis, gravity = rk.coriolis_matrix, rk.gravity
    matvec = rk.matvec
    named = contract.named
    # The paper's SMC: the contract declares no RBF networks, so both are empty.
    assert SLOW_RBF[0].key not in contract and FAST_RBF[0].key not in contract
    def evaluate(t, x, u, theta):
        P = named(theta)
        p, scale = P.p, P.scale
        n = P.K.shape[0]
        qd, dqd, ddqd = u[:n], u[n : 2 * n], u[2 * n : 3 * n]
        q, dq, th, dth = u[3 * n : 4 * n], u[4 * n : 5 * n], u[5 * n : 6 * n], u[6 * n :]
        sigma = x[:n]
        mass_j = mj(q, p, P.J, scale)
        # d_hat = K_o (p - sigma), p = (M + J) dq: the generalised momentum
        d_hat = P.K_o * (matvec(mass_j, dq) - sigma)
        u_s0, s_s, _, e, _ = slow(np.zeros(0), qd, dqd, ddqd, q, dq, P)
        u_s = u_s0 - d_hat
        # x = [sigma, w]: w is the filtered-derivative state of h_s (if any)
        u_f, s_f, eta, _, _, dw = fast(np.zeros(0), x[n:], q, dq, th, dth, u_s, P)
        torque = u_s + u_f
        c_t = scale[1] * coriolis(q, dq, p).T.copy()
        dsigma = torque + matvec(c_t, dq) - scale[2] * gravity(q, p) + d_hat
        return (np.concatenate((dsigma, dw)),
                np.concatenate((torque, u_s, u_f, s_s, s_f, eta, d_hat, e)))

    return kernels_from_evaluate(evaluate)


@block_factory
def smc_do_controller(
    robot: FlexibleJointRobot,
    gains: PaperGains = PAPER_GAINS,
    *,
    observer_gain: ArrayLike = 50.0,
    deta: str = "filtered",
    filter_time_constant: ArrayLike = 1.0e-3,
    name: str = "smc_do",
    dt: float = 0.0,
    delay: bool = False,
    quantisation: ArrayLike | None = None,
    **overrides: Any,
) -> KernelSystem:
    """The paper's SMC ((22), (27)) with a generalised-momentum disturbance observer.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot.
    gains : PaperGains
        Sliding-mode gains (the RBF settings are unused); Section 7 values by
        default.
    observer_gain : float or array_like, shape (n,)
        Observer bandwidth ``K_o`` (rad/s), positive.  The default, 50 rad/s,
        is well below the elastic modes (~330 rad/s) so the observer sees
        the slow, rigid dynamics it is designed for, and fast against the
        trajectory (74) (2.5 Hz, 15.7 rad/s).
    deta : {"filtered", "dZ"}
        How the fast law obtains ``deta``, as in :func:`fjctl.smc.fast_smc`
        (default ``"filtered"``, the same as the proposed controller).
    filter_time_constant : float or array_like, shape (n,)
        ``tau`` of the filtered mode (s).
    name : str
        Block name.
    dt : float
        Timebase: ``0`` (default) for the continuous controller; a sampling
        period ``Ts > 0`` (s) for the digital one, a discrete-time block
        that evaluates the law once per period from the sampled signals and
        advances the observer's ``sigma`` and the ``dh_s/dt`` filter to the
        next sample (both exactly: first-order lags of the held signals)
        (see :mod:`fjctl.digital.controllers`).
    delay : bool or int
        With ``dt > 0``: a one-sample computational delay (the torque
        computed at ``t_k`` is applied at ``t_{k+1}``; no feedthrough), or
        a delay of that many samples.
    quantisation : float or array_like, shape (n,), optional
        With ``dt > 0``: encoder resolution of the measured ``q`` and
        ``theta`` in rad per count (``2 pi / 2^N`` for a ``2^N``-count
        encoder), the parameter ``<name>.resolution``; None: none.
    **overrides
        Gains replacing those of ``gains`` (for example ``eps_s=10``).

    Returns
    -------
    KernelSystem
        Inputs ``qd, dqd, ddqd, q, dq, theta, dtheta`` (indexed); outputs
        ``u, u_s, u_f, s_s, s_f, eta, d_hat, e``; states ``sigma[i]``
        (the observer's momentum integral) and, in the filtered mode,
        ``hs_filt[i]``.  :func:`fjctl.closedloop.closed_loop_x0` starts
        them at ``(M + J) dq(0)`` and ``h_s(0)``.  Parameters as
        :func:`fjctl.smc.smc_controller` plus ``<name>.K_o``.
    """
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    if not isinstance(gains, PaperGains):
        raise TypeError(f"gains must be a PaperGains, got {type(gains).__name__}")
    as_name(name, "name")
    # imported here: the digital package builds on this module's blocks
    from .digital.controllers import check_delay, discrete_controller

    dt = float(as_timebase(dt, "dt"))
    if dt or check_delay(delay) or quantisation is not None:
        cont = smc_do_controller(robot, gains, observer_gain=observer_gain, deta=deta,
                                 filter_time_constant=filter_time_constant, name=name,
                                 **overrides)
        return discrete_controller(cont, cont.block.info["kernels"], dt=dt, delay=delay,
                                   quantisation=quantisation)
    gains = gains.replace(**overrides) if overrides else gains
    n = robot.n
    kind = saturation_code(gains.saturation)
    if not isinstance(deta, str) or deta not in ("filtered", "dZ"):
        raise ValueError(f"deta must be 'filtered' or 'dZ', got {deta!r}")
    filtered = deta == "filtered"
    contract = smc_do_contract(filtered)
    # Each declared gain's argument names its PaperGains field (or it takes its default).
    values: dict[str, Any] = gains.declared_values(SLOW_GAINS + FAST_GAINS, n)
    values["K_o"] = observer_gain
    if filtered:
        values["tau_f"] = filter_time_constant
    dims = model_dims(robot)
    params = contract.values(dims, **model_values(robot), **values)
    key = ("smc_do", robot.module.__name__, kind, filtered)

    update, output = interpreted_pair(
        key, lambda: _smc_do_kernels(robot.kernels(), kind, contract)[:2])
    outputs = ("u", "u_s", "u_f", "s_s", "s_f", "eta", "d_hat", "e")
    block = KernelBlock(
        name=name,
        states=contract.state_labels(dims),
        inputs=[lab for base in _INPUTS for lab in indexed(base, n)],
        outputs=[lab for base in outputs for lab in indexed(base, n)],
        update=update,
        output=output,
        params=params,
        feedthrough=True,
        kernel_key=key,
        validators=contract.validators(name),
        info={"robot": robot, "controller": "smc_do", "gains": gains, "deta": deta,
              "contract": contract,
              "kernels": lambda rk: _smc_do_kernels(rk, kind, contract)},
    )
    sys = KernelSystem(block)
    rk = robot.kernels()

    def initializer(u0: Any, params: Any = None) -> np.ndarray:
        # sigma(0) = (M + J) dq(0) (so d_hat(0) = 0) and w(0) = h_s(0)
        theta = block.pack(dict(sys.params, **dict(params or {})))
        u0 = as_float_array(u0, "u0", shape=(len(block.inputs),))
        q0, dq0 = u0[3 * n : 4 * n], u0[4 * n : 5 * n]
        p, _, j, scale = model_args(theta)
        sigma0 = (rk.scaled_mass_matrix(q0, p, scale) + np.diag(j)) @ dq0
        x_try = np.concatenate((sigma0, np.zeros(n if filtered else 0)))
        u_s0 = output(0.0, x_try, u0, theta)[n : 2 * n]
        w0 = rk.slow_manifold(q0, dq0, u_s0, p, j, scale) if filtered else np.zeros(0)
        return np.concatenate((sigma0, w0))

    block.info["initializer"] = initializer
    return sys


def _spc_ffc_kernels(rk: Any, contract: Contract) -> tuple[Any, Any]:
    mj, bias = mass_plus_inertia(rk), rk.bias
    named = contract.named

    def update(t, x, u, theta):
        return np.zeros(0)

    def output(t, x, u, theta):
        P = named(theta)
        p, j, scale = P.p, P.J, P.scale
        n = j.shape[0]
        qd, dqd, ddqd = u[:n], u[n : 2 * n], u[2 * n : 3 * n]
        q, dq, dth = u[3 * n : 4 * n], u[4 * n : 5 * n], u[6 * n :]
        # Rigid-model feedforward along the desired trajectory, (12) at q_d.
        mass_j = mj(qd, p, j, scale)
        e = qd - q
        de = dqd - dq
        u_s = mass_j @ ddqd + bias(qd, dqd, p, scale) + P.K_P * e + P.K_D * de
        u_f = P.K_v * (dq - dth)
        return np.concatenate((u_s + u_f, u_s, u_f, e))

    return update, output


def spc_ffc_default_gains(robot: FlexibleJointRobot) -> dict[str, np.ndarray]:
    """Default SPC + FFC gains for ``robot``.

    The PD places each link's rigid error dynamics at a critically damped
    double pole of 20 rad/s for the nominal inertia at ``q = 0``:
    ``K_P = 400 diag(M + J)(0)``, ``K_D = 40 diag(M + J)(0)``.  The fast
    damping ``K_v`` gives the elastic mode of each joint a damping ratio of
    0.7 for ``K``, ``J`` and ``M(0)``: ``K_v = 1.4 J omega_f`` with
    ``omega_f^2 = K (M^-1 + J^-1)_ii``.

    Parameters
    ----------
    robot : FlexibleJointRobot

    Returns
    -------
    dict
        ``{"K_P": ..., "K_D": ..., "K_v": ...}``, arrays of shape (n,).
    """
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    m0 = robot.M(np.zeros(robot.n))
    inertia = np.diag(m0) + robot.J
    omega_f = np.sqrt(robot.K * (np.diag(np.linalg.inv(m0)) + 1.0 / robot.J))
    return {"K_P": 400.0 * inertia, "K_D": 40.0 * inertia, "K_v": 1.4 * robot.J * omega_f}


@block_factory
def spc_ffc_controller(
    robot: FlexibleJointRobot,
    *,
    K_P: ArrayLike | None = None,
    K_D: ArrayLike | None = None,
    K_v: ArrayLike | None = None,
    name: str = "spc_ffc",
    dt: float = 0.0,
    delay: bool = False,
    quantisation: ArrayLike | None = None,
) -> KernelSystem:
    """Nonlinear feedforward plus linear singular-perturbation control (SPC + FFC).

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot (its model is the feedforward's).
    K_P, K_D : float or array_like, shape (n,), optional
        Link PD gains (N m/rad, N m s/rad); defaults from
        :func:`spc_ffc_default_gains`.
    K_v : float or array_like, shape (n,), optional
        Fast damping on ``dq - dtheta`` (N m s/rad).
    name : str
        Block name.
    dt : float
        Timebase: ``0`` (default) for the continuous controller; a sampling
        period ``Ts > 0`` (s) for the digital one, a discrete-time block
        that evaluates the law once per period from the sampled signals (the law
        has no states; with ``delay`` the block holds its previous outputs)
        (see :mod:`fjctl.digital.controllers`).
    delay : bool or int
        With ``dt > 0``: a one-sample computational delay (the torque
        computed at ``t_k`` is applied at ``t_{k+1}``; no feedthrough), or
        a delay of that many samples.
    quantisation : float or array_like, shape (n,), optional
        With ``dt > 0``: encoder resolution of the measured ``q`` and
        ``theta`` in rad per count (``2 pi / 2^N`` for a ``2^N``-count
        encoder), the parameter ``<name>.resolution``; None: none.

    Returns
    -------
    KernelSystem
        Stateless; inputs ``qd, dqd, ddqd, q, dq, theta, dtheta``; outputs
        ``u, u_s, u_f, e``; parameters ``<name>.K_P, .K_D, .K_v`` and the
        nominal model ``.p, .K, .J, .scale``.
    """
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    as_name(name, "name")
    from .digital.controllers import check_delay, discrete_controller

    dt = float(as_timebase(dt, "dt"))
    if dt or check_delay(delay) or quantisation is not None:
        cont = spc_ffc_controller(robot, K_P=K_P, K_D=K_D, K_v=K_v, name=name)
        return discrete_controller(cont, cont.block.info["kernels"], dt=dt, delay=delay,
                                   quantisation=quantisation)
    n = robot.n
    defaults = spc_ffc_default_gains(robot)
    contract = spc_ffc_contract()
    values = {key: defaults[key] if given is None else given
              for key, given in (("K_P", K_P), ("K_D", K_D), ("K_v", K_v))}
    params = contract.values(model_dims(robot), **model_values(robot), **values)
    key = ("spc_ffc", robot.module.__name__)

    update, output = interpreted_pair(key, lambda: _spc_ffc_kernels(robot.kernels(), contract))
    block = KernelBlock(
        name=name,
        states=[],
        inputs=[lab for base in _INPUTS for lab in indexed(base, n)],
        outputs=[lab for base in ("u", "u_s", "u_f", "e") for lab in indexed(base, n)],
        update=None,
        output=output,
        params=params,
        feedthrough=True,
        kernel_key=key,
        validators=contract.validators(name),
        info={"robot": robot, "controller": "spc_ffc", "contract": contract,
              "kernels": lambda rk: _spc_ffc_kernels(rk, contract)},
    )
    return KernelSystem(block)
