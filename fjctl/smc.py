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
theta)``, ``output(t, x, u, theta)`` on float64 arrays that run interpreted
and compile with numba (``jit=True``, or through
``block.kernels_for_fusion()``).  The control-law arithmetic lives in the
jitable helpers :func:`slow_law` and :func:`fast_law`, shared by all three
blocks.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any, TypeVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validate import as_float_array, as_name, as_positive_vector, check_bool
from .blocks import (
    KernelBlock,
    KernelSystem,
    check_nonnegative,
    check_positive,
    compiled_pair,
    indexed,
    kernel_block_of,
)
from .blocks import compiled as compiled_kernel
from .gains import PAPER_GAINS, PaperGains
from .rbf import (
    RBFConfig,
    RobustAdaptation,
    rbf_activations,
    rbf_leakage,
    rbf_output,
    rbf_projection,
    rbf_weight_rate,
    weight_labels,
)
from .robot import FlexibleJointRobot
from .saturation import saturate, saturation_code

_F = TypeVar("_F", bound=Callable[..., Any])


def _plain(fn: _F) -> _F:
    return fn


_jitable: Callable[[_F], _F]
try:  # numba is a dependency, but the kernels must also run without it.
    from numba.extending import register_jitable

    _jitable = register_jitable
except ImportError:  # pragma: no cover - exercised only without numba
    _jitable = _plain

__all__ = [
    "DETA_MODES",
    "fast_law",
    "fast_smc",
    "initial_state",
    "slow_law",
    "slow_smc",
    "smc_controller",
]

FloatArray = NDArray[np.float64]

#: Ways of obtaining ``deta`` for (23), (27); see the module notes.
DETA_MODES: tuple[str, ...] = ("dZ", "filtered")

_MODEL_KEYS = ("p", "K", "J", "scale")
_SLOW_KEYS = ("A_s", "B_s", "eps_s", "sat_factor_s")
_FAST_KEYS = ("A_f", "eps_prime", "K_p", "K_d", "sat_factor_f")
_RBF_S_KEYS = ("T_s", "U_s", "gamma_s")
_RBF_F_KEYS = ("T_f", "U_f", "gamma_f")
_TAU_KEY = "tau_f"
# Robust adaptation (beyond the paper; fjctl.rbf.RobustAdaptation): leakage
# rates, always present with RBF (zero: the paper's law), and the weight
# bound, present only when the block was built with one.
_LEAK_S_KEYS = ("sigma_s", "sigma_e_s")
_LEAK_F_KEYS = ("sigma_f", "sigma_e_f")
_BOUND_S_KEY = "W_max_s"
_BOUND_F_KEY = "W_max_f"
_NONNEGATIVE_KEYS = _LEAK_S_KEYS + _LEAK_F_KEYS

_SLOW_INPUTS = ("qd", "dqd", "ddqd", "q", "dq")
_FAST_INPUTS = ("q", "dq", "theta", "dtheta", "u_s")
_SMC_INPUTS = ("qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta")


# -- control laws (jitable, shared by all blocks) --------------------------------------


@_jitable
def _matvec(A: FloatArray, x: FloatArray) -> FloatArray:
    """``A @ x`` as loops: for n <= 6 cheaper than BLAS, and quick to compile."""
    n, m = A.shape
    out = np.zeros(n)
    for r in range(n):
        acc = 0.0
        for c in range(m):
            acc += A[r, c] * x[c]
        out[r] = acc
    return out


@_jitable
def slow_law(
    qd: FloatArray,
    dqd: FloatArray,
    ddqd: FloatArray,
    q: FloatArray,
    dq: FloatArray,
    weights: FloatArray,
    mass_j: FloatArray,
    bias: FloatArray,
    A: FloatArray,
    B: FloatArray,
    eps: FloatArray,
    kind: int,
    factor: FloatArray,
    centres: FloatArray,
    width: FloatArray,
    gain: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Slow control law (22)/(36) and the slow RBF adaptation (35).

    Numeric kernel: no validation, numba nopython compatible.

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
    A, B, eps : ndarray, shape (n,)
        Diagonals of ``A_s`` (19), ``B_s`` and ``eps_s`` (21).
    kind : int
        Saturation code (:func:`fjctl.saturation.saturation_code`).
    factor : ndarray, shape (n,)
        Saturation factors.
    centres, width, gain : ndarray, shapes (2, m), (n,), (n,)
        RBF centres ``T``, widths ``U`` and adaptation gains ``gamma_s``.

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
    # Scalar loops rather than array expressions: numba compiles them much
    # faster, and saturate() is then typed for scalars only.
    n = q.shape[0]
    e, de, s, reaching = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        e[i] = qd[i] - q[i]
        de[i] = dqd[i] - dq[i]
        s[i] = A[i] * e[i] + de[i]
        # (22): A_s (dq_d - dq) is A_s de.
        sat = saturate(s[i], kind, factor[i])
        reaching[i] = eps[i] * sat + B[i] * s[i] + A[i] * de[i] + ddqd[i]
    # (32): the slow network sees E_i = [e_i, de_i].
    phi = rbf_activations(e, de, centres, width)
    compensation = _matvec(mass_j, rbf_output(weights, phi))
    u = _matvec(mass_j, reaching)
    for i in range(n):
        u[i] += bias[i] + compensation[i]
    return u, s, compensation, e, rbf_weight_rate(s, phi, gain)


@_jitable
def fast_law(
    Z: FloatArray,
    dZ: FloatArray,
    hs: FloatArray,
    dhs: FloatArray,
    weights: FloatArray,
    A: FloatArray,
    eps_prime: FloatArray,
    K_p: FloatArray,
    K_d: FloatArray,
    kind: int,
    factor: FloatArray,
    j_mu: FloatArray,
    centres: FloatArray,
    width: FloatArray,
    gain: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """Fast control law (27)/(37) and the fast RBF adaptation (35).

    Numeric kernel: no validation, numba nopython compatible.

    Parameters
    ----------
    Z, dZ : ndarray, shape (n,)
        Elastic torque ``K (q - theta)`` (3) and its rate ``K (dq - dtheta)``.
    hs, dhs : ndarray, shape (n,)
        Slow manifold ``h_s`` (11) and the estimate of its rate used for
        ``deta`` (zero in the ``"dZ"`` mode).
    weights : ndarray, shape (n * m,)
        RBF weights ``W_f`` (row-major); empty with ``m = 0`` (no RBF).
    A : ndarray, shape (n,)
        Diagonal of ``A_f`` (23).
    eps_prime, K_p, K_d : ndarray, shape (n,)
        Diagonals of ``eps'``, ``K_p``, ``K_d`` of (27).
    kind : int
        Saturation code.
    factor : ndarray, shape (n,)
        Saturation factors.
    j_mu : ndarray, shape (n,)
        ``J mu = J / K`` of (37).
    centres, width, gain : ndarray, shapes (2, m), (n,), (n,)
        RBF centres, widths and adaptation gains ``gamma_f``.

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
    eta, deta, s = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        eta[i] = Z[i] - hs[i]
        deta[i] = dZ[i] - dhs[i]
        s[i] = A[i] * eta[i] + deta[i]
    # (32): the fast network sees E_i = [eta_i, deta_i].
    phi = rbf_activations(eta, deta, centres, width)
    delta_hat = rbf_output(weights, phi)
    u, compensation = np.empty(n), np.empty(n)
    for i in range(n):
        compensation[i] = j_mu[i] * delta_hat[i]
        sat = saturate(s[i], kind, factor[i])
        u[i] = eps_prime[i] * sat + K_p[i] * eta[i] + K_d[i] * deta[i] + compensation[i]
    return u, s, eta, compensation, rbf_weight_rate(s, phi, gain)


# -- kernel factories ------------------------------------------------------------------


def _layout(
    slow: bool,
    fast: bool,
    use_rbf: bool,
    filtered: bool,
    bounded_s: bool = False,
    bounded_f: bool = False,
) -> tuple[str, ...]:
    """Parameter keys of a block, in kernel (``theta``) order.

    Optional groups come last so that the indices of the fixed ones do not
    depend on the options.
    """
    keys = list(_MODEL_KEYS)
    keys += list(_SLOW_KEYS) if slow else []
    keys += list(_FAST_KEYS) if fast else []
    keys += list(_RBF_S_KEYS) if (slow and use_rbf) else []
    keys += list(_RBF_F_KEYS) if (fast and use_rbf) else []
    keys += [_TAU_KEY] if (fast and filtered) else []
    keys += list(_LEAK_S_KEYS) if (slow and use_rbf) else []
    keys += [_BOUND_S_KEY] if (slow and bounded_s) else []
    keys += list(_LEAK_F_KEYS) if (fast and use_rbf) else []
    keys += [_BOUND_F_KEY] if (fast and bounded_f) else []
    return tuple(keys)


def _index(layout: tuple[str, ...], key: str) -> int:
    """Position of ``key`` in ``theta``; -1 if absent (its branch is then pruned)."""
    return layout.index(key) if key in layout else -1


def _slow_stage(rk: Any, kind: int) -> Any:
    """``stage(weights, qd, dqd, ddqd, q, dq, p, j, scale, A, B, eps, factor, centres,
    width, gain)`` -> outputs of :func:`slow_law`, with ``M + J`` and the bias of the
    nominal model.

    The stages take arrays, not the parameter tuple: with the tuple of ~20
    parameter arrays passed down through them, numba compiled the composite
    controller's kernel in 9.3 s instead of 6.3 s (measured in one process).
    """
    mass_matrix, bias = rk.scaled_mass_matrix, rk.bias

    @_jitable
    def stage(weights, qd, dqd, ddqd, q, dq, p, j, scale, A, B, eps, factor, centres, width,
              gain):
        mass_j = mass_matrix(q, p, scale)
        for i in range(j.shape[0]):
            mass_j[i, i] += j[i]
        return slow_law(qd, dqd, ddqd, q, dq, weights, mass_j, bias(q, dq, p, scale), A, B,
                        eps, kind, factor, centres, width, gain)

    return stage


def _fast_stage(rk: Any, kind: int) -> Any:
    """``stage(weights, w, q, dq, th, dth, u_s, p, k, j, scale, A, eps_prime, K_p, K_d,
    factor, centres, width, gain, tau)`` -> outputs of :func:`fast_law` and ``dw``.

    ``tau`` holds the time constants of the ``h_s`` filter, or is empty in the
    ``"dZ"`` mode (no filter states ``w``; ``dh_s/dt`` neglected).
    """
    slow_manifold = rk.slow_manifold

    @_jitable
    def stage(weights, w, q, dq, th, dth, u_s, p, k, j, scale, A, eps_prime, K_p, K_d, factor,
              centres, width, gain, tau):
        n = k.shape[0]
        hs = slow_manifold(q, dq, u_s, p, j, scale)
        Z, dZ, j_mu, rate = np.empty(n), np.empty(n), np.empty(n), np.zeros(n)
        dw = np.empty(tau.shape[0])
        for i in range(n):
            Z[i] = k[i] * (q[i] - th[i])
            dZ[i] = k[i] * (dq[i] - dth[i])
            j_mu[i] = j[i] / k[i]
        for i in range(tau.shape[0]):
            rate[i] = (hs[i] - w[i]) / tau[i]
            dw[i] = rate[i]
        u_f, s_f, eta, comp, d_weights = fast_law(
            Z, dZ, hs, rate, weights, A, eps_prime, K_p, K_d, kind, factor, j_mu, centres,
            width, gain,
        )
        return u_f, s_f, eta, comp, d_weights, dw

    return stage


def _rbf_settings(use_rbf: bool, layout: tuple[str, ...], keys: tuple[str, ...]) -> Any:
    """``select(theta)`` -> ``(centres, width, gain)`` of one network, or an empty network."""
    i_t, i_u, i_g = (_index(layout, key) for key in keys)

    @_jitable
    def select(theta):
        if use_rbf:
            return theta[i_t], theta[i_u], theta[i_g]
        j = theta[2]  # m = 0 nodes: no compensation, no weight states
        return np.zeros((2, 0)), j, j

    return select


def _adaptation(
    use_rbf: bool, bounded: bool, layout: tuple[str, ...], keys: tuple[str, str], bound_key: str
) -> Any:
    """``adapt(theta, rate, weights, s)`` -> the robust law of one network.

    Applies :func:`fjctl.rbf.rbf_leakage` (sigma- and e-modification) and,
    for a block built with a weight bound, :func:`fjctl.rbf.rbf_projection`
    to the paper's ``dW/dt`` (35).  With zero leakage and no bound it
    returns ``rate`` untouched (bit-identical to (35)); without RBF there
    are no weights and nothing to do.
    """
    i_sig, i_sig_e = (_index(layout, key) for key in keys)
    i_bound = _index(layout, bound_key)

    @_jitable
    def adapt(theta, rate, weights, s):
        # use_rbf and bounded are compile-time constants: numba prunes the
        # branches whose parameter indices are -1.
        if use_rbf:
            rate = rbf_leakage(rate, weights, s, theta[i_sig], theta[i_sig_e])
            if bounded:
                rate = rbf_projection(rate, weights, theta[i_bound])
        return rate

    return adapt


def _kernels_from_evaluate(evaluate: Any) -> tuple[Any, Any, Any]:
    """``(update, output, evaluate)`` of a block from its one-pass ``evaluate``.

    ``evaluate(t, x, u, theta)`` returns ``(dx/dt, y)``; it must be jitable
    (:func:`numba.extending.register_jitable`) for compiled ``update`` and
    ``output``.  A fused diagram calls ``evaluate`` itself.
    """

    def update(t, x, u, theta):
        return evaluate(t, x, u, theta)[0]

    def output(t, x, u, theta):
        return evaluate(t, x, u, theta)[1]

    return update, output, evaluate


def _fast_indices(layout: tuple[str, ...]) -> tuple[int, ...]:
    """Positions of ``A_f, eps_prime, K_p, K_d, sat_factor_f, tau_f`` in ``theta``."""
    return tuple(_index(layout, k) for k in (*_FAST_KEYS, _TAU_KEY))


def _slow_kernels(rk: Any, kind: int, use_rbf: bool, bounded: bool) -> tuple[Any, Any, Any]:
    layout = _layout(True, False, use_rbf, False, bounded_s=bounded)
    slow = _slow_stage(rk, kind)
    network = _rbf_settings(use_rbf, layout, _RBF_S_KEYS)
    adapt = _adaptation(use_rbf, bounded, layout, _LEAK_S_KEYS, _BOUND_S_KEY)
    i_a, i_b, i_eps, i_fac = (_index(layout, k) for k in _SLOW_KEYS)

    @_jitable
    def evaluate(t, x, u, theta):
        p, j, scale = theta[0], theta[2], theta[3]
        n = j.shape[0]
        centres, width, gain = network(theta)
        u_s, s_s, comp, e, dw = slow(
            x, u[:n], u[n : 2 * n], u[2 * n : 3 * n], u[3 * n : 4 * n], u[4 * n :], p, j,
            scale, theta[i_a], theta[i_b], theta[i_eps], theta[i_fac], centres, width, gain,
        )
        return adapt(theta, dw, x, s_s), np.concatenate((u_s, s_s, comp, e))

    return _kernels_from_evaluate(evaluate)


def _fast_kernels(
    rk: Any, kind: int, use_rbf: bool, filtered: bool, bounded: bool
) -> tuple[Any, Any, Any]:
    layout = _layout(False, True, use_rbf, filtered, bounded_f=bounded)
    fast = _fast_stage(rk, kind)
    network = _rbf_settings(use_rbf, layout, _RBF_F_KEYS)
    adapt = _adaptation(use_rbf, bounded, layout, _LEAK_F_KEYS, _BOUND_F_KEY)
    i_a, i_eps, i_kp, i_kd, i_fac, i_tau = _fast_indices(layout)

    @_jitable
    def evaluate(t, x, u, theta):
        p, k, j, scale = theta[0], theta[1], theta[2], theta[3]
        n = k.shape[0]
        centres, width, gain = network(theta)
        tau = theta[i_tau] if filtered else np.zeros(0)
        nw = n * centres.shape[1]
        u_f, s_f, eta, comp, d_weights, dw = fast(
            x[:nw], x[nw:], u[:n], u[n : 2 * n], u[2 * n : 3 * n], u[3 * n : 4 * n], u[4 * n :],
            p, k, j, scale, theta[i_a], theta[i_eps], theta[i_kp], theta[i_kd], theta[i_fac],
            centres, width, gain, tau,
        )
        d_weights = adapt(theta, d_weights, x[:nw], s_f)
        return np.concatenate((d_weights, dw)), np.concatenate((u_f, s_f, eta, comp))

    return _kernels_from_evaluate(evaluate)


def _smc_kernels(
    rk: Any, kind: int, use_rbf: bool, filtered: bool, bounded_s: bool, bounded_f: bool
) -> tuple[Any, Any, Any]:
    layout = _layout(True, True, use_rbf, filtered, bounded_s, bounded_f)
    slow = _slow_stage(rk, kind)
    fast = _fast_stage(rk, kind)
    slow_network = _rbf_settings(use_rbf, layout, _RBF_S_KEYS)
    fast_network = _rbf_settings(use_rbf, layout, _RBF_F_KEYS)
    slow_adapt = _adaptation(use_rbf, bounded_s, layout, _LEAK_S_KEYS, _BOUND_S_KEY)
    fast_adapt = _adaptation(use_rbf, bounded_f, layout, _LEAK_F_KEYS, _BOUND_F_KEY)
    i_a, i_b, i_eps, i_fac = (_index(layout, k) for k in _SLOW_KEYS)
    i_af, i_epsp, i_kp, i_kd, i_facf, i_tau = _fast_indices(layout)

    @_jitable
    def evaluate(t, x, u, theta):
        p, k, j, scale = theta[0], theta[1], theta[2], theta[3]
        n = k.shape[0]
        c_s, w_s, g_s = slow_network(theta)
        c_f, w_f, g_f = fast_network(theta)
        tau = theta[i_tau] if filtered else np.zeros(0)
        n_s, n_f = n * c_s.shape[1], n * c_f.shape[1]
        q, dq = u[3 * n : 4 * n], u[4 * n : 5 * n]
        u_s, s_s, comp_s, e, dw_s = slow(
            x[:n_s], u[:n], u[n : 2 * n], u[2 * n : 3 * n], q, dq, p, j, scale,
            theta[i_a], theta[i_b], theta[i_eps], theta[i_fac], c_s, w_s, g_s,
        )
        # h_s (11) is evaluated at the full slow torque, RBF term included.
        u_f, s_f, eta, comp_f, dw_f, dw = fast(
            x[n_s : n_s + n_f], x[n_s + n_f :], q, dq, u[5 * n : 6 * n], u[6 * n :], u_s,
            p, k, j, scale, theta[i_af], theta[i_epsp], theta[i_kp], theta[i_kd],
            theta[i_facf], c_f, w_f, g_f, tau,
        )
        dw_s = slow_adapt(theta, dw_s, x[:n_s], s_s)
        dw_f = fast_adapt(theta, dw_f, x[n_s : n_s + n_f], s_f)
        return (
            np.concatenate((dw_s, dw_f, dw)),
            np.concatenate((u_s + u_f, u_s, u_f, s_s, s_f, eta, comp_s, comp_f, e)),
        )

    return _kernels_from_evaluate(evaluate)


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


def _gain_vectors(n: int, **gains: Any) -> dict[str, FloatArray]:
    """Each gain as a positive, finite shape-(n,) diagonal (ValueError names it)."""
    return {key: as_positive_vector(value, n, key) for key, value in gains.items()}


def _rbf_params(rbf: RBFConfig, n: int, suffix: str) -> dict[str, FloatArray]:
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


def _adaptation_params(adaptation: RobustAdaptation, n: int, suffix: str) -> dict[str, FloatArray]:
    """Parameters ``sigma_<suffix>``, ``sigma_e_<suffix>`` (and ``W_max_<suffix>``)."""
    vectors = adaptation.vectors(n)
    return {f"{key}_{suffix}": value for key, value in vectors.items()}


def _initial(x0: Any, states: list[str]) -> FloatArray:
    x = np.zeros(len(states)) if x0 is None else as_float_array(x0, "x0", finite=False)
    if x.shape != (len(states),) or not np.all(np.isfinite(x)):
        raise ValueError(f"x0 must be finite with shape ({len(states)},), got shape {x.shape}")
    return x


def _build(
    robot: FlexibleJointRobot,
    *,
    name: str,
    key: tuple[Any, ...],
    factory: Callable[[Any], tuple[Any, Any, Any]],
    params: dict[str, FloatArray],
    states: list[str],
    inputs: tuple[str, ...],
    outputs: tuple[str, ...],
    x0: Any,
    jit: bool,
    info: dict[str, Any],
    layout: tuple[str, ...],
) -> KernelSystem:
    """Assemble a controller block (the factories differ only in these pieces)."""
    as_name(name, "name")
    jit = check_bool(jit, "jit")
    n = robot.n
    full_params = {"p": robot.parameters, "K": robot.K, "J": robot.J, "scale": robot.scale}
    full_params.update(params)
    # The kernels index theta by position: the dict order must be the layout.
    if tuple(full_params) != layout:  # pragma: no cover - guards future edits
        raise RuntimeError(f"parameter order {tuple(full_params)} != kernel layout {layout}")

    def compiled() -> tuple[Any, Any]:
        return compiled_pair(key, lambda: factory(robot.kernels(jit=True))[:2])

    def compiled_evaluate() -> Any:
        return compiled_kernel(key + ("evaluate",), lambda: factory(robot.kernels(jit=True))[2])

    update, output = compiled() if jit else factory(robot.kernels(jit=False))[:2]
    validators = {
        k: check_nonnegative(k) if k in _NONNEGATIVE_KEYS else check_positive(k)
        for k in full_params
        if k not in ("p", "T_s", "T_f")
    }
    block = KernelBlock(
        name=name,
        states=states,
        inputs=[lab for base in inputs for lab in indexed(base, n)],
        outputs=[lab for base in outputs for lab in indexed(base, n)],
        update=update if states else None,
        output=output,
        params=full_params,
        feedthrough=True,
        jit=jit,
        compiled_kernels=compiled,
        compiled_evaluate=compiled_evaluate if states else None,
        kernel_key=key,
        x0=_initial(x0, states),
        validators=validators,
        info={"robot": robot, **info},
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
    jit: bool = False,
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
    jit : bool
        Evaluate with numba-compiled kernels.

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
    params = _gain_vectors(n, A_s=A_s, B_s=B_s, eps_s=eps_s, sat_factor_s=saturation_factor)
    if rbf is not None:
        params.update(_rbf_params(rbf, n, "s"))
        params.update(_adaptation_params(robust, n, "s"))
    states = weight_labels("W_s", n, rbf.nodes) if rbf is not None else []
    return _build(
        robot,
        name=name,
        key=("slow_smc", robot.module.__name__, kind, use_rbf, bounded),
        factory=lambda rk: _slow_kernels(rk, kind, use_rbf, bounded),
        params=params,
        states=states,
        inputs=_SLOW_INPUTS,
        outputs=("u_s", "s_s", "rbf_s", "e"),
        x0=x0,
        jit=jit,
        info={"controller": "slow_smc", "rbf": use_rbf, "deta": None, "saturation": saturation,
              "adaptation_s": robust},
        layout=_layout(True, False, use_rbf, False, bounded_s=bounded),
    )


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
    jit: bool = False,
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
    jit : bool
        Evaluate with numba-compiled kernels.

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
    params = _gain_vectors(
        n, A_f=A_f, eps_prime=eps_prime, K_p=K_p, K_d=K_d, sat_factor_f=saturation_factor
    )
    states = []
    if rbf is not None:
        params.update(_rbf_params(rbf, n, "f"))
        states += weight_labels("W_f", n, rbf.nodes)
    if filtered:
        params["tau_f"] = as_positive_vector(filter_time_constant, n, "filter_time_constant")
        states += indexed("hs_filt", n)
    if rbf is not None:
        params.update(_adaptation_params(robust, n, "f"))
    return _build(
        robot,
        name=name,
        key=("fast_smc", robot.module.__name__, kind, use_rbf, filtered, bounded),
        factory=lambda rk: _fast_kernels(rk, kind, use_rbf, filtered, bounded),
        params=params,
        states=states,
        inputs=_FAST_INPUTS,
        outputs=("u_f", "s_f", "eta", "rbf_f"),
        x0=x0,
        jit=jit,
        info={"controller": "fast_smc", "rbf": use_rbf, "deta": deta, "B_f": b_f,
              "saturation": saturation, "adaptation_f": robust},
        layout=_layout(False, True, use_rbf, filtered, bounded_f=bounded),
    )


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
    jit: bool = False,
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
    jit : bool
        Evaluate with numba-compiled kernels.
    **overrides
        Fields of :class:`~fjctl.gains.PaperGains` to change, e.g.
        ``eps_s=40.0``.

    Returns
    -------
    KernelSystem
        Inputs ``qd[i], dqd[i], ddqd[i], q[i], dq[i], theta[i], dtheta[i]``;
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
    if saturation is not None:
        overrides["saturation"] = saturation
    gains = gains.replace(**overrides) if overrides else gains
    kind = saturation_code(gains.saturation)
    filtered = _check_deta(deta)
    n, use_rbf = robot.n, check_bool(rbf, "rbf")
    robust_s = _check_adaptation(adaptation_s, "adaptation_s", use_rbf)
    robust_f = _check_adaptation(adaptation_f, "adaptation_f", use_rbf)
    bounded_s, bounded_f = robust_s.bounded, robust_f.bounded
    params = {k: gains.diagonal(k, n) for k in ("A_s", "B_s", "eps_s")}
    params["sat_factor_s"] = gains.diagonal("saturation_factor", n)
    params.update({k: gains.diagonal(k, n) for k in ("A_f", "eps_prime", "K_p", "K_d")})
    params["sat_factor_f"] = gains.diagonal("saturation_factor", n)
    states: list[str] = []
    if use_rbf:
        slow_rbf, fast_rbf = gains.slow_rbf(), gains.fast_rbf()
        params.update(_rbf_params(slow_rbf, n, "s"))
        params.update(_rbf_params(fast_rbf, n, "f"))
        states += weight_labels("W_s", n, slow_rbf.nodes) + weight_labels("W_f", n, fast_rbf.nodes)
    if filtered:
        params["tau_f"] = as_positive_vector(filter_time_constant, n, "filter_time_constant")
        states += indexed("hs_filt", n)
    if use_rbf:
        params.update(_adaptation_params(robust_s, n, "s"))
        params.update(_adaptation_params(robust_f, n, "f"))
    gains.diagonal("B_f", n)  # shape check: B_f is used by the stability conditions
    return _build(
        robot,
        name=name,
        key=("smc", robot.module.__name__, kind, use_rbf, filtered, bounded_s, bounded_f),
        factory=lambda rk: _smc_kernels(rk, kind, use_rbf, filtered, bounded_s, bounded_f),
        params=params,
        states=states,
        inputs=_SMC_INPUTS,
        outputs=("u", "u_s", "u_f", "s_s", "s_f", "eta", "rbf_s", "rbf_f", "e"),
        x0=x0,
        jit=jit,
        info={"controller": "smc", "rbf": use_rbf, "deta": deta, "gains": gains,
              "saturation": gains.saturation, "adaptation_s": robust_s,
              "adaptation_f": robust_f},
        layout=_layout(True, True, use_rbf, filtered, bounded_s, bounded_f),
    )


# -- initial state -----------------------------------------------------------------------


def _input_vector(sys: KernelSystem, inputs: Any, n: int) -> FloatArray:
    """The block's input vector from an array or a mapping ``{"q": ..., ...}``."""
    labels = list(sys.input_labels)
    if isinstance(inputs, Mapping):
        bases = [lab.split("[")[0] for lab in labels[::n]]
        missing = [b for b in bases if b not in inputs]
        if missing:
            raise ValueError(f"inputs lacks {', '.join(missing)} (needs {', '.join(bases)})")
        parts = []
        for b in bases:
            arr = np.asarray(inputs[b], dtype=float)
            if arr.ndim == 0:
                arr = np.full(n, float(arr))
            if arr.shape != (n,):
                raise ValueError(f"inputs[{b!r}] must be a scalar or have length {n}")
            parts.append(arr)
        u = np.concatenate(parts)
    else:
        u = np.asarray(inputs, dtype=float)
    if u.shape != (len(labels),) or not np.all(np.isfinite(u)):
        raise ValueError(f"inputs must be finite with shape ({len(labels)},), got {u.shape}")
    return u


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
    controller = block.info.get("controller")
    if controller not in ("slow_smc", "fast_smc", "smc"):
        raise TypeError(f"system {block.name!r} is not an fjctl sliding-mode controller")
    robot: FlexibleJointRobot = block.info["robot"]
    n = robot.n
    u = _input_vector(sys, inputs, n)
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
    hs = robot.kernels(jit=False).slow_manifold(q, dq, u_s, theta[0], theta[2], theta[3])
    _put(x, block.states, "hs_filt", hs)
    return x
