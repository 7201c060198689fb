"""Kernel blocks: python-control systems whose numerics are plain array functions.

Every fjctl block (plant, reference, controllers, estimators, signals) is a
:class:`KernelSystem`, a :class:`control.NonlinearIOSystem` built from a
:class:`KernelBlock`: the block's update and output functions written as
``f(t, x, u, theta)`` on float64 arrays, where ``theta`` is a tuple of
float64 arrays (the block's parameters, in a fixed order).  They are the
interpreted twin of the block's C (:mod:`fjctl.ccore.emitters`): a diagram
built with :func:`control.interconnect` runs them block by block, and the
C of :func:`fjctl.fused.fuse` and :func:`fjctl.simulate` is checked against
them.

Parameters and python-control
------------------------------
A block's parameters appear in ``sys.params`` under keys prefixed with the
block name, ``"<name>.<key>"`` (for example ``"smc.eps_s"``), because
:func:`control.interconnect` merges the parameters of all subsystems into
one flat dictionary: prefixed keys never collide.  Values passed with
``control.input_output_response(..., params={...})`` override them; the
parameter tuple is packed (and validated) once per simulation, in
``_update_params``, not in every right-hand-side call.

Output functions have no side effects (python-control may evaluate them
several times per step), and adaptive quantities are states.

Checked and raw kernels
-----------------------
``block.update`` and ``block.output`` check their arguments: ``x`` must
have one entry per state, ``u`` one per input, and ``theta`` the block's
parameter shapes; otherwise they raise :class:`KernelArgumentError` (a
ValueError) naming the block, the argument, and the expected and actual
lengths.  The unchecked kernels are ``block.raw_update`` and
``block.raw_output``: time those to measure a kernel alone.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from ._linearize import NamedLinearization
from ._validate import as_float_array

__all__ = [
    "KernelArgumentError",
    "KernelBlock",
    "KernelSystem",
    "base_name",
    "indexed",
    "input_vector",
    "kernel_block_of",
    "kernels_from_evaluate",
    "interpreted_pair",
    "no_update",
]

_INTERPRETED: dict[tuple[Any, ...], tuple[Any, ...]] = {}


class KernelArgumentError(ValueError):
    """A kernel called with an argument of the wrong length.

    Raised as
    ``KernelArgumentError(where, argument, expected, got)``.
    """

    def __str__(self) -> str:
        if len(self.args) == 4:
            where, argument, expected, got = self.args
            return f"{where}: {argument} must have length {expected}, got length {got}"
        return super().__str__()


def _theta_labels(block_name: str, keys: list[str]) -> list[str]:
    return [f"theta[{i}] (parameter {block_name}.{k})" for i, k in enumerate(keys)]


def _python_checked(
    raw: Callable[..., Any], where: str, nx: int, nu: int,
    theta_shapes: tuple[tuple[int, ...], ...], theta_labels: list[str],
) -> Callable[..., Any]:
    """``raw`` behind a Python check of the lengths of ``x``, ``u`` and ``theta``."""
    # A block's theta is the tuple KernelBlock.pack made once per simulation
    # (and validated then); checking the same tuple again on every
    # right-hand-side call would cost more than a small kernel.
    last_checked: list[Any] = [None]

    def checked(t: float, x: Any, u: Any, theta: Any) -> Any:
        for label, arr, expected in (("x", x, nx), ("u", u, nu)):
            if not isinstance(arr, np.ndarray):
                raise TypeError(f"{where}: {label} must be a float64 numpy array, "
                                f"got {type(arr).__name__}")
            if arr.ndim != 1:
                raise ValueError(f"{where}: {label} must be 1-D of length {expected}, "
                                 f"got shape {arr.shape}")
            if arr.shape[0] != expected:
                raise KernelArgumentError(where, label, expected, arr.shape[0])
        if theta is not last_checked[0]:
            _check_theta(where, theta, theta_shapes, theta_labels)
            last_checked[0] = theta
        return raw(t, x, u, theta)

    checked._fjctl_raw = raw  # type: ignore[attr-defined]
    checked.__doc__ = getattr(raw, "__doc__", None)
    return checked


def _check_theta(
    where: str, theta: Any, shapes: tuple[tuple[int, ...], ...], labels: list[str]
) -> None:
    if not isinstance(theta, tuple) or len(theta) != len(shapes):
        raise TypeError(
            f"{where}: theta must be a tuple of {len(shapes)} arrays (from block.pack), "
            f"got {type(theta).__name__}"
            + (f" of length {len(theta)}" if isinstance(theta, tuple) else "")
        )
    for label, arr, shape in zip(labels, theta, shapes, strict=True):
        if not isinstance(arr, np.ndarray) or arr.shape != shape:
            got = arr.shape if isinstance(arr, np.ndarray) else type(arr).__name__
            raise ValueError(f"{where}: {label} must have shape {shape}, got {got}")


def kernels_from_evaluate(evaluate: Callable[..., Any]) -> tuple[Any, Any, Any]:
    """``(update, output, evaluate)`` of a block from its one-pass ``evaluate``.

    ``evaluate(t, x, u, theta)`` returns ``(dx/dt, y)``: a control law
    written once for both.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(t, x, u, theta) -> (dx/dt, y)``.

    Returns
    -------
    update, output, evaluate : callable
        ``update`` returns ``evaluate(...)[0]``, ``output`` returns
        ``evaluate(...)[1]``.
    """

    def update(t, x, u, theta):
        return evaluate(t, x, u, theta)[0]

    def output(t, x, u, theta):
        return evaluate(t, x, u, theta)[1]

    return update, output, evaluate


def interpreted_pair(
    key: tuple[Any, ...],
    factory: Callable[[], tuple[Callable[..., Any], ...]],
) -> tuple[Callable[..., Any], ...]:
    """The interpreted (Python) kernels of a block type, built once per ``key`` in this process.

    A kernel factory makes closures (over the arm's generated functions and
    the block's options): building them again for each block of the same
    type would grow the memory of a process that builds many blocks (a
    study builds several per run), and the C emitters key their code on the
    same ``key``.

    Parameters
    ----------
    key : tuple
        Hashable description of the block's structure (its ``kernel_key``).
    factory : callable
        ``factory()`` returns the kernels (closures over ``robot.kernels()``,
        say); called only on a miss of the memo.

    Returns
    -------
    tuple of callable
        The kernels (the same objects for the same ``key``).
    """
    kernels = _INTERPRETED.get(key)
    if kernels is None:
        kernels = tuple(factory())
        _INTERPRETED[key] = kernels
    return kernels


def base_name(label: str) -> str:
    """The base of a signal label: ``"q"`` for ``"q[1]"``, the label itself if not indexed.

    Parameters
    ----------
    label : str

    Returns
    -------
    str
    """
    return label.split("[", 1)[0]


def indexed(base: str, n: int) -> list[str]:
    """Indexed signal names ``base[i]`` for ``i`` in ``range(n)`` (python-control style).

    Parameters
    ----------
    base : str
        Signal name, e.g. ``"q"``.
    n : int
        Number of entries.

    Returns
    -------
    list of str
        ``["base[0]", ..., "base[n-1]"]``.

    Examples
    --------
    >>> from fjctl.blocks import indexed
    >>> indexed("q", 2)
    ['q[0]', 'q[1]']
    """
    return [f"{base}[{i}]" for i in range(n)]


def no_update(t: float, x: np.ndarray, u: np.ndarray, theta: tuple) -> np.ndarray:
    """Update kernel of a static block: the empty state derivative.

    Parameters
    ----------
    t : float
        Time (unused).
    x, u : ndarray
        State (empty) and input (unused).
    theta : tuple of ndarray
        Block parameters (unused).

    Returns
    -------
    ndarray, shape (0,)
    """
    return np.zeros(0)


@dataclass
class KernelBlock:
    """What a block is, independent of python-control.

    Parameters
    ----------
    name : str
        Block name (prefix of its parameter keys).
    states, inputs, outputs : list of str
        Signal labels.
    output : callable
        ``output(t, x, u, theta) -> y``.
    update : callable, optional
        ``update(t, x, u, theta) -> dx/dt``; omit for a static block.
    params : dict
        Parameter defaults by (unprefixed) key, in kernel order; each value
        is converted to a float64 array of fixed shape.
    feedthrough : bool
        Whether ``output`` depends on ``u`` (orders evaluation when fused).
    kernel_key : tuple, optional
        A stable description of everything the block's law depends on (made
        of strings, numbers and tuples, the same in every process): what the
        C emitters (:mod:`fjctl.ccore.emitters`) recognise the block type
        by.  None (a user's block): no C, the compiled diagram calls the
        block back into Python.
    x0 : ndarray, optional
        The block's natural initial state (for example ``P(0)`` of an EKF).
    state_scale : ndarray, optional
        Typical magnitude of each state (ones by default); scales the
        absolute tolerance of :func:`fjctl.closedloop.simulate`.
    state_bound : ndarray, optional
        Largest physically meaningful magnitude of each state (``inf``, no
        bound, by default): :func:`fjctl.closedloop.simulate` stops with a
        ``SimulationError`` when a state leaves ``[-bound, bound]``.
    validators : dict, optional
        Per-key checks ``f(value) -> None`` raising ValueError.
    info : dict, optional
        Free-form metadata (the robot, the options the block was built
        with); read by helpers such as :func:`fjctl.smc.initial_state`.
    direct_inputs : list of str, optional
        For a feedthrough block whose outputs depend on some of its inputs
        only, those inputs (a discrete EKF's estimate depends on the
        measurement of the same sample, not on the torque it predicts
        with).  Orders a fused diagram's evaluation without reporting an
        algebraic loop that is not there.  None: every input, if
        ``feedthrough``.
    dt : float
        Timebase, python-control's convention: ``0`` (default) for a
        continuous-time block, whose ``update`` returns ``dx/dt``; a
        sampling period ``Ts > 0`` for a discrete-time block, whose
        ``update(t, x, u, theta)`` returns the state at the next sample
        ``t + Ts`` (see :mod:`fjctl.digital`).
    """

    name: str
    states: list[str]
    inputs: list[str]
    outputs: list[str]
    output: Callable[..., Any]
    update: Callable[..., Any] | None = None
    params: dict[str, Any] = field(default_factory=dict)
    feedthrough: bool = True
    kernel_key: tuple[Any, ...] | None = None
    x0: np.ndarray | None = None
    state_scale: np.ndarray | None = None
    state_bound: np.ndarray | None = None
    validators: dict[str, Callable[[np.ndarray], None]] = field(default_factory=dict)
    info: dict[str, Any] = field(default_factory=dict)
    direct_inputs: list[str] | None = None
    dt: float = 0.0
    raw_update: Callable[..., Any] | None = field(default=None, init=False, repr=False)
    raw_output: Callable[..., Any] = field(default=None, init=False, repr=False)  # type: ignore[assignment]

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name or "." in self.name:
            raise ValueError(f"block name must be a non-empty string without dots, "
                             f"got {self.name!r}")
        for label, labels in (("states", self.states), ("inputs", self.inputs),
                              ("outputs", self.outputs)):
            if not isinstance(labels, (list, tuple)) or not all(
                isinstance(x, str) for x in labels
            ):
                raise TypeError(f"{label} of block {self.name!r} must be a list of strings")
        if not callable(self.output):
            raise TypeError(f"output of block {self.name!r} must be callable, "
                            f"got {type(self.output).__name__}")
        if self.update is not None and not callable(self.update):
            raise TypeError(f"update of block {self.name!r} must be callable or None, "
                            f"got {type(self.update).__name__}")
        # Parameters are arrays of at least one dimension (scalars become
        # shape (1,)), so that they lie in the C params struct as arrays.
        self.params = {
            k: np.atleast_1d(as_float_array(v, f"parameter {self.prefixed(k)!r}", finite=False))
            for k, v in self.params.items()
        }
        if self.x0 is None:
            self.x0 = np.zeros(len(self.states))
        self.x0 = as_float_array(self.x0, f"x0 of block {self.name!r}",
                                 shape=(len(self.states),))
        if self.state_scale is None:
            self.state_scale = np.ones(len(self.states))
        self.state_scale = as_float_array(self.state_scale, f"state_scale of block {self.name!r}")
        if self.state_scale.shape != (len(self.states),) or np.any(self.state_scale <= 0):
            raise ValueError(f"state_scale of block {self.name!r} must be positive, one per state")
        bound = np.full(len(self.states), np.inf) if self.state_bound is None else self.state_bound
        self.state_bound = np.asarray(bound, dtype=float)
        if self.state_bound.shape != (len(self.states),) or not np.all(self.state_bound > 0):
            raise ValueError(
                f"state_bound of block {self.name!r} must be positive (inf for none), one per state"
            )
        dt = self.dt
        if isinstance(dt, bool) or not isinstance(dt, (int, float, np.floating, np.integer)) \
                or not np.isfinite(dt) or dt < 0:
            raise ValueError(f"dt of block {self.name!r} must be 0 (continuous time) or a "
                             f"positive sampling period in seconds, got {dt!r}")
        self.dt = float(dt)
        if self.direct_inputs is not None:
            unknown = [x for x in self.direct_inputs if x not in self.inputs]
            if not self.feedthrough or unknown:
                raise ValueError(
                    f"direct_inputs of block {self.name!r} must be inputs of a feedthrough "
                    f"block; not inputs: {unknown}" if unknown else
                    f"direct_inputs of block {self.name!r} needs feedthrough=True")
            self.direct_inputs = list(self.direct_inputs)
        self._wrap_kernels()

    def _wrap_kernels(self) -> None:
        """Keep the given kernels as ``raw_*`` and expose argument-checking ones."""
        # A block rebuilt from a checked kernel (dataclasses.replace) keeps
        # the raw one underneath, never a check of a check.
        raw_update = getattr(self.update, "_fjctl_raw", self.update)
        raw_output = getattr(self.output, "_fjctl_raw", self.output)
        self.raw_update, self.raw_output = raw_update, raw_output
        nx, nu = len(self.states), len(self.inputs)
        shapes = tuple(v.shape for v in self.params.values())
        labels = _theta_labels(self.name, list(self.params))
        for kind, raw in (("update", raw_update), ("output", raw_output)):
            if raw is None:
                continue
            where = f"block {self.name!r} {kind}"
            setattr(self, kind, _python_checked(raw, where, nx, nu, shapes, labels))

    def prefixed(self, key: str) -> str:
        """The key of parameter ``key`` in ``sys.params``: ``"<name>.<key>"``."""
        return f"{self.name}.{key}"

    def pack(self, params: Mapping[str, Any]) -> tuple[np.ndarray, ...]:
        """The parameter tuple ``theta`` from a (merged) params dictionary.

        Raises
        ------
        ValueError
            For a value of the wrong shape or a non-finite value, naming the key.
        """
        theta = []
        for key, default in self.params.items():
            full = self.prefixed(key)
            value = params.get(full, default) if params else default
            arr = as_float_array(value, f"parameter {full!r}", finite=False)
            if arr.shape != default.shape:
                if arr.size == 1 and default.ndim <= 1 and default.size > 0:
                    arr = np.full(default.shape, float(arr.reshape(-1)[0]))
                else:
                    raise ValueError(
                        f"parameter {full!r} must have shape {default.shape}, got {arr.shape}"
                    )
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"parameter {full!r} must be finite, got {arr}")
            check = self.validators.get(key)
            if check is not None:
                check(arr)
            theta.append(np.ascontiguousarray(arr))
        return tuple(theta)


class KernelSystem(NamedLinearization, ct.NonlinearIOSystem):
    """A :class:`control.NonlinearIOSystem` evaluated through a :class:`KernelBlock`.

    Parameters
    ----------
    block : KernelBlock
        The block's kernels, signals and parameter defaults.
    **kwargs
        Passed to :class:`control.NonlinearIOSystem` (for example ``dt``).

    Notes
    -----
    ``sys.params`` holds the block's parameters under prefixed keys.  The
    parameter tuple is packed once per call of ``_update_params`` (python-
    control calls it once per simulation), so right-hand-side calls pass the
    packed arrays straight to the kernels.
    """

    def __init__(self, block: KernelBlock, **kwargs: Any) -> None:
        if not isinstance(block, KernelBlock):
            raise TypeError(f"block must be a KernelBlock, got {type(block).__name__}")
        self.block = block
        # A discrete block's kernels step by block.dt, so its system's
        # timebase is that period; a continuous or static block may be given
        # python-control's timebase (0, a period, True or None: a reference
        # sampled by a discrete loop).
        dt = kwargs.pop("dt", block.dt)
        if block.dt > 0 and dt != block.dt:
            raise ValueError(f"block {block.name!r} is discrete with dt = {block.dt}; "
                             f"its system's dt must be the same, got {dt!r}")
        self._theta = block.pack({})
        update = block.update

        # block.update/block.output check the lengths of x and u (see the
        # module notes), so a wrong-length state never reaches a kernel.
        def updfcn(t: float, x: Any, u: Any, params: Mapping[str, Any]) -> np.ndarray:
            assert update is not None
            return update(t, _f64(x), _f64(u), block.pack(params))

        def outfcn(t: float, x: Any, u: Any, params: Mapping[str, Any]) -> np.ndarray:
            return block.output(t, _f64(x), _f64(u), block.pack(params))

        super().__init__(
            updfcn if update is not None else None,
            outfcn,
            params={block.prefixed(k): v.copy() for k, v in block.params.items()},
            states=list(block.states) if block.states else None,
            inputs=list(block.inputs),
            outputs=list(block.outputs),
            name=block.name,
            dt=dt,
            **kwargs,
        )

    def _update_params(self, params: Mapping[str, Any] | None) -> None:
        super()._update_params(params)
        self._theta = self.block.pack(self._current_params)

    def _rhs(self, t: float, x: Any, u: Any) -> np.ndarray:
        assert self.block.update is not None
        return self.block.update(t, _f64(x), _f64(u), self._theta)

    def _out(self, t: float, x: Any, u: Any) -> np.ndarray:
        return self.block.output(t, _f64(x), _f64(u), self._theta)

    @property
    def x0(self) -> np.ndarray:
        """The block's natural initial state (zeros unless the block defines one)."""
        assert self.block.x0 is not None
        return self.block.x0.copy()

    def __reduce_ex__(self, protocol: Any) -> Any:
        # The kernels are closures over the robot's generated module, which
        # neither pickle nor deep-copy: a block made by an fjctl factory
        # pickles and copies as that factory call, then restores its name and
        # current params (fjctl.contract.block_factory).  Other blocks keep
        # the default reduction.
        from .contract import reduce_block

        reduced = reduce_block(self)
        return reduced if reduced is not None else super().__reduce_ex__(protocol)


def _f64(v: Any) -> np.ndarray:
    if isinstance(v, np.ndarray) and v.dtype == np.float64:
        arr = v  # what python-control passes: no conversion, no copy
    else:
        arr = as_float_array(v, "state or input", finite=False)
    return arr if arr.ndim == 1 else arr.reshape(-1)


def kernel_block_of(sys: Any) -> KernelBlock:
    """The :class:`KernelBlock` behind a block, or TypeError for a foreign system.

    Parameters
    ----------
    sys : control.InputOutputSystem
        A block made by an fjctl factory.

    Returns
    -------
    KernelBlock

    Raises
    ------
    TypeError
        If ``sys`` is not an fjctl kernel block.
    """
    block = getattr(sys, "block", None)
    if not isinstance(block, KernelBlock):
        raise TypeError(
            f"system {getattr(sys, 'name', sys)!r} is not an fjctl kernel block; "
            "only diagrams made of fjctl blocks can be fused"
        )
    return block


def input_vector(sys: ct.InputOutputSystem, inputs: Any, n: int) -> np.ndarray:
    """A block's input vector from an array or a mapping ``{"q": ..., ...}``.

    Parameters
    ----------
    sys : control.InputOutputSystem
        The block, with indexed input labels (``q[0], q[1], ...``) that set
        the order.
    inputs : array_like or mapping
        The vector itself, or one value (scalar or per joint) per input base.
    n : int
        Joints.

    Returns
    -------
    ndarray
        In ``sys.input_labels`` order.

    Raises
    ------
    ValueError
        For a missing base, a value of the wrong length, or a non-finite entry.
    """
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
