r"""The sliding-mode control laws of Sections 3 and 4, as reusable kernel pieces.

Everything here is numeric, the interpreted twin of the C laws
(:mod:`fjctl.ccore`): no validation, float64 arrays in and out.  The blocks of :mod:`fjctl.smc` and
:mod:`fjctl.baselines` are assembled from these pieces, and so can a
user's own controller block.

Laws
----
:func:`slow_law`
    The slow (rigid-body) law (22), with the RBF compensation of (36) and
    the weight rate (35): ``e = q_d - q`` (18), ``s_s = A_s e + de`` (19),

    .. math::

        u_s = (M + J)[\epsilon_s \mathrm{sat}(s_s) + B_s s_s + A_s \dot e + \ddot q_d]
              + C \dot q + G + (M + J)\hat\delta_s ,

    which imposes the reaching law (21) ``ds_s/dt = -eps_s sat(s_s) - B_s s_s``
    on the rigid model (12).
:func:`fast_law`
    The fast (elastic) law (27) (the reaching law (25)-(26) with ``B_f``
    folded into ``K_p``, ``K_d``), with the RBF term of (37):
    ``eta = Z - h_s`` (13), ``s_f = A_f eta + deta`` (23),

    .. math::

        u_f = \epsilon' \mathrm{sat}(s_f) + K_p \eta + K_d \dot\eta + J\mu\hat\delta_f .

Stages
------
:func:`slow_stage` and :func:`fast_stage` bind a law to a robot's kernels
(``M + J`` and ``C dq + G`` of the nominal model for (22); ``h_s`` of (11)
and ``Z = K (q - theta)`` of (3) for (27)) and a saturation function.

Parameters by name
------------------
The gains of each law are declared once, as groups of
:class:`fjctl.contract.Param`: :data:`SLOW_GAINS`, :data:`FAST_GAINS`,
:data:`SLOW_RBF`, :data:`FAST_RBF`, :data:`DERIVATIVE_FILTER`, and the
robust adaptation groups (beyond the paper) :data:`SLOW_LEAKAGE`,
:data:`FAST_LEAKAGE`, :data:`SLOW_BOUND`, :data:`FAST_BOUND`.  The laws
read them by name, ``P.eps_s``, from the block's named view of its
parameters (:meth:`fjctl.contract.Contract.named`); the C laws read the
same names from the block's parameter struct, ``P->eps_s``
(:func:`fjctl.ccore.emitters.params_struct`).  A gain added to a law is
therefore one :class:`~fjctl.contract.Param` with a ``default`` in its
group, one read in the Python law and one in the C law (the "writing a
block" page of the documentation shows it).  An optional group a block
was built without is absent from the view: :func:`network_parameters`
and :func:`robust_adaptation` look for it.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from .arm_kernels import matvec
from .contract import Param
from .rbf import rbf_activations, rbf_leakage, rbf_output, rbf_projection, rbf_weight_rate
from .saturation import saturate

__all__ = [
    "DERIVATIVE_FILTER",
    "FAST_BOUND",
    "FAST_GAINS",
    "FAST_LEAKAGE",
    "FAST_RBF",
    "SLOW_BOUND",
    "SLOW_GAINS",
    "SLOW_LEAKAGE",
    "SLOW_RBF",
    "fast_law",
    "fast_stage",
    "mass_plus_inertia",
    "matvec",
    "network_parameters",
    "robust_adaptation",
    "slow_law",
    "slow_stage",
]

FloatArray = NDArray[np.float64]

# -- declarations ------------------------------------------------------------------------

#: Gains of the slow law (22): ``A_s`` (19), ``B_s`` and ``eps_s`` (21).
SLOW_GAINS: tuple[Param, ...] = (
    Param("A_s", "slow surface gain diagonal A_s, (19)"),
    Param("B_s", "slow reaching-law gain diagonal B_s, (21)"),
    Param("eps_s", "slow switching gain diagonal eps_s, (21)"),
    Param("sat_factor_s", "saturation factor of sat(s_s), (21)", argument="saturation_factor"),
)

#: Gains of the fast law (27): ``A_f`` (23), ``eps'``, ``K_p``, ``K_d``.
FAST_GAINS: tuple[Param, ...] = (
    Param("A_f", "fast surface gain diagonal A_f, (23)"),
    Param("eps_prime", "fast switching gain diagonal eps', (27)"),
    Param("K_p", "fast proportional gain diagonal K_p, (27)"),
    Param("K_d", "fast derivative gain diagonal K_d, (27)"),
    Param("sat_factor_f", "saturation factor of sat(s_f), (25)", argument="saturation_factor"),
)

#: The slow network (32)-(35) on ``E_i = [e_i, de_i]``.
SLOW_RBF: tuple[Param, ...] = (
    Param("T_s", "slow RBF centres T, (33)", shape=(2, "m_s"), check="finite"),
    Param("U_s", "slow RBF widths U, (33)"),
    Param("gamma_s", "slow adaptation gain gamma_s, (35)"),
)

#: The fast network (32)-(35) on ``E_i = [eta_i, deta_i]``.
FAST_RBF: tuple[Param, ...] = (
    Param("T_f", "fast RBF centres T, (33)", shape=(2, "m_f"), check="finite"),
    Param("U_f", "fast RBF widths U, (33)"),
    Param("gamma_f", "fast adaptation gain gamma_f, (35)"),
)

#: Time constant of the filtered derivative of ``h_s`` (11) (see :mod:`fjctl.smc`).
DERIVATIVE_FILTER: tuple[Param, ...] = (
    Param("tau_f", "time constant of the filtered dh_s/dt (s)",
          argument="filter_time_constant"),
)

#: Leakage rates of the slow weight law (sigma-, e-modification; zero: (35)).
SLOW_LEAKAGE: tuple[Param, ...] = (
    Param("sigma_s", "sigma-modification rate of the slow weights", check="nonnegative"),
    Param("sigma_e_s", "e-modification rate of the slow weights", check="nonnegative"),
)

#: Leakage rates of the fast weight law.
FAST_LEAKAGE: tuple[Param, ...] = (
    Param("sigma_f", "sigma-modification rate of the fast weights", check="nonnegative"),
    Param("sigma_e_f", "e-modification rate of the fast weights", check="nonnegative"),
)

#: Bound of the slow weights' projection (present only when built with one).
SLOW_BOUND: tuple[Param, ...] = (
    Param("W_max_s", "projection bound on each row of the slow weights"),
)

#: Bound of the fast weights' projection.
FAST_BOUND: tuple[Param, ...] = (
    Param("W_max_f", "projection bound on each row of the fast weights"),
)


def mass_plus_inertia(rk: Any) -> Any:
    """``mj(q, p, j, scale) -> M(q) + J``, the inertia of the rigid model (12).

    Parameters
    ----------
    rk : module
        Robot kernels (:meth:`fjctl.robot.FlexibleJointRobot.kernels`).

    Returns
    -------
    callable
        ``M`` scaled by ``scale[0]``, ``J`` added on the diagonal.
    """
    mass_matrix = rk.scaled_mass_matrix
    def mj(q, p, j, scale):
        out = mass_matrix(q, p, scale)
        for i in range(j.shape[0]):
            out[i, i] += j[i]
        return out

    return mj


# -- laws --------------------------------------------------------------------------------
def network_parameters(P: Any, suffix: str, n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(centres, width, gain)`` of the slow (``"s"``) or fast (``"f"``) network (33)-(35).

    Parameters
    ----------
    P : named parameters
        The block's parameters by name (:meth:`fjctl.contract.Contract.named`).
    suffix : str
        ``"s"`` (:data:`SLOW_RBF`: ``T_s``, ``U_s``, ``gamma_s``) or ``"f"``.
    n : int
        Joints.

    Returns
    -------
    centres, width, gain : ndarray, shapes (2, m), (n,), (n,)
        The declared values, or an empty network (``m = 0`` nodes: no
        compensation and no weight rate, the paper's plain SMC) when the
        block was built without one.
    """
    centres = getattr(P, f"T_{suffix}", None)
    if centres is None:
        return np.zeros((2, 0)), np.ones(n), np.ones(n)
    return centres, getattr(P, f"U_{suffix}"), getattr(P, f"gamma_{suffix}")


def slow_law(
    qd: FloatArray,
    dqd: FloatArray,
    ddqd: FloatArray,
    q: FloatArray,
    dq: FloatArray,
    weights: FloatArray,
    mass_j: FloatArray,
    bias: FloatArray,
    P: Any,
    kind: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Slow control law (22)/(36) and the slow RBF adaptation (35).

    Numeric kernel: no validation.

    Parameters
    ----------
    qd, dqd, ddqd : ndarray, shape (n,)
        Desired position, velocity, acceleration.
    q, dq : ndarray, shape (n,)
        Link position and velocity.
    weights : ndarray, shape (n * m,)
        RBF weights ``W_s`` (row-major); empty with ``m = 0`` (no RBF).
    mass_j : ndarray, shape (n, n)
        ``M(q) + J`` of the nominal model.
    bias : ndarray, shape (n,)
        ``C(q, dq) dq + G(q)`` of the nominal model.
    P : named parameters
        The block's parameters by name: the diagonals ``A_s`` (19),
        ``B_s``, ``eps_s`` (21) and the saturation factors ``sat_factor_s``
        (:data:`SLOW_GAINS`), and the network ``T_s``, ``U_s``, ``gamma_s``
        if the block has one (:func:`network_parameters`).
    kind : int
        Saturation code (:func:`fjctl.saturation.saturation_code`).

    Returns
    -------
    u_s : ndarray, shape (n,)
        Slow torque (36) (equal to (22) when ``m = 0``).
    s_s : ndarray, shape (n,)
        Sliding variable (19).
    compensation : ndarray, shape (n,)
        ``(M + J) delta_hat_s``, the RBF term of (36).
    e : ndarray, shape (n,)
        Tracking error (18).
    dW : ndarray, shape (n * m,)
        ``dW_s/dt`` of (35).
    """
    # Scalar loops, joint by joint, in the order of the C law's statements.
    n = q.shape[0]
    A, B, eps, factor = P.A_s, P.B_s, P.eps_s, P.sat_factor_s
    e, de, s, reaching = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        e[i] = qd[i] - q[i]
        de[i] = dqd[i] - dq[i]
        s[i] = A[i] * e[i] + de[i]
        # (22): A_s (dq_d - dq) is A_s de.
        sat = saturate(s[i], kind, factor[i])
        reaching[i] = eps[i] * sat + B[i] * s[i] + A[i] * de[i] + ddqd[i]
    # (32): the slow network sees E_i = [e_i, de_i].
    centres, width, gain = network_parameters(P, "s", n)
    phi = rbf_activations(e, de, centres, width)
    compensation = matvec(mass_j, rbf_output(weights, phi))
    u = matvec(mass_j, reaching)
    for i in range(n):
        u[i] += bias[i] + compensation[i]
    return u, s, compensation, e, rbf_weight_rate(s, phi, gain)


def fast_law(
    Z: FloatArray,
    dZ: FloatArray,
    hs: FloatArray,
    dhs: FloatArray,
    weights: FloatArray,
    j_mu: FloatArray,
    P: Any,
    kind: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Fast control law (27)/(37) and the fast RBF adaptation (35).

    Numeric kernel: no validation.

    Parameters
    ----------
    Z, dZ : ndarray, shape (n,)
        Elastic torque ``K (q - theta)`` (3) and its rate ``K (dq - dtheta)``.
    hs, dhs : ndarray, shape (n,)
        Slow manifold ``h_s`` (11) and the estimate of its rate used for
        ``deta`` (zero in the ``"dZ"`` mode).
    weights : ndarray, shape (n * m,)
        RBF weights ``W_f`` (row-major); empty with ``m = 0`` (no RBF).
    j_mu : ndarray, shape (n,)
        ``J mu = J / K`` of (37).
    P : named parameters
        The block's parameters by name: the diagonals ``A_f`` (23),
        ``eps_prime``, ``K_p``, ``K_d`` of (27) and ``sat_factor_f``
        (:data:`FAST_GAINS`), and the network ``T_f``, ``U_f``,
        ``gamma_f`` if the block has one.
    kind : int
        Saturation code.

    Returns
    -------
    u_f : ndarray, shape (n,)
        Fast torque (37) (equal to (27) when ``m = 0``).
    s_f : ndarray, shape (n,)
        Sliding variable (23).
    eta : ndarray, shape (n,)
        Fast variable (13).
    compensation : ndarray, shape (n,)
        ``J mu delta_hat_f``, the RBF term of (37).
    dW : ndarray, shape (n * m,)
        ``dW_f/dt`` of (35).
    """
    n = Z.shape[0]
    A, eps_prime, K_p, K_d, factor = P.A_f, P.eps_prime, P.K_p, P.K_d, P.sat_factor_f
    eta, deta, s = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        eta[i] = Z[i] - hs[i]
        deta[i] = dZ[i] - dhs[i]
        s[i] = A[i] * eta[i] + deta[i]
    # (32): the fast network sees E_i = [eta_i, deta_i].
    centres, width, gain = network_parameters(P, "f", n)
    phi = rbf_activations(eta, deta, centres, width)
    delta_hat = rbf_output(weights, phi)
    u, compensation = np.empty(n), np.empty(n)
    for i in range(n):
        compensation[i] = j_mu[i] * delta_hat[i]
        sat = saturate(s[i], kind, factor[i])
        u[i] = eps_prime[i] * sat + K_p[i] * eta[i] + K_d[i] * deta[i] + compensation[i]
    return u, s, eta, compensation, rbf_weight_rate(s, phi, gain)


# -- stages: a law bound to a robot model ------------------------------------------------


def slow_stage(rk: Any, kind: int) -> Any:
    """The slow law (22)/(36) on the nominal model of the robot kernels ``rk``.

    Parameters
    ----------
    rk : module
        Robot kernels (:meth:`fjctl.robot.FlexibleJointRobot.kernels`).
    kind : int
        Saturation code (:func:`fjctl.saturation.saturation_code`).

    Returns
    -------
    callable
        ``stage(weights, qd, dqd, ddqd, q, dq, P)`` returning the outputs of
        :func:`slow_law` with ``M + J`` and ``C dq + G`` evaluated at ``q``,
        ``dq``; ``P`` is the block's named parameters (the robot model
        ``p``, ``J``, ``scale`` and the law's gains).
    """
    mj = mass_plus_inertia(rk)
    bias = rk.bias
    def stage(weights, qd, dqd, ddqd, q, dq, P):
        return slow_law(qd, dqd, ddqd, q, dq, weights, mj(q, P.p, P.J, P.scale),
                        bias(q, dq, P.p, P.scale), P, kind)

    return stage


def fast_stage(rk: Any, kind: int) -> Any:
    """The fast law (27)/(37) with ``h_s`` (11) and ``Z`` (3) of the robot kernels ``rk``.

    Parameters
    ----------
    rk : module
        Robot kernels.
    kind : int
        Saturation code.

    Returns
    -------
    callable
        ``stage(weights, w, q, dq, th, dth, u_s, P, hs_offset=None)``
        returning ``(u_f, s_f, eta, compensation, dW_f, dw)``: the outputs of
        :func:`fast_law` and the rate of the derivative-filter states ``w``.
        ``h_s`` is evaluated at the slow torque ``u_s``, plus ``hs_offset``
        when given (the estimated link torque ``d_hat`` of a controller with
        the disturbance feed-forward, whose slow manifold moves by it:
        :func:`fjctl.smc.smc_controller`).  With the parameter ``tau_f``
        (:data:`DERIVATIVE_FILTER`) the filter gives ``dh_s/dt ~= (h_s -
        w) / tau_f``; without it (the ``"dZ"`` mode) there are no filter
        states and ``dh_s/dt`` is neglected.
    """
    slow_manifold = rk.slow_manifold
    def stage(weights, w, q, dq, th, dth, u_s, P, hs_offset=None):
        k, j = P.K, P.J
        tau = getattr(P, "tau_f", None)
        n = k.shape[0]
        hs = slow_manifold(q, dq, u_s, P.p, j, P.scale)
        if hs_offset is not None:
            hs = hs + hs_offset
        Z, dZ, j_mu, rate = np.empty(n), np.empty(n), np.empty(n), np.zeros(n)
        dw = np.empty(0 if tau is None else n)
        for i in range(n):
            Z[i] = k[i] * (q[i] - th[i])
            dZ[i] = k[i] * (dq[i] - dth[i])
            j_mu[i] = j[i] / k[i]
        for i in range(dw.shape[0]):
            rate[i] = (hs[i] - w[i]) / tau[i]
            dw[i] = rate[i]
        u_f, s_f, eta, comp, d_weights = fast_law(Z, dZ, hs, rate, weights, j_mu, P, kind)
        return u_f, s_f, eta, comp, d_weights, dw

    return stage


def robust_adaptation(P: Any, suffix: str, rate: FloatArray, weights: FloatArray,
                      s: FloatArray) -> FloatArray:
    """The weight law (35) of one network with its robust modifications.

    Applies :func:`fjctl.rbf.rbf_leakage` (sigma- and e-modification) when
    the block declares the leakage rates (:data:`SLOW_LEAKAGE` or
    :data:`FAST_LEAKAGE`) and :func:`fjctl.rbf.rbf_projection` when it
    declares a bound (:data:`SLOW_BOUND` or :data:`FAST_BOUND`) to the
    paper's ``dW/dt`` (35).  With zero leakage and no bound it returns
    ``rate`` untouched (bit-identical to (35)).

    Parameters
    ----------
    P : named parameters
        The block's parameters by name.
    suffix : str
        ``"s"`` (slow network) or ``"f"`` (fast network).
    rate : ndarray, shape (n * m,)
        ``dW/dt`` of (35).
    weights : ndarray, shape (n * m,)
        The weights.
    s : ndarray, shape (n,)
        The network's sliding variable.

    Returns
    -------
    ndarray, shape (n * m,)
    """
    sigma = getattr(P, f"sigma_{suffix}", None)
    if sigma is not None:
        rate = rbf_leakage(rate, weights, s, sigma, getattr(P, f"sigma_e_{suffix}"))
    bound = getattr(P, f"W_max_{suffix}", None)
    if bound is not None:
        rate = rbf_projection(rate, weights, bound)
    return rate
