r"""SMC+DO for Section 7.3 with the filtered ``deta`` of the SMC it extends.

The paper's SMC+DO is "the proposed controller SMC combined with the
disturbance observer in [38]".  :func:`fjctl.baselines.smc_do_controller`
supplies the observer (generalised momentum, bandwidth ``K_o``) but builds
its fast law in the ``"dZ"`` mode only (``deta ~= dZ``, which with the
paper's ``K_d`` makes ``u_f`` carry ``K_d dh_s/dt`` and degrades tracking,
see :mod:`fjctl.smc`), and its helper ``run`` is not registered as
jitable, so the block cannot be compiled or fused.  This block is the same
controller -- the same observer equations and the same slow and fast
stages of :mod:`fjctl.smc` -- with ``deta`` from the 1 ms filtered
derivative of ``h_s`` (the mode every SMC of the reproduction uses) and
compilable kernels:

.. math::

    \hat d = K_o \left((M + J)\dot q - \sigma\right), \qquad
    \dot\sigma = u + C^T \dot q - G + \hat d, \qquad
    u_s = u_s^{(22)} - \hat d .
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba.extending import register_jitable

from ..blocks import KernelBlock, KernelSystem, check_positive, compiled_pair, indexed
from ..gains import PAPER_GAINS, PaperGains
from ..robot import FlexibleJointRobot
from ..saturation import saturation_code
from ..smc import _FAST_KEYS, _MODEL_KEYS, _SLOW_KEYS, _fast_stage, _slow_stage

__all__ = ["smc_do_filtered"]

_INPUTS = ("qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta")
_OUTPUTS = ("u", "u_s", "u_f", "s_s", "s_f", "eta", "d_hat", "e")
_LAYOUT = (*_MODEL_KEYS, *_SLOW_KEYS, *_FAST_KEYS, "tau_f", "K_o")


def _kernels(rk: Any, kind: int) -> tuple[Any, Any]:
    slow = _slow_stage(rk, kind, False, _LAYOUT)
    fast = _fast_stage(rk, kind, False, True, _LAYOUT)
    mass_matrix, coriolis, gravity = rk.scaled_mass_matrix, rk.coriolis_matrix, rk.gravity
    i_ko = len(_LAYOUT) - 1

    @register_jitable
    def run(x, u, theta):
        p, k, j, scale = theta[0], theta[1], theta[2], theta[3]
        n = k.shape[0]
        qd, dqd, ddqd = u[:n], u[n : 2 * n], u[2 * n : 3 * n]
        q, dq, th, dth = u[3 * n : 4 * n], u[4 * n : 5 * n], u[5 * n : 6 * n], u[6 * n :]
        sigma, w = x[:n], x[n:]
        mass_j = mass_matrix(q, p, scale)
        for i in range(n):
            mass_j[i, i] += j[i]
        # d_hat = K_o (p - sigma) with the generalised momentum p = (M + J) dq
        d_hat = theta[i_ko] * (mass_j @ dq - sigma)
        u_s0, s_s, _, e, _ = slow(np.zeros(0), qd, dqd, ddqd, q, dq, theta)
        u_s = u_s0 - d_hat
        u_f, s_f, eta, _, _, dw = fast(np.zeros(0), w, q, dq, th, dth, u_s, theta)
        torque = u_s + u_f
        c_t = scale[1] * coriolis(q, dq, p).T
        dsigma = torque + c_t @ dq - scale[2] * gravity(q, p) + d_hat
        return torque, u_s, u_f, s_s, s_f, eta, d_hat, e, np.concatenate((dsigma, dw))

    def update(t, x, u, theta):
        return run(x, u, theta)[8]

    def output(t, x, u, theta):
        torque, u_s, u_f, s_s, s_f, eta, d_hat, e, _ = run(x, u, theta)
        return np.concatenate((torque, u_s, u_f, s_s, s_f, eta, d_hat, e))

    return update, output


def smc_do_filtered(
    robot: FlexibleJointRobot,
    gains: PaperGains = PAPER_GAINS,
    *,
    observer_gain: float = 50.0,
    filter_time_constant: float = 1.0e-3,
    name: str = "smc_do",
    **overrides: Any,
) -> KernelSystem:
    """The paper's SMC ((22), (27)) with a generalised-momentum disturbance observer.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot.
    gains : PaperGains
        Sliding-mode gains (Section 7 by default; RBF settings unused).
    observer_gain : float
        Observer bandwidth ``K_o`` (rad/s), the default of
        :func:`fjctl.baselines.smc_do_controller`.
    filter_time_constant : float
        ``tau`` (s) of the filtered ``dh_s/dt``.
    name : str
        Block name.
    **overrides
        Gains replacing those of ``gains``.

    Returns
    -------
    KernelSystem
        Inputs ``qd, dqd, ddqd, q, dq, theta, dtheta``; outputs ``u, u_s,
        u_f, s_s, s_f, eta, d_hat, e`` (indexed); states ``sigma[i]`` then
        ``hs_filt[i]``.  ``sys.block.info["initializer"]`` maps the inputs
        at ``t = 0`` to the natural initial state (``sigma = (M + J) dq``,
        so ``d_hat(0) = 0``; filter on ``h_s(0)``).
    """
    gains = gains.replace(**overrides) if overrides else gains
    n = robot.n
    kind = saturation_code(gains.saturation)
    params: dict[str, Any] = {"p": robot.parameters, "K": robot.K, "J": robot.J,
                              "scale": robot.scale}
    params.update({k: gains.diagonal(k, n) for k in ("A_s", "B_s", "eps_s")})
    params["sat_factor_s"] = gains.diagonal("saturation_factor", n)
    params.update({k: gains.diagonal(k, n) for k in ("A_f", "eps_prime", "K_p", "K_d")})
    params["sat_factor_f"] = gains.diagonal("saturation_factor", n)
    params["tau_f"] = np.full(n, float(filter_time_constant))
    params["K_o"] = np.full(n, float(observer_gain))
    if tuple(params) != _LAYOUT:  # pragma: no cover - guards future edits
        raise RuntimeError(f"parameter order {tuple(params)} != kernel layout {_LAYOUT}")
    key = ("experiments.smc_do_filtered", robot.module.__name__, kind)

    def compiled() -> tuple[Any, Any]:
        return compiled_pair(key, lambda: _kernels(robot.kernels(jit=True), kind))

    update, output = _kernels(robot.kernels(jit=False), kind)
    block = KernelBlock(
        name=name,
        states=indexed("sigma", n) + indexed("hs_filt", n),
        inputs=[lab for base in _INPUTS for lab in indexed(base, n)],
        outputs=[lab for base in _OUTPUTS for lab in indexed(base, n)],
        update=update,
        output=output,
        params=params,
        feedthrough=True,
        compiled_kernels=compiled,
        validators={k: check_positive(k) for k in params if k != "p"},
        info={"robot": robot, "controller": "smc_do", "gains": gains, "deta": "filtered"},
    )
    sys = KernelSystem(block)

    def initializer(u0: Any) -> np.ndarray:
        u0 = np.asarray(u0, dtype=float)
        q, dq = u0[3 * n : 4 * n], u0[4 * n : 5 * n]
        sigma = (robot.M(q) + np.diag(robot.J)) @ dq
        x = np.concatenate([sigma, np.zeros(n)])
        u_s = np.asarray(block.output(0.0, x, u0, block.pack({})))[n : 2 * n]
        return np.concatenate([sigma, robot.slow_manifold(q, dq, u_s)])

    block.info["initializer"] = initializer
    return sys
