"""The flexible-joint plant sampled with a zero-order hold.

:func:`sampled_plant` (also :func:`fjctl.plant.plant` with ``dt=Ts``) is
the discrete-time counterpart of the continuous plant (1)-(3): a
:class:`control.NonlinearIOSystem` with ``dt = Ts`` whose
``updfcn(t, x, u, params)`` returns the plant's state at the next sample
``t + Ts``, in python-control's convention.  Between samples the torque
``u`` is held (the zero-order hold of a digital controller's output) and the
plant evolves in continuous time.

Notes
-----
**Discretisation.**  The update is the exact zero-order-hold map of the
continuous model, computed numerically: with ``x = [q, dq, theta,
dtheta]`` and ``u_k`` held on ``[t_k, t_k + Ts)``,

``x_{k+1} = x_k + int_{t_k}^{t_k + Ts} f(x(s), u_k + w(s)) ds``,

where ``f`` is the continuous plant's right-hand side, (1)-(3) with the
disturbance torques (``M ddq + C dq + G + K (q - theta) = d_link`` and ``J
ddtheta - K (q - theta) = u + d_motor``; the kernel of
:func:`fjctl.plant.plant`, reused), and ``w(s)`` the optional continuous
disturbance (below).  The integral is computed by the adaptive
Dormand-Prince 5(4) pair of :mod:`fjctl.digital.zoh` to the tolerances
``rtol``, ``atol`` (parameters).  A nonlinear flexible-joint arm has no
closed-form ZOH map, and a fixed-step scheme (RK4 sub-steps) would tie its
accuracy to the ratio of ``Ts`` to the elastic period ``2 pi sqrt(J / K)``;
the adaptive integration keeps the sampled plant's own error at the
tolerance for every ``Ts``, so what a sampled-data study measures is the
controller's sampling, not the plant's discretisation.  For a linear plant
the map equals the matrix-exponential ZOH discretisation
(``control.sample_system(..., method="zoh")``) to the tolerance.

**Defaults.**  ``rtol = 1e-10`` and ``atol = 1e-12``: a period's own error
is then of the order of the tolerance times the state, orders of magnitude
below the joint-angle errors and torque variations a controller study
reads (the tests hold it to 1e-9 against SciPy's DOP853 at rtol 1e-12).  A
looser tolerance saves steps only at long periods (the step count grows
like ``rtol^(-1/5)``); at short periods one step meets either.
``tolerance=tol`` sets ``rtol = tol`` and ``atol = tol / 100``: the plant's
states are angles and speeds of order 1e-2 to 10, so the absolute floor
matters only for states near zero.

**Disturbances as functions of time.**  The inputs ``d_link``, ``d_motor``
are held like ``u``.  A static signal block passed as ``disturbance=``
(e.g. :func:`fjctl.signals.disturbance_pulse`) is evaluated at the
integrator's own times inside the period and added to them, so a pulse edge
falls where it is, not at the next sample.  The times where the signal
jumps are the integrator's breakpoints (steps end on them, see
:mod:`fjctl.digital.zoh`): the window of
:func:`fjctl.signals.disturbance_pulse`, or the parameters a block names in
``block.info["breakpoints"]``.  Its parameters are the sampled plant's
``<name>.disturbance_<key>`` (for a study to vary amplitudes or windows).

**Intersample states.**  With ``intersample=m`` the update computes the
state at ``t_k + j Ts / m``, ``j = 1..m`` (the integrator's steps end on
these instants, so each is accurate to the tolerance).  To keep the block
an honest state-space system (its update a function of the state, input,
time and parameters only), the first ``m - 1`` of them are kept as extra
states of the next sample: at sample ``k + 1`` the states
``q_{j}of{m}[i]`` (likewise ``dq_``, ``theta_``, ``dtheta_``) hold the
plant at ``t_k + j Ts / m`` of the period that ended there.  They are also
outputs; nothing feeds them back.  :func:`intersample_series` turns a
simulated response into the dense time series.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from .._plant_model import MIN_SPEED_BOUND, PLANT_CONTRACT, plant_kernels
from .._validate import as_float, as_float_array, as_int, as_name, as_period
from ..blocks import (
    KernelBlock,
    KernelSystem,
    indexed,
    interpreted_pair,
    kernel_block_of,
)
from ..contract import (
    MODEL,
    Contract,
    Param,
    States,
    block_factory,
    combine,
    model_dims,
    model_values,
)
from ..robot import FlexibleJointRobot
from .zoh import DEFAULT_MAX_STEPS, failure_reason, period_solver

__all__ = [
    "DEFAULT_ATOL",
    "DEFAULT_RTOL",
    "ZOH_PARAMS",
    "diagnose_period",
    "intersample_labels",
    "intersample_series",
    "sampled_plant",
]

#: Default relative tolerance of the period's integration (see the module notes).
DEFAULT_RTOL = 1.0e-10
#: Default absolute tolerance of the period's integration.
DEFAULT_ATOL = 1.0e-12

#: The parameters the zero-order hold adds after the robot model.
ZOH_PARAMS: tuple[Param, ...] = (
    Param("Ts", "sampling period (s): the span of the held input", shape=(1,)),
    Param("rtol", "relative tolerance of the integration over one period", shape=(1,),
          default=DEFAULT_RTOL),
    Param("atol", "absolute tolerance of the integration over one period", shape=(1,),
          default=DEFAULT_ATOL),
)

# Positions in theta, from the declarations.
_TS, _RTOL, _ATOL = 4, 5, 6
_DIST = 7  # first disturbance parameter
_BASES = ("q", "dq", "theta", "dtheta")


def intersample_labels(n: int, m: int) -> list[str]:
    """Labels of the intersample states of a plant with ``n`` joints and ``m`` instants.

    Parameters
    ----------
    n : int
        Number of joints.
    m : int
        Intersample instants per period (``m - 1`` of them are states).

    Returns
    -------
    list of str
        ``q_{j}of{m}[i], dq_{j}of{m}[i], theta_{j}of{m}[i],
        dtheta_{j}of{m}[i]`` for ``j = 1..m-1``: the state at ``j / m`` of
        the period that ended at the current sample.
    """
    n = as_int(n, "n", minimum=1)
    m = as_int(m, "intersample", minimum=1)
    return [lab for j in range(1, m) for b in _BASES for lab in indexed(f"{b}_{j}of{m}", n)]


def _breakpoint_keys(block: KernelBlock) -> tuple[str, ...]:
    """The disturbance's parameters that hold the times where it jumps."""
    keys = tuple(block.info.get("breakpoints") or ())
    unknown = [k for k in keys if k not in block.params]
    if unknown or not all(isinstance(k, str) for k in keys):
        raise ValueError(f"disturbance block {block.name!r}: info['breakpoints'] must name "
                         f"its parameters; not parameters: {unknown}")
    return keys


def _breakpoints(positions: tuple[int, ...]) -> Any:
    """``breaks(theta)``: the entries of ``theta[p]`` for ``p`` in ``positions``, joined."""
    if not positions:
        return None
    first = positions[0]

    def head(theta):
        return theta[first].reshape(-1).copy()

    if len(positions) == 1:
        return head
    rest = _breakpoints(positions[1:])

    def joined(theta):
        return np.concatenate((head(theta), rest(theta)))

    return joined


def _disturbance_parts(disturbance: Any, n: int) -> tuple[KernelBlock, tuple[Param, ...],
                                                          dict[str, np.ndarray]]:
    """The disturbance's block, its parameters renamed for the plant, and their values."""
    try:
        block = kernel_block_of(disturbance)
    except TypeError:
        raise TypeError(
            "disturbance must be a static fjctl signal block such as "
            "fjctl.signals.disturbance_pulse(n), got "
            f"{type(disturbance).__name__}") from None
    expected = indexed("d_link", n) + indexed("d_motor", n)
    if block.states or block.inputs:
        raise ValueError(
            f"disturbance must be a static block of time alone (no states, no inputs); "
            f"block {block.name!r} has {len(block.states)} states and inputs {block.inputs}")
    if list(block.outputs) != expected:
        raise ValueError(f"disturbance must have the outputs {expected}; block "
                         f"{block.name!r} has {list(block.outputs)}")
    if block.dt != 0:
        raise ValueError(f"disturbance must be a continuous-time signal (a function of t); "
                         f"block {block.name!r} is discrete with dt = {block.dt}")
    current = block.pack(getattr(disturbance, "params", {}))
    contract = block.info.get("contract")
    params, values = [], {}
    for (key, default), value in zip(block.params.items(), current, strict=True):
        declared = contract.param(key) if isinstance(contract, Contract) and key in contract \
            else None
        doc = declared.doc if declared is not None else f"parameter {key!r} of the disturbance"
        check = declared.check if declared is not None else "finite"
        new_key = f"disturbance_{key}"
        params.append(Param(new_key, f"disturbance: {doc}", shape=tuple(default.shape),
                            check=check))
        values[new_key] = value
    return block, tuple(params), values


def _plant_solver(
    rk: Any, n: int, dist_output: Any, n_dist: int, breaks: tuple[int, ...], max_steps: int,
) -> Any:
    """:func:`fjctl.digital.zoh.period_solver` of the plant and its disturbance."""
    rhs, _ = plant_kernels(rk)
    forcing = None
    if dist_output is not None:
        d1 = _DIST + n_dist

        def forcing(t, theta):
            # The signal block's own parameter tuple is the plant's slice.
            return dist_output(t, np.zeros(0), np.zeros(0), theta[_DIST:d1])

    # The disturbance adds to u[n:3n] = [d_link, d_motor].
    return period_solver(rhs, forcing=forcing, forcing_offset=n,
                         breakpoints=_breakpoints(tuple(_DIST + b for b in breaks)),
                         max_steps=max_steps)


def _sampled_kernels(
    rk: Any, n: int, m: int, dist_output: Any, n_dist: int, breaks: tuple[int, ...],
    max_steps: int,
) -> tuple[Any, Any]:
    """``(update, output)`` of the sampled plant (see the module notes)."""
    nx = 4 * n
    solve = _plant_solver(rk, n, dist_output, n_dist, breaks, max_steps)

    def update(t, x, u, theta):
        X = solve(t, x[:nx], u, theta, theta[_TS][0], theta[_RTOL][0], theta[_ATOL][0], m)[0]
        out = np.empty(nx * m)
        for i in range(nx):
            out[i] = X[m - 1, i]
        for j in range(m - 1):
            for i in range(nx):
                out[nx * (j + 1) + i] = X[j, i]
        return out

    def output(t, x, u, theta):
        return x.copy()

    return update, output


def _period_check(dt: float, key: str) -> Any:
    def check(arr: np.ndarray) -> None:
        if not np.all(arr == dt):
            raise ValueError(
                f"parameter {key!r} is the block's sampling period dt = {dt}; build the "
                f"plant with dt={float(arr.reshape(-1)[0])} to sample at another period "
                f"(got {arr})")
    return check


@block_factory
def sampled_plant(
    robot: FlexibleJointRobot,
    dt: float,
    *,
    name: str = "plant",
    x0: Any = None,
    tolerance: float | None = None,
    rtol: float | None = None,
    atol: float | None = None,
    disturbance: Any = None,
    intersample: int | None = None,
    max_steps: int = DEFAULT_MAX_STEPS,
) -> KernelSystem:
    """The flexible-joint robot (1)-(3) sampled with a zero-order hold.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The true robot (as for :func:`fjctl.plant.plant`).
    dt : float
        Sampling period ``Ts > 0`` (s): the system's timebase and the span
        over which the inputs are held.
    name : str
        System name (prefix of parameter keys).
    x0 : array_like, shape (4n,), optional
        Natural initial state ``[q, dq, theta, dtheta]``; zeros by default.
        With ``intersample``, the intersample states start as copies of it
        (the plant at rest before the first sample).
    tolerance : float, optional
        Shorthand for ``rtol = tolerance``, ``atol = tolerance / 100``;
        not together with ``rtol`` or ``atol``.
    rtol, atol : float, optional
        Tolerances of the integration over one period (defaults
        :data:`DEFAULT_RTOL`, :data:`DEFAULT_ATOL`), positive; parameters
        ``<name>.rtol``, ``<name>.atol``.
    disturbance : KernelSystem, optional
        A static fjctl signal block of time alone with outputs
        ``d_link[i], d_motor[i]`` (e.g.
        :func:`fjctl.signals.disturbance_pulse`), evaluated inside the
        period and added to the held ``d_link``, ``d_motor`` inputs; its
        current parameters become ``<name>.disturbance_<key>``.
    intersample : int, optional
        ``m >= 1``: also keep the state at ``m - 1`` equally spaced
        instants inside each period (see the module notes and
        :func:`intersample_series`).
    max_steps : int
        Cap on the integrator's attempted steps per period.

    Returns
    -------
    KernelSystem
        Discrete-time (``sys.dt == Ts``).  Inputs ``u[i], d_link[i],
        d_motor[i]`` as the continuous plant; states and outputs ``q[i],
        dq[i], theta[i], dtheta[i]``, then the intersample states
        (:func:`intersample_labels`).  Parameters ``<name>.p, .K, .J,
        .scale`` (the robot), ``<name>.Ts`` (must equal ``dt``),
        ``<name>.rtol``, ``<name>.atol`` and the disturbance's.  State
        bounds as the continuous plant's.  A period the integrator cannot
        complete (see :mod:`fjctl.digital.zoh`) gives an all-NaN state;
        :func:`diagnose_period` says why.

    Raises
    ------
    TypeError
        For a robot that is not a FlexibleJointRobot, a disturbance that
        is not an fjctl block, or non-numeric tolerances.
    ValueError
        For ``dt`` not positive and finite, a non-positive tolerance,
        ``tolerance`` given with ``rtol``/``atol``, ``intersample < 1``,
        ``max_steps < 1``, a wrong ``x0``, or a disturbance with states,
        inputs, a discrete timebase or outputs other than ``d_link[i],
        d_motor[i]``.

    Notes
    -----
    The discretisation and its defaults are stated in
    :mod:`fjctl.digital.plant`.
    """
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    Ts = as_period(dt, "dt")
    as_name(name, "name")
    if tolerance is not None:
        if rtol is not None or atol is not None:
            raise ValueError("give tolerance or rtol/atol, not both")
        tol = as_float(tolerance, "tolerance", positive=True)
        rtol, atol = tol, tol / 100.0
    rtol_v = DEFAULT_RTOL if rtol is None else as_float(rtol, "rtol", positive=True)
    atol_v = DEFAULT_ATOL if atol is None else as_float(atol, "atol", positive=True)
    m = 1 if intersample is None else as_int(intersample, "intersample", minimum=1)
    max_steps = as_int(max_steps, "max_steps", minimum=1)
    n = robot.n
    nx = 4 * n
    dist_block, dist_params, dist_values = (None, (), {}) if disturbance is None else \
        _disturbance_parts(disturbance, n)
    states = [*PLANT_CONTRACT.states] + [
        States(f"{b}_{j}of{m}", f"{b} at {j}/{m} of the period that ended at this sample")
        for j in range(1, m) for b in _BASES]
    contract = combine("sampled_plant", MODEL, ZOH_PARAMS, dist_params, states=states)
    assert contract.index("Ts") == _TS and contract.index("atol") == _ATOL
    labels = contract.state_labels({"n": n})
    assert labels[nx:] == intersample_labels(n, m)

    if dist_block is None:
        dist_key: Any = None
        dist_raw = None
        breaks: tuple[int, ...] = ()
    else:
        keys = list(dist_block.params)
        breaks = tuple(keys.index(k) for k in _breakpoint_keys(dist_block))
        dist_key = dist_block.kernel_key if dist_block.kernel_key is not None else (
            "output", dist_block.raw_output)
        dist_raw = dist_block.raw_output
    key = ("plant_zoh", robot.module.__name__, m, max_steps, len(dist_params), breaks,
           dist_key)

    update, output = interpreted_pair(key, lambda: _sampled_kernels(
        robot.kernels(), n, m, dist_raw, len(dist_params), breaks, max_steps))
    x_init = np.zeros(nx) if x0 is None else as_float_array(x0, "x0", finite=False)
    if x_init.shape != (nx,) or not np.all(np.isfinite(x_init)):
        raise ValueError(f"x0 must be finite with shape ({nx},), got {x_init.shape}")
    # The continuous plant's divergence bounds (see fjctl.plant.plant).
    turn = 2.0 * np.pi
    speed = np.maximum(turn * np.sqrt(robot.K / robot.J), MIN_SPEED_BOUND)
    bound = np.concatenate([np.full(n, turn), speed, np.full(n, turn), speed])
    validators = contract.validators(name)
    validators["Ts"] = _period_check(Ts, f"{name}.Ts")
    block = KernelBlock(
        name=name,
        states=labels,
        inputs=indexed("u", n) + indexed("d_link", n) + indexed("d_motor", n),
        outputs=labels,
        update=update,
        output=output,
        params=contract.values(model_dims(robot), **model_values(robot), Ts=Ts,
                               rtol=rtol_v, atol=atol_v, **dist_values),
        feedthrough=False,
        kernel_key=key,
        x0=np.tile(x_init, m),
        state_bound=np.tile(bound, m),
        validators=validators,
        info={"robot": robot, "contract": contract, "intersample": m,
              "max_steps": max_steps,
              "disturbance": None if dist_block is None else dist_block.name},
        dt=Ts,
    )
    sys = KernelSystem(block)
    # The interpreted solver of the same period, for diagnose_period.
    block.info["period_solver"] = interpreted_pair(key + ("period_solver",), lambda: (
        _plant_solver(robot.kernels(), n, dist_raw, len(dist_params), breaks,
                      max_steps),))[0]
    return sys


def diagnose_period(
    sys: Any, t: float, x: Any, u: Any, params: Mapping[str, Any] | None = None
) -> tuple[int, str, int]:
    """Why (or whether) the sampled plant's update fails for one period.

    Runs the same integration as ``sys``'s update, interpreted, and reports
    its outcome (the update itself returns an all-NaN state on failure).

    Parameters
    ----------
    sys : KernelSystem
        A plant from :func:`sampled_plant`.
    t : float
        Sample time.
    x : array_like, shape (4n,) or (len(sys.state_labels),)
        The plant's state (its first ``4n`` entries are used).
    u : array_like, shape (3n,)
        The held inputs ``[u, d_link, d_motor]``.
    params : mapping, optional
        Overrides of ``sys.params`` (prefixed keys).

    Returns
    -------
    status : int
        :data:`fjctl.digital.zoh.OK` or the failure code.
    reason : str
        :func:`fjctl.digital.zoh.failure_reason` of the status.
    steps : int
        Steps attempted.

    Raises
    ------
    TypeError
        If ``sys`` is not a sampled plant.
    """
    block = getattr(sys, "block", None)
    if not isinstance(block, KernelBlock) or "period_solver" not in block.info:
        raise TypeError(f"sys must be a plant from sampled_plant, got {type(sys).__name__}")
    solve = block.info["period_solver"]
    n = block.info["robot"].n
    theta = block.pack({**sys.params, **(params or {})})
    xv = as_float_array(x, "x")
    if xv.shape not in ((4 * n,), (len(block.states),)):
        raise ValueError(f"x must have shape ({4 * n},) or ({len(block.states)},), "
                         f"got shape {xv.shape}")
    xv = xv[:4 * n]
    uv = as_float_array(u, "u", shape=(3 * n,))
    _, status, steps = solve(float(t), xv, uv, theta, theta[_TS][0], theta[_RTOL][0],
                             theta[_ATOL][0], block.info["intersample"])
    return int(status), failure_reason(status), int(steps)


def _find_rows(labels: list[str], wanted: list[str], name: str) -> list[int] | None:
    index = {lab: i for i, lab in enumerate(labels)}
    for prefix in ("", f"{name}_", f"{name}."):
        rows = [index.get(prefix + w) for w in wanted]
        if all(r is not None for r in rows):
            return rows  # type: ignore[return-value]
    return None


def intersample_series(resp: Any, plant: Any) -> tuple[np.ndarray, np.ndarray, list[str]]:
    """The plant's state at every intersample instant of a simulated response.

    Parameters
    ----------
    resp : control.TimeResponseData
        A response on the sampling grid (``resp.time`` spaced by the
        plant's ``dt``) whose states (or outputs) include the plant's, under
        their own labels or prefixed by the plant's name
        (``"plant_q[0]"`` in a python-control interconnect).
    plant : KernelSystem
        The sampled plant, built with ``intersample=m``.

    Returns
    -------
    t : ndarray, shape (m (N - 1) + 1,)
        ``t_0`` and then ``t_{k-1} + j Ts / m``, ``j = 1..m``, for each of
        the ``N - 1`` periods.
    x : ndarray, shape (4n, m (N - 1) + 1)
        The plant's state ``[q, dq, theta, dtheta]`` at those times.
    labels : list of str
        ``q[i], dq[i], theta[i], dtheta[i]``.

    Raises
    ------
    TypeError
        If ``plant`` is not a sampled plant.
    ValueError
        If the response lacks the plant's signals or is not on the
        sampling grid.
    """
    block = getattr(plant, "block", None)
    if not isinstance(block, KernelBlock) or "intersample" not in block.info:
        raise TypeError(f"plant must be a plant from sampled_plant, got {type(plant).__name__}")
    m, n, Ts = int(block.info["intersample"]), block.info["robot"].n, block.dt
    nx = 4 * n
    base = list(block.states[:nx])
    wanted = base + intersample_labels(n, m)
    rows = None
    for kind in ("states", "outputs"):
        labels = getattr(resp, f"{kind[:-1]}_labels", None)
        values = getattr(resp, kind, None)
        if labels is not None and values is not None:
            rows = _find_rows(list(labels), wanted, plant.name)
            if rows is not None:
                data = np.asarray(values, dtype=float).reshape(len(labels), -1)
                break
    if rows is None:
        raise ValueError(f"the response has no states or outputs {wanted[:2]}... of plant "
                         f"{plant.name!r}")
    time = np.asarray(resp.time, dtype=float).reshape(-1)
    if time.size > 1 and not np.allclose(np.diff(time), Ts, rtol=1e-9, atol=1e-12 * Ts):
        raise ValueError(f"the response must be on the plant's sampling grid (steps of "
                         f"dt = {Ts}), got steps from {np.diff(time).min()} to "
                         f"{np.diff(time).max()}")
    X = data[rows]
    count = time.size
    t_out = np.empty(m * (count - 1) + 1)
    x_out = np.empty((nx, m * (count - 1) + 1))
    t_out[0], x_out[:, 0] = time[0], X[:nx, 0]
    for k in range(1, count):
        col = m * (k - 1)
        for j in range(1, m):
            t_out[col + j] = time[k - 1] + j * (time[k] - time[k - 1]) / m
            x_out[:, col + j] = X[nx * j: nx * (j + 1), k]
        t_out[col + m] = time[k]
        x_out[:, col + m] = X[:nx, k]
    return t_out, x_out, base
