r"""Continuous-time extended Kalman filters (42)-(44) as python-control blocks.

Two state choices estimate the links of a flexible-joint robot from motor
measurements ``y = h(x) = [theta, dtheta]`` (41):

* ``state="conventional"``: ``x = [q, dq, theta, dtheta]`` (38) with the
  dynamics (39) and the Jacobian (40) (Section 5.1);
* ``state="new"``: ``x = [Z, dZ, theta, dtheta]`` (45), ``Z = K (q - theta)``,
  with the dynamics (46) and either the exact Jacobian of (46) or (47) as
  printed, which holds ``M^{-1}``, ``C`` and ``G`` constant although they
  depend on ``q = theta + Z/K`` (Section 5.2).

Both filters integrate

.. math::

    \dot{\hat x} = f(\hat x, u) + L\,(y - H \hat x), \qquad
    \dot P = F P + P F^T + Q - L H P, \qquad L = P H^T R^{-1},

(42)-(44), with ``F = df/dx`` at ``xhat`` and ``H = [0 0 I 0; 0 0 0 I]``
(41) (the same matrix for both states: the motors are measured directly).
The covariance is part of the block state, so the filter is an ordinary
continuous-time :class:`control.NonlinearIOSystem` that can be wired to a
plant and a controller with :func:`control.interconnect`.  ``P`` is
symmetric, and so is its rate (43): the states are its upper triangle,
``P[i,j]`` for ``i <= j`` row by row (``m (m + 1) / 2`` of them for
``m = 4n``, 36 instead of 64 for two links), which
:func:`covariance_states` and :func:`covariance_matrix` convert.  Storing
the lower triangle too would only duplicate states: it made the stiff
solver's Jacobian twice as wide in that block, with identical column pairs.

The filter uses the *nominal* robot it is built from (its ``M``, ``C``,
``G``, ``K``, ``J``); the plant it observes may be perturbed.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Literal

import numpy as np

from ._validate import as_float, as_float_array, as_int, as_name, as_timebase, check_bool
from .blocks import KernelBlock, KernelSystem, compiled_pair, indexed, interpreted_pair
from .contract import (
    MODEL,
    MODEL_POSITIONS,
    Contract,
    Param,
    States,
    block_factory,
    jitable,
    model_dims,
    model_values,
    spd_problem,
)
from .robot import FlexibleJointRobot

__all__ = [
    "EKF_CONTRACT",
    "FilterSetup",
    "check_options",
    "covariance_matrix",
    "covariance_states",
    "ekf",
    "ekf_kernels",
    "ekf_signal_labels",
    "filter_setup",
    "initial_estimate",
    "lu_solve_rows",
    "physical_covariances",
]

# Positions of the robot model in theta (ints: compile-time constants in numba).
_P, _K, _J, _SCALE = MODEL_POSITIONS

State = Literal["conventional", "new"]
JacobianForm = Literal["exact", "paper"]

_STATES = ("conventional", "new")
_JACOBIANS = ("exact", "paper")

#: Parameters (the nominal robot, ``Q`` and ``R`` of (43)-(44)) and states of
#: the filter; ``m = 4n`` estimated states, ``ny = 2n`` measurements (41).
EKF_CONTRACT = Contract("ekf", MODEL + (
    Param("Q", "process-noise covariance Q of (43)", shape=("m", "m"), check="spd"),
    Param("R", "measurement-noise covariance R of (44)", shape=("ny", "ny"), check="spd"),
), [
    States("xhat", "state estimate, (38) or (45)", shape=("m",)),
    States("P", "error covariance P of (43), upper triangle", shape=("m", "m"), upper=True),
])


# -- kernels -------------------------------------------------------------------------


@jitable
def lu_solve_rows(lu, piv, P, offset):
    """``A^{-1} P[offset:offset + k, :]`` from the LU factors of the ``k x k`` matrix ``A``.

    The gain of (44) in transposed form, ``L^T = R^{-1} H P``: ``H P`` is the
    block of rows of ``P`` from ``offset`` on (``H`` of (41) selects states),
    so no product with ``H`` is formed, and the forward and back
    substitutions run on all columns of ``P`` at once.

    Parameters
    ----------
    lu : ndarray, shape (k, k)
        Unit-lower and upper factors in one array, as the robot modules'
        ``lu_factor`` returns them.
    piv : ndarray of int, shape (k,)
        Row permutation of the factorisation.
    P : ndarray, shape (m, m)
        The matrix whose rows are solved for.
    offset : int
        First row of the block.

    Returns
    -------
    ndarray, shape (k, m)
    """
    k, m = lu.shape[0], P.shape[1]
    X = np.empty((k, m))
    for r in range(k):
        for c in range(m):
            X[r, c] = P[offset + piv[r], c]
        for s in range(r):
            a = lu[r, s]
            for c in range(m):
                X[r, c] -= a * X[s, c]
    for r in range(k - 1, -1, -1):
        for s in range(r + 1, k):
            a = lu[r, s]
            for c in range(m):
                X[r, c] -= a * X[s, c]
        d = lu[r, r]
        for c in range(m):
            X[r, c] /= d
    return X


def ekf_kernels(rk: Any, state: str, jacobian: str, loops: bool = True) -> tuple[Any, Any]:
    """``(update, output)`` kernels of the EKF (42)-(44) on the robot kernels ``rk``.

    Parameters
    ----------
    rk : module
        Robot kernels (:meth:`fjctl.robot.FlexibleJointRobot.kernels`).
    state : {"conventional", "new"}
        State coordinates, (38) or (45).
    jacobian : {"exact", "paper"}
        ``F`` of (43): exact, or (47) as printed (new state only).
    loops : bool
        The update written as explicit loops (what numba compiles) or as the
        same formulas in numpy array expressions (interpreted, several times
        faster than the loops there).

    Returns
    -------
    update, output : callable
        ``f(t, x, u, theta)`` with ``theta`` packed by :data:`EKF_CONTRACT`
        (``p, K, J, scale, Q, R``).

    Notes
    -----
    ``state`` and ``jacobian`` choose, once, which dynamics and Jacobian
    kernels the closures call, so the compiled code has no run-time branch
    on them.

    Raises
    ------
    ValueError
        For an unknown ``state`` or ``jacobian``.
    """
    check_options(state, jacobian)
    if state == "conventional":
        dynamics = rk.dynamics_conventional
        jac = rk.jacobian_conventional  # (40) printed == exact; see robot.jacobian
    else:
        dynamics = rk.dynamics_new
        jac = rk.jacobian_new_exact if jacobian == "exact" else rk.jacobian_new_paper

    i_q, i_r = EKF_CONTRACT.index("Q"), EKF_CONTRACT.index("R")

    def update(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        Qm, Rm = theta[i_q], theta[i_r]
        n = k.shape[0]
        m = 4 * n
        ny = 2 * n  # H of (41) measures the last 2n states, [theta, dtheta]
        # Views, not copies: the kernels only read their arguments.
        xh = x[:m]
        tau = u[2 * n : 3 * n]
        f = dynamics(xh, tau, p, k, j, scale)
        F = jac(xh, tau, p, k, j, scale)
        # Everything below is explicit loops over preallocated arrays: in
        # numba, @ calls BLAS and np.linalg LAPACK, whose fixed cost per call
        # exceeds these 4n x 4n products many times over, and every array
        # temporary is an allocation.  (Element stores, unlike slice stores,
        # also compile cheaply.)
        #
        # P from its upper triangle (row by row after xhat), read by index:
        # unlike a reshape, that works whatever the memory layout of x.
        Ps = np.empty((m, m))
        idx = m
        for r in range(m):
            for c in range(r, m):
                v = x[idx]
                Ps[r, c] = v
                Ps[c, r] = v
                idx += 1
        # (44): L = P H^T R^-1.  P H^T is a column block of P and H P a row
        # block (HP[s, :] = Ps[2n + s, :]): no product with H is ever formed.
        # R and P are symmetric, so L^T = R^-1 H P: the 2n x 2n R is factored
        # by the robot module's hand-written LU (far cheaper than a LAPACK
        # call at this size), and the substitutions run on all 4n columns of
        # H P at once.
        lu, piv = rk.lu_factor(Rm)
        Lt = lu_solve_rows(lu, piv, Ps, 2 * n)
        # (42): dxhat = f + L (y - H xhat), with y = u[:2n].
        out = np.empty(m + m * (m + 1) // 2)
        for r in range(m):
            acc = f[r]
            for s in range(ny):
                acc += Lt[s, r] * (u[s] - xh[2 * n + s])
            out[r] = acc
        # (43), symmetrised: dP = sym(F P + P F^T + Q - L H P) with
        # sym(A) = (A + A^T)/2.  As P F^T = (F P)^T for the symmetric P, this
        # is G + G^T + sym(Q) with G = F P - L H P / 2, so only G is formed,
        # and only its upper triangle is stored.  The inner loops run
        # along contiguous rows (axpy order), measured faster compiled than
        # inner products.  Most entries of F are structural zeros (the unit
        # and diagonal blocks of (40), (47)); skipping them changes no finite
        # result and saves roughly a quarter of the interpreted cost.
        G = np.zeros((m, m))
        for r in range(m):
            for s in range(m):
                a = F[r, s]
                if a != 0.0:
                    for c in range(m):
                        G[r, c] += a * Ps[s, c]
            for s in range(ny):
                a = 0.5 * Lt[s, r]
                for c in range(m):
                    G[r, c] -= a * Ps[2 * n + s, c]
        idx = m
        for r in range(m):
            for c in range(r, m):
                out[idx] = G[r, c] + G[c, r] + 0.5 * (Qm[r, c] + Qm[c, r])
                idx += 1
        return out

    def update_numpy(t, x, u, theta):
        p, k, j, scale = theta[_P], theta[_K], theta[_J], theta[_SCALE]
        Qm, Rm = theta[i_q], theta[i_r]
        n = k.shape[0]
        m = 4 * n
        xh = x[:m]
        Ps = covariance_matrix(x[m:], m)
        tau = u[2 * n : 3 * n]
        f = dynamics(xh, tau, p, k, j, scale)
        F = jac(xh, tau, p, k, j, scale)
        # (44) with L^T = R^-1 H P (R, P symmetric); H P is a row block of P.
        Lt = np.linalg.solve(Rm, Ps[2 * n :, :])
        dx = f + Lt.T @ (u[: 2 * n] - xh[2 * n :])
        FP = F @ Ps
        dP = FP + FP.T + Qm - Lt.T @ Ps[2 * n :, :]
        return np.concatenate((dx, covariance_states(0.5 * (dP + dP.T))))

    if state == "conventional":

        def output(t, x, u, theta):
            n = theta[_K].shape[0]
            return x[: 4 * n].copy()

    else:

        def output(t, x, u, theta):
            k = theta[_K]
            n = k.shape[0]
            # (3): q = theta + Z/K, and its derivative dq = dtheta + dZ/K
            q = x[2 * n : 3 * n] + x[:n] / k
            dq = x[3 * n : 4 * n] + x[n : 2 * n] / k
            return np.concatenate((x[: 4 * n], q, dq))

    return (update if loops else update_numpy), output


# -- validation ----------------------------------------------------------------------


def _state_scale(robot: FlexibleJointRobot, state: str) -> np.ndarray:
    """Typical magnitude of each state, for the solver's absolute tolerance.

    ``Z = K (q - theta)`` and ``dZ`` are ``K`` times an angle, and ``P[i,j]``
    carries the product of the scales of states ``i`` and ``j``.
    """
    n = robot.n
    ones = np.ones(n)
    per_state = np.concatenate(
        [robot.K, robot.K, ones, ones] if state == "new" else [ones, ones, ones, ones]
    )
    return np.concatenate([per_state, covariance_states(np.outer(per_state, per_state))])


def _covariance(value: Any, m: int, name: str) -> np.ndarray:
    """``value`` as an SPD ``(m, m)`` matrix: None -> I, scalar -> s I, vector -> diag."""
    if value is None:
        return np.eye(m)
    arr = as_float_array(value, name, finite=False)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(m)
    elif arr.ndim == 1 and arr.shape == (m,):
        arr = np.diag(arr)
    if arr.shape != (m, m):
        raise ValueError(
            f"{name} must be a scalar, a vector of length {m} or an ({m}, {m}) matrix, "
            f"got shape {np.shape(value)}"
        )
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {arr}")
    problem = spd_problem(arr)
    if problem is not None:
        raise ValueError(f"{name} must be {problem}, got {arr}")
    # Exactly symmetric from here on (the tolerance above allows round-off).
    return 0.5 * (arr + arr.T)


def _check_robot(robot: Any) -> None:
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")


def check_options(state: str, jacobian: str) -> None:
    """Raise ValueError unless ``state`` and ``jacobian`` name an EKF of this module.

    Parameters
    ----------
    state : {"conventional", "new"}
        The state choice, (38) or (45).
    jacobian : {"exact", "paper"}
        The Jacobian: exact, or (47) as printed (new state only).
    """
    if not isinstance(state, str) or state not in _STATES:
        raise ValueError(f"state must be 'conventional' or 'new', got {state!r}")
    if not isinstance(jacobian, str) or jacobian not in _JACOBIANS:
        raise ValueError(f"jacobian must be 'exact' or 'paper', got {jacobian!r}")


@dataclasses.dataclass(frozen=True)
class FilterSetup:
    """The checked arguments every EKF factory (continuous or discrete) starts from.

    Attributes
    ----------
    n, m : int
        Joints and estimated states (``m = 4 n``).
    jacobian : {"exact", "paper"}
        The Jacobian form compiled (the conventional state has one).
    Q, R, P0 : ndarray
        Exactly symmetric positive definite covariances.
    xhat0 : ndarray, shape (m,)
        Initial estimate.
    state_scale : ndarray
        Typical magnitude of every block state (estimate, then the upper
        triangle of ``P``), for the solver's absolute tolerance.
    """

    n: int
    m: int
    jacobian: str
    Q: np.ndarray
    R: np.ndarray
    P0: np.ndarray
    xhat0: np.ndarray
    state_scale: np.ndarray


def filter_setup(
    robot: Any, state: Any, jacobian: Any, Q: Any, R: Any, P0: Any, xhat0: Any
) -> FilterSetup:
    """Check the arguments of an EKF factory, continuous or discrete (:func:`ekf`).

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot.
    state, jacobian : str
        As in :func:`ekf`.
    Q, R, P0 : float, array_like or None
        Covariances: None for ``I``, a scalar for ``s I``, a vector for a
        diagonal, or a matrix.
    xhat0 : array_like or None
        Initial estimate (zeros when None).

    Returns
    -------
    FilterSetup

    Raises
    ------
    TypeError
        For a robot that is not a :class:`FlexibleJointRobot`.
    ValueError
        For an unknown state or Jacobian, a covariance that is not SPD or of
        the wrong shape, or a bad ``xhat0`` (each named).
    """
    _check_robot(robot)
    check_options(state, jacobian)
    n = robot.n
    m = 4 * n
    xh0 = np.zeros(m) if xhat0 is None else as_float_array(xhat0, "xhat0", finite=False)
    if xh0.shape != (m,) or not np.all(np.isfinite(xh0)):
        raise ValueError(f"xhat0 must be finite with shape ({m},), got shape {xh0.shape}")
    return FilterSetup(
        n=n, m=m,
        # Same kernel either way for the conventional state: share compiled code.
        jacobian="exact" if state == "conventional" else jacobian,
        Q=_covariance(Q, m, "Q"), R=_covariance(R, 2 * n, "R"), P0=_covariance(P0, m, "P0"),
        xhat0=xh0, state_scale=_state_scale(robot, state),
    )


# -- public API ----------------------------------------------------------------------


@functools.cache
def _upper_triangle(m: int) -> tuple[np.ndarray, np.ndarray]:
    """Row and column indices of the upper triangle of an ``m x m`` matrix, row by row.

    Cached: ``np.triu_indices`` costs about 30 us, as much as the conversion
    it serves, and the interpreted EKF converts twice per evaluation.
    """
    rows, cols = np.triu_indices(m)
    rows.setflags(write=False)
    cols.setflags(write=False)
    return rows, cols


def covariance_states(P: Any) -> np.ndarray:
    """The EKF states of a symmetric covariance: its upper triangle, row by row.

    Parameters
    ----------
    P : array_like, shape (..., m, m)
        Covariance matrices (only the upper triangles are read).

    Returns
    -------
    ndarray, shape (..., m (m + 1) / 2)
        ``P[..., i, j]`` for ``i <= j``, in the order of the states
        ``P[i,j]`` of :func:`ekf`.
    """
    arr = as_float_array(P, "P", finite=False)
    if arr.ndim < 2 or arr.shape[-1] != arr.shape[-2]:
        raise ValueError(f"P must have shape (..., m, m), got shape {arr.shape}")
    rows, cols = _upper_triangle(arr.shape[-1])
    return arr[..., rows, cols]


def covariance_matrix(states: Any, m: int) -> np.ndarray:
    """The symmetric covariance ``P`` from its EKF states (:func:`covariance_states`).

    Parameters
    ----------
    states : array_like, shape (..., m (m + 1) / 2)
        Upper triangle of ``P`` row by row, e.g. ``resp.states[k:k + s].T``
        for the ``P[i,j]`` states of an EKF in a simulation.
    m : int
        Size of the state estimate (``4n``).

    Returns
    -------
    ndarray, shape (..., m, m)
    """
    arr = as_float_array(states, "states", finite=False)
    m = as_int(m, "m", minimum=1)
    size = m * (m + 1) // 2
    if arr.ndim < 1 or arr.shape[-1] != size:
        raise ValueError(
            f"states must have {size} entries along the last axis for m = {m}, "
            f"got shape {arr.shape}"
        )
    rows, cols = _upper_triangle(m)
    P = np.empty(arr.shape[:-1] + (m, m))
    P[..., rows, cols] = arr
    P[..., cols, rows] = arr
    return P


def ekf_signal_labels(n: int, state: State = "new") -> dict[str, list[str]]:
    """Signal names of an EKF block for an ``n``-link robot.

    Parameters
    ----------
    n : int
        Number of links.
    state : {"conventional", "new"}
        State choice (38) or (45).

    Returns
    -------
    dict
        ``"inputs"``: ``theta_m[i], dtheta_m[i], u[i]``; ``"states"``:
        ``xhat[i]`` (``4n``) then ``P[i,j]`` for ``i <= j`` (the upper
        triangle row by row, ``m (m + 1) / 2`` with ``m = 4n``);
        ``"outputs"``: ``q_hat[i], dq_hat[i], theta_hat[i], dtheta_hat[i]``
        (conventional) or ``Z_hat[i], dZ_hat[i], theta_hat[i],
        dtheta_hat[i], q_hat[i], dq_hat[i]`` (new).
    """
    check_options(state, "exact")
    n = as_int(n, "n", minimum=1)
    m = 4 * n
    states = EKF_CONTRACT.state_labels({"m": m})
    inputs = indexed("theta_m", n) + indexed("dtheta_m", n) + indexed("u", n)
    motors = indexed("theta_hat", n) + indexed("dtheta_hat", n)
    links = indexed("q_hat", n) + indexed("dq_hat", n)
    if state == "conventional":
        outputs = links + motors
    else:
        outputs = indexed("Z_hat", n) + indexed("dZ_hat", n) + motors + links
    return {"inputs": inputs, "states": states, "outputs": outputs}


def physical_covariances(
    robot: FlexibleJointRobot,
    state: State = "new",
    *,
    link_acceleration_var: float = 1.0,
    motor_acceleration_var: float = 100.0,
    position_var: float = 1.0e-6,
    encoder_position_var: float = 1.0e-6,
    encoder_velocity_var: float = 1.0e-4,
) -> dict[str, np.ndarray]:
    """Noise covariances with physical units, the same filter in either state.

    The paper's ``Q = R = P0 = I`` (Section 7.2) mean different things in
    the two state vectors (angles in (38), newton-metres in (45)) and tell
    the filter that the motor encoders have 1 rad of noise.  These
    covariances model process noise as acceleration noise on links and
    motors (plus a small position term), measurement noise as encoder
    noise, and are defined in the conventional coordinates (38); for the new
    state (45) they are carried through the linear map ``T`` of (3)
    (``Q_new = T Q T^T``, ``P0_new = T P0 T^T``), so the exact EKFs in the
    two coordinates are the same filter.

    Parameters
    ----------
    robot : FlexibleJointRobot
    state : {"conventional", "new"}
    link_acceleration_var, motor_acceleration_var : float
        Variances of the process noise on ``ddq`` and ``ddtheta`` ((rad/s^2)^2).
    position_var : float
        Variance of the process noise on ``q`` and ``theta`` (rad^2).
    encoder_position_var, encoder_velocity_var : float
        Measurement-noise variances of ``theta`` (rad^2) and ``dtheta``
        ((rad/s)^2).  Uniform noise of amplitude 0.001 rad has variance
        3.3e-7 rad^2.

    Returns
    -------
    dict
        ``{"Q": (4n, 4n), "R": (2n, 2n), "P0": (4n, 4n)}``, for :func:`ekf`.
    """
    _check_robot(robot)
    check_options(state, "exact")
    n = robot.n
    pos = as_float(position_var, "position_var", positive=True)
    link = as_float(link_acceleration_var, "link_acceleration_var", positive=True)
    motor = as_float(motor_acceleration_var, "motor_acceleration_var", positive=True)
    enc_p = as_float(encoder_position_var, "encoder_position_var", positive=True)
    enc_v = as_float(encoder_velocity_var, "encoder_velocity_var", positive=True)
    Q = np.diag(np.repeat([pos, link, pos, motor], n))
    R = np.diag(np.repeat([enc_p, enc_v], n))
    P0 = np.eye(4 * n)
    if state == "new":
        K, I_n, O_n = np.diag(robot.K), np.eye(n), np.zeros((n, n))
        T = np.block(
            [[K, O_n, -K, O_n], [O_n, K, O_n, -K], [O_n, O_n, I_n, O_n], [O_n, O_n, O_n, I_n]]
        )
        Q, P0 = T @ Q @ T.T, T @ P0 @ T.T
    return {"Q": Q, "R": R, "P0": P0}


def initial_estimate(
    robot: FlexibleJointRobot, state: State, q: Any, dq: Any, theta: Any, dtheta: Any
) -> np.ndarray:
    """An initial estimate ``xhat(0)`` in the coordinates of ``state``.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The filter's (nominal) robot; its ``K`` maps (38) to (45).
    state : {"conventional", "new"}
        Target coordinates.
    q, dq, theta, dtheta : array_like, shape (n,)
        Link and motor positions and velocities.

    Returns
    -------
    ndarray, shape (4n,)
        ``[q, dq, theta, dtheta]`` (38), or ``[Z, dZ, theta, dtheta]`` (45)
        with ``Z = K (q - theta)`` and ``dZ = K (dq - dtheta)`` by (3).
    """
    _check_robot(robot)
    check_options(state, "exact")
    n = robot.n
    parts = []
    for name, v in (("q", q), ("dq", dq), ("theta", theta), ("dtheta", dtheta)):
        arr = as_float_array(v, name, finite=False)
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"{name} must be finite with shape ({n},), got shape {arr.shape}")
        parts.append(arr)
    x = np.concatenate(parts)
    return x if state == "conventional" else robot.conventional_to_new(x)


@block_factory
def ekf(
    robot: FlexibleJointRobot,
    state: State = "new",
    jacobian: JacobianForm = "exact",
    *,
    Q: Any = None,
    R: Any = None,
    P0: Any = None,
    xhat0: Any = None,
    name: str = "ekf",
    jit: bool = False,
    dt: float = 0.0,
) -> KernelSystem:
    r"""The continuous-time EKF (42)-(44) of a flexible-joint robot, or its sampled form.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot the filter believes in (``M``, ``C``, ``G``, ``K``,
        ``J``); the observed plant may differ.
    state : {"new", "conventional"}
        ``"conventional"``: ``x = [q, dq, theta, dtheta]`` (38), dynamics
        (39), Jacobian (40).  ``"new"``: ``x = [Z, dZ, theta, dtheta]`` (45),
        dynamics (46).
    jacobian : {"exact", "paper"}
        The ``F`` of (43).  For ``state="new"``, ``"exact"`` is the full
        derivative of (46) and ``"paper"`` is (47) as printed (``M^{-1}``,
        ``C``, ``G`` held constant).  For ``state="conventional"`` both give
        the exact derivative of (39): (40) *is* that derivative once its
        notational slips are read correctly (see
        :meth:`fjctl.robot.FlexibleJointRobot.jacobian`).
    Q : float, array_like of shape (4n,) or (4n, 4n), optional
        Process-noise covariance, symmetric positive definite (a scalar or a
        vector means a multiple of ``I`` or a diagonal).  Default ``I``, as
        in Section 7.2.  Note that the same ``Q`` means different things in
        the two coordinates: in (45) the first blocks are torques (N m), in
        (38) angles (rad).
    R : float, array_like of shape (2n,) or (2n, 2n), optional
        Measurement-noise covariance of ``[theta, dtheta]``, SPD; default ``I``.
    P0 : float, array_like of shape (4n,) or (4n, 4n), optional
        Initial covariance ``P(0)``, SPD; default ``I``.
    xhat0 : array_like, shape (4n,), optional
        Initial estimate in the coordinates of ``state`` (see
        :func:`initial_estimate`); default zeros.
    name : str
        System name (prefix of parameter keys).
    jit : bool
        Evaluate with numba-compiled kernels.
    dt : float
        Timebase: ``0`` (default) for this continuous filter; a sampling
        period ``Ts > 0`` (s) for the discrete filter of
        :func:`fjctl.digital.ekf.discrete_ekf` (update with the sample,
        predict over one period), with the same signals, whose ``Q`` and
        ``R`` are covariances *per sample* (``Q Ts`` and ``R / Ts`` match
        this filter's ``Q`` and ``R``).

    Returns
    -------
    KernelSystem
        With ``dt > 0`` see :func:`fjctl.digital.ekf.discrete_ekf`.
        Inputs ``theta_m[i], dtheta_m[i]`` (the measurement ``y`` of (42),
        possibly noisy) and ``u[i]`` (the applied motor torque
        ``u = u_s + u_f`` of (8)).  States ``xhat[i]`` (``4n``) then
        ``P[i,j]`` for ``i <= j`` (the upper triangle of the symmetric ``P``
        row by row; :func:`covariance_matrix` rebuilds ``P``).  Outputs ``q_hat[i], dq_hat[i],
        theta_hat[i], dtheta_hat[i]`` (conventional) or ``Z_hat[i],
        dZ_hat[i], theta_hat[i], dtheta_hat[i], q_hat[i], dq_hat[i]`` (new,
        ``q_hat = theta_hat + Z_hat/K`` by (3)); outputs depend on the state
        only.  Parameters ``<name>.p``, ``<name>.K``, ``<name>.J``,
        ``<name>.scale`` (the nominal robot), ``<name>.Q`` and ``<name>.R``
        (validated SPD when overridden).  ``sys.x0`` is
        ``[xhat0, covariance_states(P0)]``.

    Raises
    ------
    ValueError
        For an unknown ``state`` or ``jacobian``, a ``Q``, ``R`` or ``P0``
        that is not SPD of the right shape, an ``xhat0`` of wrong shape, or
        a ``dt`` that is negative or not finite.

    Notes
    -----
    Only the upper triangle of ``P`` is a state, so the integrated ``P`` is
    symmetric by construction; ``dP/dt`` is symmetrised, ``(A + A^T)/2``,
    as it is formed.

    One evaluation of the filter (what the paper's Table 1 times) is one
    call of the update kernel, ``sys.block.update(t, x, u, theta)`` with
    ``theta = sys.block.pack(sys.params)``, ``x = sys.x0`` and ``u`` of
    length ``3n``; with ``jit=True`` it is a numba dispatcher.

    Examples
    --------
    >>> import numpy as np, fjctl
    >>> from fjctl.ekf import ekf
    >>> robot = fjctl.models.paper_two_link()
    >>> est = ekf(robot, "new", "paper")
    >>> est.ninputs, est.nstates, est.noutputs
    (6, 44, 12)
    >>> theta = est.block.pack(est.params)
    >>> est.block.update(0.0, est.x0, np.zeros(6), theta).shape
    (44,)
    """
    _check_robot(robot)
    if as_timebase(dt, "dt"):
        from .digital.ekf import discrete_ekf

        return discrete_ekf(robot, state, jacobian, dt=dt, Q=Q, R=R, P0=P0, xhat0=xhat0,
                            name=name, jit=jit)
    setup = filter_setup(robot, state, jacobian, Q, R, P0, xhat0)
    as_name(name, "name")
    jit = check_bool(jit, "jit")
    n, m, jac_form = setup.n, setup.m, setup.jacobian
    Qm, Rm, P0m, xh0 = setup.Q, setup.R, setup.P0, setup.xhat0

    key = ("ekf", robot.module.__name__, state, jac_form)

    def factory() -> tuple[Any, Any]:
        return ekf_kernels(robot.kernels(jit=True), state, jac_form)

    if jit:
        update, output = compiled_pair(key, factory)
    else:
        update, output = interpreted_pair(
            key, lambda: ekf_kernels(robot.kernels(jit=False), state, jac_form, loops=False))

    labels = ekf_signal_labels(n, state)
    dims = {**model_dims(robot), "m": m, "ny": 2 * n}
    block = KernelBlock(
        name=name,
        states=labels["states"],
        inputs=labels["inputs"],
        outputs=labels["outputs"],
        update=update,
        output=output,
        params=EKF_CONTRACT.values(dims, **model_values(robot), Q=Qm, R=Rm),
        feedthrough=False,
        jit=jit,
        compiled_kernels=lambda: compiled_pair(key, factory),
        kernel_key=key,
        x0=np.concatenate([xh0, covariance_states(P0m)]),
        state_scale=setup.state_scale,
        validators=EKF_CONTRACT.validators(name),
        info={"robot": robot, "state": state, "jacobian": jacobian, "contract": EKF_CONTRACT},
    )
    return KernelSystem(block)
