r"""Discrete-time controllers: the sliding-mode laws evaluated once per sampling period.

:func:`discrete_controller` turns a continuous fjctl controller block
(:func:`fjctl.smc.smc_controller`, :func:`fjctl.baselines.smc_do_controller`,
:func:`fjctl.baselines.spc_ffc_controller`) into a discrete-time
:class:`fjctl.blocks.KernelSystem` with ``dt = Ts``: at each sample
``t_k = k Ts`` it evaluates the block's control law from the sampled
signals, and its ``update(t_k, x_k, u_k, theta)`` returns the controller's
state at the next sample ``t_k + Ts`` (python-control's convention for a
discrete :class:`control.NonlinearIOSystem`).  The factories call it when
given ``dt=Ts > 0``; the signals, parameters and state labels stay those of
the continuous block (plus the parameter ``<name>.Ts`` and, with
quantisation, ``<name>.resolution``), so the same wiring works.

The control law is not approximated: the output at a sample is the
continuous block's output at the same state and (sampled) inputs, computed
by the same kernel (:mod:`fjctl.laws`, the continuous block's one-pass
``evaluate``).  Only the advance of the controller's states from one
sample to the next is discretised, and each :class:`fjctl.contract.States`
group of the block's contract declares how, in
:data:`STATE_DISCRETISATIONS`.  One wrapper (:func:`discrete_kernels`) then
builds the discrete kernels from the continuous one-pass kernel.

Notes
-----
Between two samples a digital controller holds its inputs: it knows the
signals only at ``t_k``, and the torque it computes is held by the
zero-order hold of the drive until ``t_{k+1}``.  Every discretisation below
is the solution of the state's continuous law (the paper's equation) over
one period with the sampled signals held, exact where that solution has a
closed form:

``W_s``, ``W_f`` -- the RBF weight laws (35), forward Euler
    ``W_{k+1} = W_k + Ts dW/dt(W_k, E_k)``.  With the regressor
    ``E_k = [e_k, de_k]`` (or ``[eta_k, deta_k]``) and ``s_k`` held, the
    paper's law ``dW/dt = gamma s phi(E)`` does not depend on ``W``, so
    forward Euler *is* its exact solution over the period: nothing is lost
    beyond the sampling itself.  It is explicit and uses only the error of
    the current sample, which is what a digital adaptive controller runs.
    With the robust modifications (:class:`fjctl.rbf.RobustAdaptation`,
    beyond the paper) the leakage ``-(sigma + sigma_e |s|) W`` makes the
    rate depend on ``W``; Euler is then first order, and stable for
    ``Ts (sigma + sigma_e |s|) < 2``.  A projection bound is enforced on the
    rate, so the Euler step may leave the bound by ``O(Ts)`` before the
    next step pulls it back.
``hs_filt`` -- the first-order filter of the ``dh_s/dt`` estimate, exact (ZOH)
    ``dw/dt = (h_s - w) / tau`` with ``h_s`` (11) held at its sampled value
    is linear in ``w``: ``w_{k+1} = w_k + Ts phi(Ts / tau) (h_{s,k} - w_k) / tau``
    with ``phi(z) = (1 - e^{-z}) / z``, i.e. ``w_{k+1} = e^{-Ts/tau} w_k +
    (1 - e^{-Ts/tau}) h_{s,k}``.  It is exact for piecewise-constant input
    and stable for every ``Ts`` (the pole ``e^{-Ts/tau}`` lies in (0, 1)),
    while forward Euler (pole ``1 - Ts/tau``) is unstable for ``Ts > 2
    tau``: with the default ``tau = 1 ms``, at the 5 ms cycle the paper
    times its EKF with.  The rate the fast law (23), (27) uses at the
    sample stays the continuous estimate ``(h_{s,k} - w_k) / tau``.
``sigma`` -- SMC+DO's momentum observer, exact (ZOH)
    ``dsigma/dt = u + C^T dq - G + K_o (p - sigma)`` with the applied torque
    ``u_k`` (held by the drive), the sampled momentum ``p_k = (M + J) dq_k``
    and ``C^T dq - G`` at the sample held, is linear in ``sigma`` with rate
    ``-K_o``: ``sigma_{k+1} = sigma_k + Ts phi(K_o Ts) dsigma/dt|_k``.  Like
    the filter it is stable for every ``Ts`` (the observer pole
    ``e^{-K_o Ts}``), and ``d_hat = K_o (p - sigma)`` relaxes towards the
    lumped disturbance as the continuous observer does, a first-order lag
    sampled without error.

SPC+FFC has no states: its discrete block is the law evaluated at the
samples (plus the held outputs with ``delay=True``).

Options
-------
``delay=True``, a one-sample computational delay
    The torque computed from the samples at ``t_k`` is applied at
    ``t_{k+1}``: the block holds its previous outputs as states
    (``<output>_held[i]`` after the controller's own states), its output at
    a sample is the held value, and it has no feedthrough
    (``feedthrough=False``), as in a real implementation that writes the
    drive command at the start of the next period.  ``delay=d``, an
    integer, delays by ``d`` samples (states ``<output>_held1[i]`` ...
    ``<output>_held<d>[i]``, the outputs of the ``1`` ... ``d`` previous
    samples; ``delay=1`` is ``delay=True``, ``0`` is ``False``).  The
    natural initial state ``sys.x0`` holds zeros; the block's initializer
    (applied by :func:`fjctl.closedloop.closed_loop_x0`) holds the outputs
    computed from the initial samples instead, as for a controller that was
    already running on them.
``quantisation=res``, encoder quantisation of the measured positions
    The law sees ``round(q / res) res`` and ``round(theta / res) res`` (link
    and motor positions; velocities are not quantised).  ``res`` is the
    resolution in rad per count, a scalar or one per joint, held in the
    parameter ``<name>.resolution``; a ``2^N``-count encoder has ``res = 2
    pi / 2^N``.  Whether quantisation is on is a compile-time flag (one
    kernel per setting), the resolution a parameter.

Kernels
-------
``Ts`` and the resolution are parameters (``theta`` entries appended after
the continuous block's), not compile-time constants, so one compiled
kernel serves every period; the kernel key is the continuous block's key
with the options that change the code (quantisation on or off, delay, the
state discretisations).  ``<name>.Ts`` must equal the block's ``dt``: the
period is chosen when the block is built.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_positive_vector, as_timebase
from ..blocks import (
    KernelBlock,
    KernelSystem,
    input_vector,
    interpreted_pair,
    kernels_from_evaluate,
)
from ..contract import RECIPE_KEY, Contract, Param, States, combine

__all__ = [
    "DISCRETISATION_KINDS",
    "STATE_DISCRETISATIONS",
    "StateDiscretisation",
    "QUANTISATION",
    "QUANTISED_SIGNALS",
    "SAMPLING",
    "check_delay",
    "describe",
    "discrete_contract",
    "discrete_controller",
    "discrete_kernels",
    "initial_state",
    "quantise",
]

FloatArray = NDArray[np.float64]

#: The discretisations a state group can declare (see the module notes).
DISCRETISATION_KINDS: tuple[str, ...] = ("euler", "exact_linear")


@dataclass(frozen=True)
class StateDiscretisation:
    """How a group of controller states advances over one sampling period.

    Parameters
    ----------
    kind : {"euler", "exact_linear"}
        ``"euler"``: ``x_{k+1} = x_k + Ts f(x_k, u_k)``, exact when ``f``
        does not depend on ``x`` over the period (the weight law (35)).
        ``"exact_linear"``: the exact solution for a rate affine in the
        state, ``dx/dt = a - lambda x`` with ``a`` held:
        ``x_{k+1} = x_k + Ts phi(lambda Ts) f(x_k, u_k)``, ``phi(z) = (1 -
        e^{-z}) / z`` (the ZOH discretisation of a first-order lag).
    decay : str, optional
        For ``"exact_linear"``: the parameter that gives ``lambda``, one
        entry per state of the group.
    time_constant : bool
        The ``decay`` parameter is a time constant (``lambda = 1 / decay``)
        rather than a rate.
    reason : str
        Why this discretisation (shown by :func:`describe`).
    """

    kind: str
    decay: str | None = None
    time_constant: bool = False
    reason: str = ""

    def __post_init__(self) -> None:
        if self.kind not in DISCRETISATION_KINDS:
            raise ValueError(f"kind must be one of {DISCRETISATION_KINDS}, got {self.kind!r}")
        if (self.kind == "exact_linear") != (self.decay is not None):
            raise ValueError("an 'exact_linear' discretisation needs its decay parameter "
                             "(and only it has one)")


#: The discretisation each state group of fjctl's controllers declares, by
#: the group's base label (see the module notes for the justification).
STATE_DISCRETISATIONS: dict[str, StateDiscretisation] = {
    "W_s": StateDiscretisation(
        "euler", reason="(35) with the sampled regressor held: its rate does not depend on "
        "W, so forward Euler is its exact solution over the period"),
    "W_f": StateDiscretisation(
        "euler", reason="(35) with the sampled regressor held: its rate does not depend on "
        "W, so forward Euler is its exact solution over the period"),
    "hs_filt": StateDiscretisation(
        "exact_linear", "tau_f", time_constant=True,
        reason="first-order lag of the held h_s (11): exact, stable for every Ts"),
    "sigma": StateDiscretisation(
        "exact_linear", "K_o",
        reason="momentum observer with the held torque and momentum: a first-order lag of "
        "rate K_o, exact and stable for every Ts"),
}

#: The sampling period, appended to a discrete controller's parameters.
SAMPLING: tuple[Param, ...] = (
    Param("Ts", "sampling period (s); equals the block's dt", shape=(1,), argument="dt"),
)

#: Encoder resolution of the measured positions (present when quantisation is on).
QUANTISATION: tuple[Param, ...] = (
    Param("resolution", "encoder resolution of q and theta (rad per count; 2 pi / 2^N "
          "for a 2^N-count encoder)", argument="quantisation"),
)

#: The signals an encoder measures (quantised with ``quantisation=``).
QUANTISED_SIGNALS: tuple[str, ...] = ("q", "theta")


def check_delay(delay: Any) -> int:
    """``delay`` as a number of samples: ``False``/``True`` or an integer ``>= 0``.

    Parameters
    ----------
    delay : bool or int
        The factories' ``delay`` argument.

    Returns
    -------
    int
        ``0`` (none), ``1`` for ``True``, else ``delay``.

    Raises
    ------
    ValueError
        For anything but a bool or a non-negative integer (named).
    """
    if isinstance(delay, (bool, np.bool_)):
        return int(bool(delay))
    if isinstance(delay, (int, np.integer)) and delay >= 0:
        return int(delay)
    raise ValueError(f"delay must be True, False or a non-negative integer number of "
                     f"samples, got {delay!r}")


def _check_options(dt: float, delay: Any, quantisation: Any, n: int) -> tuple[int, Any]:
    delay = check_delay(delay)
    if quantisation is not None:
        quantisation = as_positive_vector(quantisation, n, "quantisation")
    if not dt and (delay or quantisation is not None):
        option = "delay" if delay else "quantisation"
        raise ValueError(f"{option} needs a discrete controller: pass dt=Ts > 0 "
                         f"(got dt={dt!r})")
    return delay, quantisation


# -- kernel pieces -----------------------------------------------------------------------
def quantise(value: FloatArray, resolution: FloatArray) -> FloatArray:
    """``round(value / resolution) resolution`` entry by entry.

    Rounds half to even (as :func:`numpy.rint`), the reading of an encoder
    with ``resolution`` rad per count.

    Parameters
    ----------
    value, resolution : ndarray, shape (n,)

    Returns
    -------
    ndarray, shape (n,)
    """
    out = np.empty(value.shape[0])
    for i in range(value.shape[0]):
        out[i] = np.rint(value[i] / resolution[i]) * resolution[i]
    return out


def _quantiser(starts: tuple[int, ...], i_res: int) -> Any:
    """``quantise_inputs(u, theta)``: the encoder signals starting at ``starts`` quantised."""
    first, second = starts
    def quantise_inputs(u, theta):
        res = theta[i_res]
        n = res.shape[0]
        v = u.copy()
        v[first : first + n] = quantise(u[first : first + n], res)
        v[second : second + n] = quantise(u[second : second + n], res)
        return v

    return quantise_inputs
def _unquantised(u, theta):
    return u
def _euler(x, dx, ts, theta):
    return x + ts * dx


def _exact_linear(previous: Any, start: int, stop: int, i_decay: int, time_constant: bool) -> Any:
    """``previous`` with the states ``start:stop`` advanced by the ZOH solution of a lag."""
    def step(x, dx, ts, theta):
        out = previous(x, dx, ts, theta)
        decay = theta[i_decay]
        for r in range(stop - start):
            rate = 1.0 / decay[r] if time_constant else decay[r]
            z = rate * ts
            # phi(z) = (1 - e^-z) / z, by expm1: no cancellation for small z
            out[start + r] = x[start + r] + ts * (-math.expm1(-z) / z) * dx[start + r]
        return out

    return step


def _stepper(contract: Contract, dims: Mapping[str, int]) -> tuple[Any, tuple[Any, ...]]:
    """The state advance of a contract's state groups, and a signature for the kernel key."""
    step, signature, start = _euler, [], 0
    for group in contract.states:
        rule = STATE_DISCRETISATIONS.get(group.base)
        if rule is None:
            raise ValueError(
                f"{contract.block_type}: state group {group.base!r} declares no "
                f"discretisation (known: {sorted(STATE_DISCRETISATIONS)})")
        size = len(group.labels(dims))
        if rule.kind == "exact_linear":
            assert rule.decay is not None
            decay = contract.param(rule.decay).resolve(dims)
            if decay != (size,):
                raise ValueError(f"{contract.block_type}: the decay {rule.decay!r} of "
                                 f"{group.base!r} must have one entry per state")
            step = _exact_linear(step, start, start + size, contract.index(rule.decay),
                                 rule.time_constant)
        signature.append((group.base, rule.kind, rule.decay, rule.time_constant))
        start += size
    return step, tuple(signature)


def discrete_contract(contract: Contract, *, quantised: bool,
                      held: tuple[States, ...] = ()) -> Contract:
    """A continuous controller's contract with the sampling period (and resolution) appended.

    Parameters
    ----------
    contract : Contract
        The continuous block's contract.
    quantised : bool
        Add the encoder resolution :data:`QUANTISATION`.
    held : tuple of States
        State groups of the held outputs (with a delay), after the
        controller's own.

    Returns
    -------
    Contract
        The continuous parameters at their positions, then ``Ts`` and
        ``resolution``: the continuous kernels read ``theta`` unchanged.
    """
    return combine(contract.block_type, contract.params, SAMPLING,
                   QUANTISATION if quantised else None,
                   states=(*contract.states, *held))


def discrete_kernels(
    make: Callable[[Any], tuple[Any, ...]],
    rk: Any,
    contract: Contract,
    dims: Mapping[str, int],
    inputs: list[str],
    *,
    quantised: bool,
    delayed: int,
) -> tuple[Any, Any, Any]:
    """``(update, output, evaluate)`` of a discrete controller from its continuous kernels.

    Parameters
    ----------
    make : callable
        ``make(rk)`` returns the continuous block's kernels: ``(update,
        output, evaluate)`` (one-pass, :func:`fjctl.blocks.kernels_from_evaluate`)
        or ``(update, output)`` of a stateless block.
    rk : module
        Robot kernels (interpreted or compiled).
    contract : Contract
        The *continuous* block's contract (its state groups declare their
        discretisations in :data:`STATE_DISCRETISATIONS`).
    dims : mapping
        The block's dimensions.
    inputs : list of str
        The block's input labels (to find the encoder signals).
    quantised : bool
        Quantisation on (a compile-time option, see the module notes).
    delayed : int
        The delay in samples (a compile-time option; 0: none).

    Returns
    -------
    update, output, evaluate : callable
        ``update`` returns the state at the next sample, ``output`` the
        outputs at the sample, ``evaluate`` both in one pass.
    """
    kernels = make(rk)
    nc = len(contract.state_labels(dims))
    if len(kernels) == 3:
        cont_evaluate = kernels[2]
    else:
        # a stateless block's output kernel may be a plain function
        cont_output = kernels[1]
        def cont_evaluate(t, x, u, theta):
            return np.zeros(0), cont_output(t, x, u, theta)

    step, _ = _stepper(contract, dims)
    full = discrete_contract(contract, quantised=quantised)
    i_ts = full.index("Ts")
    if quantised:
        starts = tuple(inputs.index(f"{base}[0]") for base in QUANTISED_SIGNALS)
        measure = _quantiser(starts, full.index("resolution"))
    else:
        measure = _unquantised
    def evaluate(t, x, u, theta):
        xc = x[:nc]
        dx, y = cont_evaluate(t, xc, measure(u, theta), theta)
        x_next = step(xc, dx, theta[i_ts][0], theta)
        if delayed:
            # the outputs of this sample are applied ``delayed`` samples
            # later: a shift register [y_{k-1}, ..., y_{k-d}] of held outputs
            ny = (x.shape[0] - nc) // delayed
            held = x[nc:]
            return (np.concatenate((x_next, y, held[: (delayed - 1) * ny])),
                    held[(delayed - 1) * ny :].copy())
        return x_next, y

    update, output, evaluate = kernels_from_evaluate(evaluate)
    if delayed:

        def held_output(t, x, u, theta):
            # the oldest entry of the register (no control law to evaluate)
            return x[x.shape[0] - (x.shape[0] - nc) // delayed :].copy()

        output = held_output
    return update, output, evaluate


# -- the factory -------------------------------------------------------------------------


def _held_groups(outputs: list[str], n: int, delay: int) -> tuple[States, ...]:
    bases = list(dict.fromkeys(lab.split("[", 1)[0] for lab in outputs))
    if [f"{b}[{i}]" for b in bases for i in range(n)] != list(outputs):
        raise ValueError("outputs must be indexed signals of length n, base by base")
    if delay == 1:
        return tuple(States(f"{b}_held", f"{b} computed at the previous sample")
                     for b in bases)
    return tuple(States(f"{b}_held{j}", f"{b} computed {j} samples before")
                 for j in range(1, delay + 1) for b in bases)


def _ts_validator(key: str, dt: float) -> Callable[[np.ndarray], None]:
    def check(arr: np.ndarray) -> None:
        if arr.shape != (1,) or float(arr[0]) != dt:
            raise ValueError(
                f"parameter {key!r} must equal the block's sampling period dt = {dt!r}, "
                f"got {arr}; build the block with dt= to change the period")
    return check


def discrete_controller(
    continuous: KernelSystem,
    make: Callable[[Any], tuple[Any, ...]],
    *,
    dt: Any,
    delay: Any = False,
    quantisation: ArrayLike | None = None,
) -> KernelSystem:
    """The discrete-time version of a continuous controller block (see the module notes).

    Called by :func:`fjctl.smc.smc_controller`,
    :func:`fjctl.baselines.smc_do_controller` and
    :func:`fjctl.baselines.spc_ffc_controller` when given ``dt=Ts > 0``.

    Parameters
    ----------
    continuous : KernelSystem
        The continuous controller (its kernels are
        not used, only its declaration, parameters and signals).
    make : callable
        ``make(rk)``, the continuous block's kernel factory for robot
        kernels ``rk`` (see :func:`discrete_kernels`).
    dt : float
        Sampling period ``Ts > 0`` (s).
    delay : bool or int
        A one-sample computational delay (``True``), or one of ``delay``
        samples (see the module notes).
    quantisation : float or array_like, shape (n,), optional
        Encoder resolution of ``q`` and ``theta`` in rad per count
        (``2 pi / 2^N`` for a ``2^N``-count encoder); None (default): no
        quantisation.

    Returns
    -------
    KernelSystem
        ``dt = Ts``; the continuous block's inputs, outputs, states (then
        the held outputs ``<output>_held[i]`` with ``delay``) and
        parameters, plus ``<name>.Ts`` and, with quantisation,
        ``<name>.resolution``.

    Raises
    ------
    TypeError
        For a ``quantisation`` that is not
        a number or array of them.
    ValueError
        For ``dt`` not positive and finite, a ``delay`` that is not a bool
        or a non-negative integer, a non-positive or non-finite
        resolution, or a wrongly shaped one.
    """
    cont = continuous.block
    dt = float(as_timebase(dt, "dt"))
    robot = cont.info["robot"]
    n = robot.n
    delay, resolution = _check_options(dt, delay, quantisation, n)
    if not dt:
        raise ValueError(f"dt must be a positive sampling period for a discrete controller, "
                         f"got {dt!r}")
    quantised = resolution is not None
    contract: Contract = cont.info["contract"]
    dims = {"n": n, "np": len(robot.parameters), **_group_dims(contract, cont)}
    held = _held_groups(list(cont.outputs), n, delay) if delay else ()
    full = discrete_contract(contract, quantised=quantised, held=held)
    params = dict(cont.params)
    params["Ts"] = np.array([dt])
    if quantised:
        params["resolution"] = resolution
    _, signature = _stepper(contract, dims)
    assert cont.kernel_key is not None
    key = ("digital_controller", cont.kernel_key, quantised, delay, signature)
    inputs = list(cont.inputs)

    def factory(rk: Any) -> tuple[Any, Any, Any]:
        return discrete_kernels(make, rk, contract, dims, inputs, quantised=quantised,
                                delayed=delay)

    update, output = interpreted_pair(key, lambda: factory(robot.kernels())[:2])
    states = full.state_labels(dims)
    n_held = len(cont.outputs) * delay
    validators = dict(cont.validators)
    validators.update(full.validators(cont.name))
    validators["Ts"] = _ts_validator(cont.prefixed("Ts"), dt)
    assert cont.x0 is not None and cont.state_scale is not None and cont.state_bound is not None
    info = {k: v for k, v in cont.info.items() if k not in (RECIPE_KEY, "initializer")}
    info.update({"contract": full, "continuous": continuous, "delay": delay,
                 "quantisation": resolution, "discretisation": dict(
                     (base, STATE_DISCRETISATIONS[base].kind) for base, *_ in signature)})
    block = KernelBlock(
        name=cont.name,
        states=states,
        inputs=inputs,
        outputs=list(cont.outputs),
        update=update if states else None,
        output=output,
        params=params,
        feedthrough=not delay,
        kernel_key=key,
        x0=np.concatenate((cont.x0, np.zeros(n_held))),
        state_scale=np.concatenate((cont.state_scale, np.ones(n_held))),
        state_bound=np.concatenate((cont.state_bound, np.full(n_held, np.inf))),
        validators=validators,
        info=info,
        dt=dt,
    )
    sys = KernelSystem(block)

    def start(inputs: Any, *, W_s: ArrayLike | None = None, W_f: ArrayLike | None = None,
              params: Mapping[str, Any] | None = None) -> FloatArray:
        return initial_state(sys, inputs, W_s=W_s, W_f=W_f, params=params)

    # fjctl.smc.initial_state hands a discrete controller to this hook
    block.info["initial_state"] = start
    if states and (delay or quantised or callable(cont.info.get("initializer"))):
        # the start depends on the inputs at t = 0: closed_loop_x0 applies this
        def initializer(u0: Any, params: Mapping[str, Any] | None = None) -> FloatArray:
            return initial_state(sys, u0, params=params)

        block.info["initializer"] = initializer
    return sys


def _group_dims(contract: Contract, block: KernelBlock) -> dict[str, int]:
    """Named dimensions other than ``n``, ``np`` (RBF nodes) from the block's parameters."""
    dims: dict[str, int] = {}
    for p in contract.params:
        for d, size in zip(p.shape, block.params[p.key].shape, strict=True):
            if isinstance(d, str) and d not in ("n", "np"):
                dims[d] = int(size)
    for g in contract.states:
        for d in g.shape:
            if isinstance(d, str) and d not in dims and d not in ("n", "np"):
                dims[d] = 0
    return dims


def initial_state(
    sys: KernelSystem,
    inputs: Any,
    *,
    W_s: ArrayLike | None = None,
    W_f: ArrayLike | None = None,
    params: Mapping[str, Any] | None = None,
) -> FloatArray:
    """A discrete controller's initial state from its inputs at ``t = 0``.

    The controller's own states start as the continuous block's (its
    ``initializer``: the ``dh_s/dt`` filter at ``h_s(0)``, SMC+DO's
    ``sigma(0) = (M + J) dq(0)``) evaluated at the *measured* (quantised)
    inputs; with a delay the held outputs are those computed from
    the initial samples (a controller already running on them).

    Parameters
    ----------
    sys : KernelSystem
        A block from :func:`discrete_controller`.
    inputs : array_like or mapping
        Inputs at ``t = 0``, as for :func:`fjctl.smc.initial_state`.
    W_s, W_f : array_like, optional
        Initial RBF weights (sliding-mode controllers with RBF).
    params : mapping, optional
        The simulation's parameter overrides (prefixed keys).

    Returns
    -------
    ndarray
        Initial state in ``sys.state_labels`` order.
    """
    block = sys.block
    continuous: KernelSystem = block.info["continuous"]
    cont = continuous.block
    n = block.info["robot"].n
    u = np.array(input_vector(continuous, inputs, n), dtype=float)  # a copy: quantised below
    theta = block.pack(dict(params or {}))
    if block.info["quantisation"] is not None:
        res = theta[discrete_contract(cont.info["contract"], quantised=True).index("resolution")]
        for base in QUANTISED_SIGNALS:
            i = cont.inputs.index(f"{base}[0]")
            u[i : i + n] = quantise(u[i : i + n], res)
    smc_initial_state = cont.info.get("smc_initial_state")  # fjctl.smc.initial_state
    if smc_initial_state is not None:
        x = smc_initial_state(continuous, u, W_s=W_s, W_f=W_f, params=params)
    elif W_s is not None or W_f is not None:
        raise ValueError(f"block {block.name!r} has no RBF weights")
    elif callable(cont.info.get("initializer")):
        x = np.asarray(cont.info["initializer"](u, params=params), dtype=float)
    else:
        assert cont.x0 is not None
        x = cont.x0.copy()
    if block.info["delay"]:
        y = cont.output(0.0, x, u, cont.pack(dict(params or {})))
        x = np.concatenate((x, *[y] * block.info["delay"]))
    return x


def describe(sys: KernelSystem) -> str:
    """How a discrete controller advances each of its state groups (plain text).

    Parameters
    ----------
    sys : KernelSystem
        A block from :func:`discrete_controller`.

    Returns
    -------
    str
    """
    block = sys.block
    lines = [f"{block.name}: discrete, Ts = {block.dt!r} s, delay = {block.info['delay']}, "
             f"quantisation = {block.info['quantisation']}"]
    for base in block.info["discretisation"]:
        rule = STATE_DISCRETISATIONS[base]
        lines.append(f"  {base}: {rule.kind} ({rule.reason})")
    return "\n".join(lines)
