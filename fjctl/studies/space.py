r"""The parameter space of a study: grids, distributions, and the runs they make.

A study varies some of the parameters of :data:`PARAMETERS` (the plant's
model scales, a payload, the disturbance, the gains, the sampling period),
each either on a **grid** of values or drawn from a **distribution**:

* the grids make the cells of the study, their full factorial product in
  the order the parameters are given;
* in every cell, ``samples`` random samples draw the distributed
  parameters; sample ``j`` draws from its own generator,
  ``numpy.random.default_rng(SeedSequence(seed).spawn(samples)[j])``, in the
  order the parameters are given, so its values do not depend on how the
  runs are split over workers, nor on the other samples.

Sample ``j`` has the same values in every cell and for every controller
(common random numbers): two controllers are compared on the same plants,
disturbances and noise, which removes the sampling noise between them from
their difference.  Parameters the study does not vary keep the scenario's
value (:attr:`Parameter.default`, or the study's ``[settings]``); the
measurement-noise seed, unless it is varied, is drawn per sample from the
same generator after every distributed parameter.
"""

from __future__ import annotations

import difflib
import itertools
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._validate import as_timebase

__all__ = [
    "PARAMETERS",
    "Choice",
    "Distribution",
    "Grid",
    "LogUniform",
    "Normal",
    "Parameter",
    "Run",
    "Space",
    "Uniform",
    "unknown_name_error",
]


@dataclass(frozen=True)
class Parameter:
    """A parameter a study can vary.

    Attributes
    ----------
    name : str
        Its name in a study's ``space``.
    unit : str
        Unit of its values.
    default : float
        Its value when the study does not vary it.
    minimum : float
        Smallest admissible value.
    strict : bool
        Whether ``minimum`` itself is excluded (a positive factor).
    integer : bool
        Whether the values are integers (the noise seed).
    description : str
        What it sets.
    """

    name: str
    unit: str
    default: float
    minimum: float
    strict: bool
    integer: bool
    description: str

    def check(self, value: Any, where: str) -> float:
        """``value`` as a float (an int for integer parameters); a ValueError names ``where``."""
        if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
            raise TypeError(f"{where}: {self.name} must be a number, got {value!r}")
        number = float(value)
        if not math.isfinite(number):
            raise ValueError(f"{where}: {self.name} must be finite, got {value!r}")
        low_ok = number > self.minimum if self.strict else number >= self.minimum
        if not low_ok:
            relation = ">" if self.strict else ">="
            raise ValueError(f"{where}: {self.name} must be {relation} {self.minimum:g} "
                             f"({self.description}), got {value!r}")
        if self.name == "Ts":
            # 0 is continuous time; a period is checked as every period is
            as_timebase(number, f"{where}: Ts")
        if self.integer:
            if number != int(number):
                raise ValueError(f"{where}: {self.name} must be an integer, got {value!r}")
            return int(number)
        return number


def _parameter(name: str, unit: str, default: float, minimum: float, strict: bool,
               description: str, integer: bool = False) -> Parameter:
    return Parameter(name, unit, default, minimum, strict, integer, description)


#: The parameters a study can vary, with the value each has when it does not.
#: The scales multiply the *plant* only: controllers and estimators keep the
#: nominal arm, as in the paper's Section 7.
PARAMETERS: dict[str, Parameter] = {p.name: p for p in (
    _parameter("scale_M", "", 1.0, 0.0, True, "factor on the plant's inertia matrix M"),
    _parameter("scale_C", "", 1.0, 0.0, True, "factor on the plant's Coriolis matrix C"),
    _parameter("scale_G", "", 1.0, 0.0, True, "factor on the plant's gravity torque G"),
    _parameter("scale_K", "", 1.0, 0.0, True, "factor on the plant's joint stiffness K"),
    _parameter("scale_J", "", 1.0, 0.0, True, "factor on the plant's motor inertia J"),
    _parameter("payload", "kg", 0.0, 0.0, False,
               "point mass at the tip of the plant's last link"),
    _parameter("disturbance_scale", "", 1.0, 0.0, False,
               "factor on the disturbance torques d1 = 15 N m and d2 = 5 N m"),
    _parameter("t_on", "s", math.nan, 0.0, False, "onset of the disturbance"),
    _parameter("disturbance_duration", "s", 1.0, 0.0, True,
               "length of the disturbance: its window [t_on, t_on + duration) is not empty"),
    _parameter("eps_s", "N m", 10.0, 0.0, True,
               "switching gain eps_s of the slow law (22) (SMC and SMC+DO)"),
    _parameter("sat_width", "", 1.0, 0.0, True,
               "boundary-layer width of sat in (21) and (25) of a sampled controller"),
    _parameter("Ts", "s", math.nan, 0.0, False, "sampling period (0: continuous time)"),
    _parameter("noise_seed", "", 0.0, 0.0, False, "seed of the measurement noise",
               integer=True),
)}


def unknown_name_error(name: str, valid: Sequence[str], what: str) -> ValueError:
    """A ValueError for an unknown ``name``, listing the ``valid`` ones and the closest matches.

    Parameters
    ----------
    name : str
        The name given.
    valid : sequence of str
        The names accepted.
    what : str
        What the name names (``"study parameter"``, ``"metric"``).

    Returns
    -------
    ValueError
    """
    close = difflib.get_close_matches(name, list(valid), n=3)
    hint = f"; did you mean {' or '.join(map(repr, close))}?" if close else ""
    return ValueError(f"unknown {what} {name!r}{hint} (valid: {', '.join(valid)})")


class Distribution:
    """A distribution a parameter is drawn from (one draw per sample).

    Attributes
    ----------
    low, high : float
        Bounds of the values it gives (the distributions that have them).
    """

    def draw(self, rng: np.random.Generator) -> float:
        """One value, from ``rng``."""
        raise NotImplementedError

    def check(self, parameter: Parameter) -> None:
        """ValueError unless every value it can give is admissible for ``parameter``."""
        raise NotImplementedError

    def record(self) -> dict[str, Any]:
        """JSON description, the form a study spec's TOML gives it in."""
        raise NotImplementedError


def _bounds(low: Any, high: Any, name: str) -> tuple[float, float]:
    lo, hi = float(low), float(high)
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"{name}: the bounds must be finite, got [{low!r}, {high!r}]")
    if not hi > lo:
        raise ValueError(f"{name}: empty range [{low!r}, {high!r}] (the upper bound must "
                         "exceed the lower bound; use a grid of one value for a constant)")
    return lo, hi


@dataclass(frozen=True)
class Uniform(Distribution):
    """Uniform on ``[low, high)``.

    Parameters
    ----------
    low, high : float
        Finite bounds, ``low < high``.
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        _bounds(self.low, self.high, "uniform")

    def draw(self, rng: np.random.Generator) -> float:
        return float(rng.uniform(self.low, self.high))

    def check(self, parameter: Parameter) -> None:
        if parameter.integer:
            raise ValueError(f"{parameter.name} takes integers: use a grid or a choice")
        parameter.check(self.low, f"uniform range of {parameter.name}")

    def record(self) -> dict[str, Any]:
        return {"uniform": [self.low, self.high]}


@dataclass(frozen=True)
class LogUniform(Distribution):
    """``exp`` of a uniform draw on ``[log low, log high)``.

    Parameters
    ----------
    low, high : float
        Finite bounds, ``0 < low < high``.
    """

    low: float
    high: float

    def __post_init__(self) -> None:
        lo, _ = _bounds(self.low, self.high, "loguniform")
        if not lo > 0:
            raise ValueError(f"loguniform: the lower bound must be positive, got {self.low!r}")

    def draw(self, rng: np.random.Generator) -> float:
        return float(np.exp(rng.uniform(np.log(self.low), np.log(self.high))))

    def check(self, parameter: Parameter) -> None:
        if parameter.integer:
            raise ValueError(f"{parameter.name} takes integers: use a grid or a choice")
        parameter.check(self.low, f"loguniform range of {parameter.name}")

    def record(self) -> dict[str, Any]:
        return {"loguniform": [self.low, self.high]}


@dataclass(frozen=True)
class Normal(Distribution):
    """Normal with ``mean`` and ``std``, truncated to ``[low, high]`` by redrawing.

    Redrawing keeps the draws a function of the sample's generator only; a
    window that holds less than 1e-3 of the probability is refused, since
    the redraws would then take long.

    Parameters
    ----------
    mean, std : float
        Mean and standard deviation (positive) before the truncation.
    low, high : float
        The window, ``low < high``; a parameter with a lower limit (a
        positive factor) needs a finite ``low`` at or above it.
    """

    mean: float
    std: float
    low: float = -math.inf
    high: float = math.inf

    def __post_init__(self) -> None:
        if not (math.isfinite(float(self.mean)) and float(self.std) > 0
                and math.isfinite(float(self.std))):
            raise ValueError(f"normal: mean must be finite and std positive, got mean="
                             f"{self.mean!r}, std={self.std!r}")
        if not float(self.high) > float(self.low):
            raise ValueError(f"normal: empty range [{self.low!r}, {self.high!r}]")
        from scipy.stats import norm

        mass = norm.cdf(self.high, self.mean, self.std) - norm.cdf(self.low, self.mean, self.std)
        if mass < 1e-3:
            raise ValueError(f"normal: the window [{self.low!r}, {self.high!r}] holds only "
                             f"{mass:.2g} of the distribution")

    def draw(self, rng: np.random.Generator) -> float:
        while True:
            value = float(rng.normal(self.mean, self.std))
            if self.low <= value <= self.high:
                return value

    def check(self, parameter: Parameter) -> None:
        if parameter.integer:
            raise ValueError(f"{parameter.name} takes integers: use a grid or a choice")
        if not math.isfinite(float(self.low)) or not (
                self.low > parameter.minimum if parameter.strict else
                self.low >= parameter.minimum):
            raise ValueError(f"normal distribution of {parameter.name}: give a lower bound "
                             f"'low' {'>' if parameter.strict else '>='} {parameter.minimum:g}, "
                             f"got {self.low!r}")

    def record(self) -> dict[str, Any]:
        out: dict[str, Any] = {"normal": [self.mean, self.std]}
        if math.isfinite(self.low):
            out["low"] = self.low
        if math.isfinite(self.high):
            out["high"] = self.high
        return out


@dataclass(frozen=True)
class Choice(Distribution):
    """One of ``values``, with equal probabilities or the given ``weights``.

    Parameters
    ----------
    values : tuple of float
        The values, at least one.
    weights : tuple of float, optional
        Non-negative weights, one per value, with a positive sum.
    """

    values: tuple[float, ...]
    weights: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if len(self.values) == 0:
            raise ValueError("choice: empty list of values")
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            if w.shape != (len(self.values),) or not np.all(np.isfinite(w)) or np.any(w < 0) \
                    or not w.sum() > 0:
                raise ValueError(f"choice: weights must be {len(self.values)} non-negative "
                                 f"numbers with a positive sum, got {self.weights!r}")

    def draw(self, rng: np.random.Generator) -> float:
        p = None
        if self.weights is not None:
            w = np.asarray(self.weights, dtype=float)
            p = w / w.sum()
        return self.values[int(rng.choice(len(self.values), p=p))]

    def check(self, parameter: Parameter) -> None:
        for v in self.values:
            parameter.check(v, f"choice of {parameter.name}")

    def record(self) -> dict[str, Any]:
        out: dict[str, Any] = {"choice": list(self.values)}
        if self.weights is not None:
            out["weights"] = list(self.weights)
        return out


@dataclass(frozen=True)
class Grid:
    """Explicit values of a parameter, one cell of the study each.

    Parameters
    ----------
    values : tuple of float
        The values, at least one.
    """

    values: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.values) == 0:
            raise ValueError("grid: empty list of values")

    @classmethod
    def linspace(cls, start: float, stop: float, num: int) -> Grid:
        """``num`` evenly spaced values from ``start`` to ``stop`` (both included)."""
        if isinstance(num, bool) or not isinstance(num, (int, np.integer)) or num < 1:
            raise ValueError(f"linspace: num must be a positive integer, got {num!r}")
        if num > 1:
            _bounds(start, stop, "linspace")
        return cls(tuple(float(v) for v in np.linspace(start, stop, int(num))))

    @classmethod
    def logspace(cls, start: float, stop: float, num: int) -> Grid:
        """``num`` values from ``start`` to ``stop`` evenly spaced in logarithm, ``0 < start``."""
        if isinstance(num, bool) or not isinstance(num, (int, np.integer)) or num < 1:
            raise ValueError(f"logspace: num must be a positive integer, got {num!r}")
        if not float(start) > 0:
            raise ValueError(f"logspace: start must be positive, got {start!r}")
        if num > 1:
            _bounds(start, stop, "logspace")
        return cls(tuple(float(v) for v in np.geomspace(start, stop, int(num))))

    def check(self, parameter: Parameter) -> None:
        """ValueError unless every value is admissible for ``parameter``."""
        for v in self.values:
            parameter.check(v, f"grid of {parameter.name}")

    def record(self) -> list[float]:
        """JSON description (the list of values)."""
        return list(self.values)


@dataclass(frozen=True)
class Run:
    """One run of a study.

    Attributes
    ----------
    index : int
        Position in the study's order (controllers, then cells, then samples).
    controller : str
        Controller name.
    cell : int
        Index of its grid cell.
    sample : int
        Index of its random sample.
    values : dict of str to float
        Every parameter the study varies, and ``noise_seed``.
    """

    index: int
    controller: str
    cell: int
    sample: int
    values: dict[str, float]


class Space:
    """Grids and distributions over :data:`PARAMETERS`.

    Parameters
    ----------
    parameters : mapping of str to Grid or Distribution
        The parameters the study varies, in the order they are drawn and
        crossed.

    Raises
    ------
    ValueError
        For an unknown parameter name (the valid ones listed, close matches
        suggested), an empty grid or range, or values a parameter does not
        admit.
    TypeError
        For an entry that is neither a Grid nor a Distribution.
    """

    def __init__(self, parameters: Mapping[str, Grid | Distribution]) -> None:
        if not isinstance(parameters, Mapping):
            raise TypeError(f"space must be a mapping of parameter names to grids or "
                            f"distributions, got {type(parameters).__name__}")
        self.parameters: dict[str, Grid | Distribution] = {}
        for name, entry in parameters.items():
            if name not in PARAMETERS:
                raise unknown_name_error(name, list(PARAMETERS), "study parameter")
            if not isinstance(entry, (Grid, Distribution)):
                raise TypeError(f"space[{name!r}] must be a Grid or a Distribution, got "
                                f"{type(entry).__name__}")
            entry.check(PARAMETERS[name])
            self.parameters[name] = entry

    @property
    def grids(self) -> dict[str, Grid]:
        """The grid parameters, in order."""
        return {k: v for k, v in self.parameters.items() if isinstance(v, Grid)}

    @property
    def distributions(self) -> dict[str, Distribution]:
        """The distributed parameters, in order."""
        return {k: v for k, v in self.parameters.items() if isinstance(v, Distribution)}

    def cells(self) -> list[dict[str, float]]:
        """The grid cells: the product of the grids, the last parameter varying fastest."""
        grids = self.grids
        return [dict(zip(grids, combo, strict=True))
                for combo in itertools.product(*(g.values for g in grids.values()))]

    def draws(self, samples: int, seed: int) -> list[dict[str, float]]:
        """The distributed parameters of each sample, and its noise seed.

        Sample ``j`` draws from ``default_rng(SeedSequence(seed).spawn(samples)[j])``:
        each distribution in order, then (unless the study varies it) the
        noise seed, ``integers(0, 2**31 - 1)``.
        """
        children = np.random.SeedSequence(seed).spawn(samples)
        out = []
        for child in children:
            rng = np.random.default_rng(child)
            values = {name: dist.draw(rng) for name, dist in self.distributions.items()}
            if "noise_seed" not in self.parameters:
                values["noise_seed"] = int(rng.integers(0, 2**31 - 1))
            out.append(values)
        return out

    def runs(self, controllers: Sequence[str], samples: int, seed: int) -> Iterator[Run]:
        """Every run: for each controller, each cell, each sample (in that nesting)."""
        cells = self.cells()
        draws = self.draws(samples, seed)
        index = 0
        for controller in controllers:
            for c, cell in enumerate(cells):
                for j, draw in enumerate(draws):
                    values = {**cell, **draw}
                    if "noise_seed" in values:
                        values["noise_seed"] = int(values["noise_seed"])
                    yield Run(index, controller, c, j, values)
                    index += 1

    def record(self) -> dict[str, Any]:
        """JSON description."""
        return {k: v.record() for k, v in self.parameters.items()}
