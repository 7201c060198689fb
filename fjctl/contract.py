"""The kernel contract: what a block type declares about its parameters and states.

Every fjctl block evaluates ``update(t, x, u, theta)`` and ``output(t, x,
u, theta)``, where ``theta`` is a tuple of float64 arrays in a fixed order
(see :mod:`fjctl.blocks`).  That order, the parameters' shapes, their
checks and their meaning are *declared* once per block type as a
:class:`Contract`, a sequence of :class:`Param` entries (and of
:class:`States` groups for the state vector).  From the declaration come

* the keys of ``sys.params`` (``"<name>.<key>"``) in kernel order
  (:meth:`Contract.values`, converted and checked, for
  :class:`fjctl.blocks.KernelBlock`'s ``params``);
* the checks :meth:`fjctl.blocks.KernelBlock.pack` applies to overridden
  values (:meth:`Contract.validators`);
* the named view the laws read ``theta`` through (:meth:`Contract.named`:
  ``P.eps_s``), and the C struct with the same field names the C laws read
  (``P->eps_s``, :func:`fjctl.ccore.emitters.params_struct`);
* the integer positions of each key in ``theta`` (:meth:`Contract.index`);
* the state labels (:meth:`Contract.state_labels`);
* a description of the block's parameters (:meth:`Contract.describe`).

Adding a gain to a control law is then one :class:`Param` with a
``default`` in the declaration, one ``P.<key>`` in the Python law and one
``P-><key>`` in its C twin.

The robot model
---------------
Blocks built on a :class:`fjctl.robot.FlexibleJointRobot` start their
contract with :data:`MODEL` (``p, K, J, scale``), so ``theta[0:4]`` are the
trailing arguments of every robot kernel (:meth:`fjctl.robot.FlexibleJointRobot.kernels`);
:func:`model_values` gives the values for a robot and :func:`model_args`
reads them back inside a kernel.

Rebuilding blocks (copy and pickle)
-----------------------------------
A block's kernels are closures over compiled code and over the robot's
generated module, which neither pickle nor deep-copy.  Public block
factories are therefore decorated with :func:`block_factory`, which records
on the block how it was built (the factory and its arguments);
:class:`fjctl.blocks.KernelSystem` pickles and copies as that call
(:func:`reduce_block`), and restores the block's name and current
``sys.params`` after rebuilding it.

Diagrams (:func:`control.interconnect`, :func:`fjctl.closed_loop`) hold two
closures python-control defines in ``InterconnectedSystem.__init__``; importing
fjctl registers (with :mod:`copyreg`) a reduction of
:class:`control.InterconnectedSystem` that pickles everything else and
defines those two functions again on loading.  Its subsystems pickle by
their own rules, so a diagram pickles when all its blocks do.
"""

from __future__ import annotations

import copyreg
import functools
import keyword
from collections import namedtuple
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, TypeVar

import control as ct
import numpy as np

from ._validate import as_float_array

__all__ = [
    "CHECKS",
    "MODEL",
    "MODEL_POSITIONS",
    "Contract",
    "Param",
    "Recipe",
    "States",
    "block_factory",
    "combine",
    "model_args",
    "model_dims",
    "model_values",
    "rebuild_block",
    "reduce_block",
    "spd_problem",
    "window_problem",
]

_F = TypeVar("_F", bound=Callable[..., Any])

#: Checks a parameter may declare: every entry positive, non-negative, any
#: finite value, (for a square matrix) symmetric positive definite, or (for
#: a shape ``(2,)`` time window ``[start, stop]``) ``start < stop``.
CHECKS: tuple[str, ...] = ("positive", "nonnegative", "finite", "spd", "window")

#: Key under which :func:`block_factory` records a block's :class:`Recipe`
#: in ``block.info``.
RECIPE_KEY = "recipe"


def _resolve(shape: tuple[str | int, ...], dims: Mapping[str, int], what: str) -> tuple[int, ...]:
    """``shape`` with its named dimensions looked up in ``dims``."""
    out = []
    for d in shape:
        if isinstance(d, str):
            if d not in dims:
                raise ValueError(f"{what}: dimension {d!r} not given (have {sorted(dims)})")
            out.append(int(dims[d]))
        else:
            out.append(int(d))
    return tuple(out)


@dataclass(frozen=True)
class Param:
    """One declared block parameter.

    Parameters
    ----------
    key : str
        Unprefixed key (``sys.params`` holds it as ``"<block name>.<key>"``).
    doc : str
        One-line meaning, with the paper's equation where there is one.
    shape : tuple of str or int
        Shape, with named dimensions resolved per block: ``"n"`` (joints)
        and whatever else the block names (``"m_s"`` RBF nodes, ``"np"``
        arm parameters, ...).  ``()`` is not allowed: scalars are shape
        ``(1,)`` so that a fused diagram can pass every parameter as a view
        of one flat vector.
    check : str
        One of :data:`CHECKS`; applied when the block is built and to every
        override passed through ``params=``.
    argument : str, optional
        The factory argument that supplies the value, named in errors
        raised while building (default: ``key``).
    default : float, optional
        Value used when the factory supplies none (broadcast to the shape).
    """

    key: str
    doc: str
    shape: tuple[str | int, ...] = ("n",)
    check: str = "positive"
    argument: str | None = None
    default: float | None = None

    def __post_init__(self) -> None:
        if (not isinstance(self.key, str) or not self.key.isidentifier()
                or keyword.iskeyword(self.key) or self.key.startswith("_")):
            # the key is a field name in Python (Contract.named) and in C
            raise ValueError("Param key must be an identifier that is no Python keyword "
                             f"and does not start with '_', got {self.key!r}")
        if self.check not in CHECKS:
            raise ValueError(f"Param {self.key!r}: check must be one of {CHECKS}, "
                             f"got {self.check!r}")
        if not isinstance(self.shape, tuple) or not self.shape or not all(
            isinstance(d, (str, int)) and not isinstance(d, bool) for d in self.shape
        ):
            raise ValueError(f"Param {self.key!r}: shape must be a non-empty tuple of "
                             f"dimension names or ints, got {self.shape!r}")
        if self.check == "spd" and (len(self.shape) != 2 or self.shape[0] != self.shape[1]):
            raise ValueError(f"Param {self.key!r}: an 'spd' parameter must be square, "
                             f"got shape {self.shape!r}")
        if self.check == "window" and self.shape != (2,):
            raise ValueError(f"Param {self.key!r}: a 'window' parameter has shape (2,), "
                             f"got shape {self.shape!r}")

    @property
    def label(self) -> str:
        """The name errors use while building: the factory argument, else the key."""
        return self.argument or self.key

    def resolve(self, dims: Mapping[str, int]) -> tuple[int, ...]:
        """The concrete shape for the block's dimensions ``dims``.

        Parameters
        ----------
        dims : mapping
            Sizes of the named dimensions.

        Returns
        -------
        tuple of int
        """
        return _resolve(self.shape, dims, f"Param {self.key!r}")


@dataclass(frozen=True)
class States:
    """A group of states of a block.

    Parameters
    ----------
    base : str
        Label stem.
    doc : str
        One-line meaning.
    shape : tuple of str or int
        ``(rows,)`` for labels ``base[i]``, ``(rows, cols)`` for ``base[i,j]``
        row-major; dimensions named as in :class:`Param`.
    upper : bool
        For a square ``(rows, rows)`` group, only the upper triangle
        ``base[i,j]``, ``i <= j``, row by row (a symmetric matrix).
    """

    base: str
    doc: str
    shape: tuple[str | int, ...] = ("n",)
    upper: bool = False

    def __post_init__(self) -> None:
        if not isinstance(self.shape, tuple) or len(self.shape) not in (1, 2):
            raise ValueError(f"States {self.base!r}: shape must be (rows,) or (rows, cols), "
                             f"got {self.shape!r}")
        if self.upper and (len(self.shape) != 2 or self.shape[0] != self.shape[1]):
            raise ValueError(f"States {self.base!r}: an upper triangle needs a square shape, "
                             f"got {self.shape!r}")

    def labels(self, dims: Mapping[str, int]) -> list[str]:
        """State labels for the block's dimensions ``dims``."""
        size = _resolve(self.shape, dims, f"States {self.base!r}")
        if len(size) == 1:
            return [f"{self.base}[{i}]" for i in range(size[0])]
        rows, cols = size
        if self.upper:
            return [f"{self.base}[{i},{j}]" for i in range(rows) for j in range(i, cols)]
        return [f"{self.base}[{i},{j}]" for i in range(rows) for j in range(cols)]


#: The nominal (or true) robot model every robot-based block carries first.
MODEL: tuple[Param, ...] = (
    Param("p", "arm parameter vector of the generated model (M, C, G of (1))",
          shape=("np",), check="finite"),
    Param("K", "joint stiffness diagonal (N m/rad), (1)-(3)"),
    Param("J", "motor inertia diagonal (kg m^2), (2)"),
    Param("scale", "factors on M, C, G (model uncertainty of Section 7)", shape=(3,)),
)


#: Positions of ``p, K, J, scale`` in ``theta`` of a block whose contract
#: starts with :data:`MODEL`.
MODEL_POSITIONS: tuple[int, int, int, int] = (0, 1, 2, 3)


def model_values(robot: Any) -> dict[str, np.ndarray]:
    """The :data:`MODEL` parameter values of a robot, in kernel order.

    Parameters
    ----------
    robot : FlexibleJointRobot

    Returns
    -------
    dict
        ``{"p": ..., "K": ..., "J": ..., "scale": ...}``.
    """
    return {"p": robot.parameters, "K": robot.K, "J": robot.J, "scale": robot.scale}


def model_dims(robot: Any) -> dict[str, int]:
    """The dimensions :data:`MODEL` needs for a robot.

    Parameters
    ----------
    robot : FlexibleJointRobot

    Returns
    -------
    dict
        ``{"n": joints, "np": length of the arm parameter vector}``.
    """
    return {"n": int(robot.n), "np": int(len(robot.parameters))}
def model_args(theta: Any) -> Any:
    """The robot model's arrays in a block's parameter tuple.

    Parameters
    ----------
    theta : tuple of ndarray
        The packed parameters of a block whose contract starts with :data:`MODEL`.

    Returns
    -------
    p, K, J, scale : ndarray
        The trailing arguments of every robot kernel
        (:meth:`fjctl.robot.FlexibleJointRobot.kernels`).
    """
    return theta[0], theta[1], theta[2], theta[3]


def window_problem(arr: np.ndarray) -> str | None:
    """Why a pair ``[start, stop]`` is not a time window.

    Parameters
    ----------
    arr : ndarray, shape (2,)

    Returns
    -------
    str or None
        ``"not finite"``, ``"reversed"`` (``start > stop``), ``"empty"``
        (``start == stop``), or None for a window ``start < stop``.
    """
    if arr.shape != (2,):
        return f"shape {arr.shape}, not (2,)"
    if not np.all(np.isfinite(arr)):
        return "not finite"
    if arr[0] == arr[1]:
        return "empty"
    if arr[0] > arr[1]:
        return "reversed"
    return None


def spd_problem(arr: np.ndarray) -> str | None:
    """Why a square matrix is not symmetric positive definite.

    Parameters
    ----------
    arr : ndarray, shape (m, m)

    Returns
    -------
    str or None
        ``"symmetric"`` (asymmetric beyond round-off), ``"positive definite"``
        (no Cholesky factor), or None if ``arr`` is SPD.
    """
    tol = 1e-12 * max(1.0, float(np.max(np.abs(arr)))) if arr.size else 0.0
    if np.max(np.abs(arr - arr.T), initial=0.0) > tol:
        return "symmetric"
    try:
        np.linalg.cholesky(arr)
    except np.linalg.LinAlgError:
        return "positive definite"
    return None


def _checker(check: str, full_key: str) -> Callable[[np.ndarray], None] | None:
    """The override check of one parameter (None: finiteness only, done by ``pack``)."""
    if check == "positive":
        def positive(arr: np.ndarray) -> None:
            if np.any(~(arr > 0)):
                raise ValueError(f"parameter {full_key!r} must be positive, got {arr}")
        return positive
    if check == "nonnegative":
        def nonnegative(arr: np.ndarray) -> None:
            if np.any(~(arr >= 0)):
                raise ValueError(f"parameter {full_key!r} must be non-negative, got {arr}")
        return nonnegative
    if check == "window":
        def window(arr: np.ndarray) -> None:
            problem = window_problem(arr)
            if problem is not None:
                raise ValueError(f"parameter {full_key!r} must be a time window [start, stop] "
                                 f"with start < stop, got {arr} ({problem})")
        return window
    if check == "spd":
        def spd(arr: np.ndarray) -> None:
            problem = spd_problem(arr)
            if problem is not None:
                raise ValueError(f"parameter {full_key!r} must be {problem}, got {arr}")
        return spd
    return None


class Contract:
    """The declared parameters (in ``theta`` order) and states of a block type.

    Parameters
    ----------
    block_type : str
        Name of the block type (for messages and :meth:`describe`).
    params : iterable of Param
        The parameters, in kernel order.  Keys must be unique.
    states : iterable of States, optional
        The state groups, in state-vector order.

    Examples
    --------
    >>> from fjctl.contract import Contract, Param, States
    >>> c = Contract("lowpass", [Param("tau", "time constant (s)")],
    ...              [States("y", "filtered signal")])
    >>> c.keys, c.index("tau")
    (('tau',), 0)
    >>> c.values({"n": 2}, tau=0.1)["tau"]
    array([0.1, 0.1])
    >>> c.state_labels({"n": 2})
    ['y[0]', 'y[1]']
    """

    def __init__(
        self, block_type: str, params: Iterable[Param], states: Iterable[States] = ()
    ) -> None:
        self.block_type = str(block_type)
        self.params: tuple[Param, ...] = tuple(params)
        self.states: tuple[States, ...] = tuple(states)
        for p in self.params:
            if not isinstance(p, Param):
                raise TypeError(f"contract {block_type!r}: params must be Param entries, "
                                f"got {type(p).__name__}")
        keys = [p.key for p in self.params]
        dupes = sorted({k for k in keys if keys.count(k) > 1})
        if dupes:
            raise ValueError(f"contract {block_type!r}: duplicate parameter keys {dupes}")
        model_keys = [p.key for p in MODEL]
        if any(k in keys for k in model_keys) and keys[:len(model_keys)] != model_keys:
            # Robot kernels read the model at MODEL_POSITIONS.
            raise ValueError(f"contract {block_type!r}: the model parameters "
                             f"{model_keys} must come first, in that order")
        self._index = {k: i for i, k in enumerate(keys)}
        self._by_key = {p.key: p for p in self.params}
        typename = "".join(c if c.isalnum() else "_" for c in self.block_type) or "block"
        self._named: Any = namedtuple(f"{typename}_params", keys)  # type: ignore[misc]

    @property
    def keys(self) -> tuple[str, ...]:
        """Parameter keys in ``theta`` order."""
        return tuple(p.key for p in self.params)

    def __contains__(self, key: object) -> bool:
        return key in self._index

    def __repr__(self) -> str:
        return f"Contract({self.block_type!r}, keys={self.keys})"

    def param(self, key: str) -> Param:
        """The declaration of ``key`` (KeyError naming the valid keys if absent)."""
        try:
            return self._by_key[key]
        except KeyError:
            raise KeyError(f"{self.block_type} has no parameter {key!r}; "
                           f"its parameters are {', '.join(self.keys)}") from None

    def index(self, key: str) -> int:
        """Position of ``key`` in ``theta`` (KeyError if the block has no such parameter)."""
        self.param(key)
        return self._index[key]

    def named(self, theta: Sequence[Any]) -> Any:
        """The parameter arrays of ``theta`` by name: ``P = contract.named(theta); P.eps_s``.

        The laws read their parameters through this view, as their C twins
        read the fields of the block's parameter struct; a parameter the
        block was built without is absent (``getattr(P, key, None)``).

        Parameters
        ----------
        theta : sequence of ndarray
            The block's parameters in kernel order
            (:meth:`fjctl.blocks.KernelBlock.pack`).  A block that wraps this
            one may append parameters of its own (the digital controller's
            ``Ts``, :mod:`fjctl.digital.controllers`): only the first
            ``len(keys)`` arrays are read.

        Returns
        -------
        namedtuple
            Fields :attr:`keys`, the arrays of ``theta`` themselves (no copies).

        Raises
        ------
        ValueError
            If ``theta`` holds fewer arrays than the contract declares.

        Examples
        --------
        >>> import numpy as np
        >>> from fjctl.contract import Contract, Param
        >>> c = Contract("lowpass", [Param("tau", "time constant (s)"),
        ...                          Param("gain", "gain", default=1.0)])
        >>> P = c.named(tuple(c.values({"n": 2}, tau=0.1).values()))
        >>> P.tau, P.gain
        (array([0.1, 0.1]), array([1., 1.]))
        """
        count = len(self.params)
        if len(theta) < count:
            raise ValueError(f"{self.block_type}: theta holds {len(theta)} arrays, the "
                             f"contract declares {count} ({', '.join(self.keys)})")
        return self._named._make(theta[:count] if len(theta) > count else theta)

    def find(self, key: str) -> int:
        """Position of ``key`` in ``theta``, or -1 if absent.

        A kernel branch guarded by a flag that is off (a parameter the
        block was built without) may carry -1: the index is never used.
        """
        return self._index.get(key, -1)

    def values(self, dims: Mapping[str, int], **values: Any) -> dict[str, np.ndarray]:
        """Every declared parameter's value, converted, checked and in kernel order.

        Parameters
        ----------
        dims : mapping
            The block's dimensions (``{"n": 2, "np": 0, "m_s": 5, ...}``).
        **values
            One value per key (a :class:`Param` with a ``default`` may be
            omitted).  A scalar is broadcast to a 1-D shape.

        Returns
        -------
        dict
            ``{key: float64 array}`` in :attr:`keys` order, for
            :class:`fjctl.blocks.KernelBlock`'s ``params``.

        Raises
        ------
        TypeError
            For a non-numeric value (from :func:`fjctl._validate.as_float_array`).
        ValueError
            For a missing or undeclared key, a wrong shape, a non-finite
            value or a failed check; the message names the factory
            argument (:attr:`Param.label`).
        """
        unknown = sorted(set(values) - set(self._index))
        if unknown:
            raise ValueError(f"{self.block_type}: undeclared parameters {unknown}; "
                             f"declared are {', '.join(self.keys)}")
        out: dict[str, np.ndarray] = {}
        for p in self.params:
            if p.key in values:
                value = values[p.key]
            elif p.default is not None:
                value = p.default
            else:
                raise ValueError(f"{self.block_type}: no value for parameter {p.key!r}")
            out[p.key] = _convert(p, value, p.resolve(dims))
        return out

    def validators(self, name: str) -> dict[str, Callable[[np.ndarray], None]]:
        """The override checks by key, for :class:`fjctl.blocks.KernelBlock`.

        Parameters
        ----------
        name : str
            The block name (errors name the prefixed key ``"<name>.<key>"``).
        """
        out = {}
        for p in self.params:
            check = _checker(p.check, f"{name}.{p.key}")
            if check is not None:
                out[p.key] = check
        return out

    def state_labels(self, dims: Mapping[str, int]) -> list[str]:
        """Labels of all states, group by group."""
        return [lab for group in self.states for lab in group.labels(dims)]

    def describe(self) -> str:
        """A plain-text table of the parameters and states."""
        lines = [f"{self.block_type} parameters (theta order):"]
        for i, p in enumerate(self.params):
            shape = "(" + ", ".join(map(str, p.shape)) + ("," if len(p.shape) == 1 else "") + ")"
            lines.append(f"  {f'[{i}]':<4} {p.key:<13} {shape:<10} {p.check:<11} {p.doc}")
        if self.states:
            lines.append("states:")
            for g in self.states:
                shape = ", ".join(map(str, g.shape))
                kind = " upper triangle" if g.upper else ""
                lines.append(f"  {g.base}[{shape}]{kind}: {g.doc}")
        return "\n".join(lines)


def _convert(p: Param, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    arr = as_float_array(value, p.label, finite=False)
    if arr.ndim == 0 and len(shape) == 1:
        arr = np.full(shape, float(arr))
    if arr.shape != shape:
        expected = f"a scalar or have length {shape[0]}" if len(shape) == 1 else f"shape {shape}"
        raise ValueError(f"{p.label} must be {expected}, got shape {arr.shape}")
    if p.check == "positive" and (not np.all(np.isfinite(arr)) or np.any(~(arr > 0))):
        raise ValueError(f"{p.label} must be positive and finite, got {arr}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{p.label} must be finite, got {arr}")
    if p.check == "nonnegative" and np.any(~(arr >= 0)):
        raise ValueError(f"{p.label} must be non-negative, got {arr}")
    if p.check == "spd":
        problem = spd_problem(arr)
        if problem is not None:
            raise ValueError(f"{p.label} must be {problem}, got {arr}")
    if p.check == "window":
        problem = window_problem(arr)
        if problem is not None:
            raise ValueError(f"{p.label} must be a time window [start, stop] with "
                             f"start < stop, got {arr} ({problem})")
    return arr


def combine(block_type: str, *groups: Sequence[Param] | None,
            states: Iterable[States | None] = ()) -> Contract:
    """A :class:`Contract` from groups of parameters and states.

    Parameters
    ----------
    block_type : str
        Name of the block type.
    *groups : sequence of Param or None
        Parameter groups in kernel order; ``None`` (an option that is off)
        is skipped.
    states : iterable of States or None
        State groups in order; ``None`` is skipped.

    Returns
    -------
    Contract
    """
    params = [p for g in groups if g is not None for p in g]
    return Contract(block_type, params, [s for s in states if s is not None])



# -- rebuilding blocks ------------------------------------------------------------------


@dataclass(frozen=True)
class Recipe:
    """How a block was built: ``factory(*args, **kwargs)``.

    Parameters
    ----------
    factory : callable
        A module-level public factory (pickled by reference).
    args, kwargs : tuple, dict
        Its arguments; arrays among them are copies taken when the block
        was built, so later changes to the caller's arrays do not change a
        rebuilt block.
    """

    factory: Callable[..., Any]
    args: tuple[Any, ...]
    kwargs: dict[str, Any]

    def build(self) -> Any:
        """Call the factory again.

        Returns
        -------
        KernelSystem
        """
        return self.factory(*self.args, **self.kwargs)


def _frozen_copy(value: Any) -> Any:
    return value.copy() if isinstance(value, np.ndarray) else value


def block_factory(fn: _F) -> _F:
    """Decorator of a public block factory: record a :class:`Recipe` on each block.

    Parameters
    ----------
    fn : callable
        A factory returning a :class:`fjctl.blocks.KernelSystem`.

    Returns
    -------
    callable
        ``fn`` with the same signature, storing the call in
        ``block.info["recipe"]``.  The decorated function is what the module
        exports, so pickle finds the recipe's factory by its module and name.
    """

    @functools.wraps(fn)
    def build(*args: Any, **kwargs: Any) -> Any:
        sys = fn(*args, **kwargs)
        recipe = Recipe(build, tuple(_frozen_copy(a) for a in args),
                        {k: _frozen_copy(v) for k, v in kwargs.items()})
        sys.block.info[RECIPE_KEY] = recipe
        return sys

    return build  # type: ignore[return-value]


def reduce_block(sys: Any) -> tuple[Any, ...] | None:
    """The pickle reduction of a kernel block, or None if it has no recipe.

    Used by :meth:`fjctl.blocks.KernelSystem.__reduce_ex__`.

    Parameters
    ----------
    sys : KernelSystem

    Returns
    -------
    tuple or None
        ``(rebuild_block, (recipe, name, params))``.
    """
    recipe = sys.block.info.get(RECIPE_KEY)
    if recipe is None:
        return None
    params = {k: np.array(v, copy=True) for k, v in sys.params.items()}
    return (rebuild_block, (recipe, sys.name, params))


def rebuild_block(recipe: Recipe, name: str, params: Mapping[str, Any]) -> Any:
    """Rebuild a block from its :class:`Recipe`, with the given name and parameters.

    Parameters
    ----------
    recipe : Recipe
        How the block was built.
    name : str
        The system's name (python-control may have renamed a copy).
    params : mapping
        ``sys.params`` at the time of pickling or copying.

    Returns
    -------
    KernelSystem
    """
    sys = recipe.build()
    sys.name = name
    sys.params = dict(params)
    return sys


# -- diagrams ----------------------------------------------------------------------------

#: The attributes of an InterconnectedSystem that are closures over the system.
_DIAGRAM_CLOSURES = ("updfcn", "outfcn")


def _reduce_interconnected(sys: ct.InterconnectedSystem) -> tuple[Any, ...]:
    state = {k: v for k, v in vars(sys).items() if k not in _DIAGRAM_CLOSURES}
    return (_restore_interconnected, (type(sys), state))


def _restore_interconnected(cls: Any, state: dict[str, Any]) -> Any:
    """An InterconnectedSystem from its attributes, with its two closures defined again."""
    sys = cls.__new__(cls)
    vars(sys).update(state)

    # The same functions InterconnectedSystem.__init__ defines: python-control
    # evaluates a diagram through them.
    def updfcn(t: float, x: Any, u: Any, params: Any) -> Any:
        sys._update_params(params)
        return sys._rhs(t, x, u)

    def outfcn(t: float, x: Any, u: Any, params: Any) -> Any:
        sys._update_params(params)
        return sys._out(t, x, u)

    sys.updfcn, sys.outfcn = updfcn, outfcn
    return sys


copyreg.pickle(ct.InterconnectedSystem, _reduce_interconnected)
