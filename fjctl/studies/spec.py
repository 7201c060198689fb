r"""A study's specification, in Python or as a TOML file.

A spec file has three tables::

    [study]
    name = "robustness"
    controllers = ["smc", "smc_rbf", "smc_rbf_ekf", "smc_do", "spc_ffc"]
    samples = 500            # random samples per grid cell and controller
    seed = 20261217          # root of the per-sample seeds
    metrics = ["rms_e", "max_deviation", "tv_u", "margins"]
    chunk_size = 8           # runs per task

    [settings]               # fjctl.studies.ScenarioSettings
    horizon = 4.0
    Ts = 2.0e-4
    t_on = 2.5
    settle_time = 0.5        # lost tracking is judged over [0.5, 4] s
    lost_factor = 10.0       # ... beyond 10 times the nominal run's error

    [robot]                  # fjctl.scenario.RobotSpec; default the paper's arm
    model = "paper_two_link" # or "package.module:function", or urdf = "arm.urdf"

    [space]                  # fjctl.studies.PARAMETERS
    scale_M = { uniform = [0.7, 1.3] }
    payload = { uniform = [0.0, 2.0] }
    eps_s = [10.0, 40.0]                       # a grid
    Ts = { linspace = [1.0e-4, 3.0e-4, 3] }    # a grid
    disturbance_scale = { loguniform = [0.5, 2.0] }
    t_on = { normal = [2.5, 0.1], low = 2.0, high = 3.0 }
    noise_seed = { choice = [1, 2, 3] }

Every key is checked: an unknown key, parameter, controller or metric is a
``ValueError`` that lists the valid names (with close matches), before any
work starts.  The file is parsed with :mod:`tomllib`: its text is data,
never evaluated.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .scenario import CONTROLLERS, METRICS, ScenarioSettings
from .space import (
    Choice,
    Distribution,
    Grid,
    LogUniform,
    Normal,
    Space,
    Uniform,
    unknown_name_error,
)

__all__ = ["SPECS", "StudySpec", "parse_space_entry", "shipped_spec"]

#: The study specs shipped with fjctl (name -> file in ``fjctl/studies/specs``).
SPECS = {"robustness": "robustness.toml", "robustness_physical": "robustness_physical.toml",
         "eps_ts_grid": "eps_ts_grid.toml", "panda_robustness": "panda_robustness.toml"}

_STUDY_KEYS = ("name", "scenario", "controllers", "samples", "seed", "metrics", "chunk_size")


def _number(value: Any, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{what} must be a number, got {value!r}")
    return float(value)


def _pair(entry: Mapping[str, Any], key: str, name: str) -> tuple[float, float]:
    value = entry[key]
    if not isinstance(value, (list, tuple)) or len(value) != 2:
        raise ValueError(f"space.{name}: {key} takes [a, b], got {value!r}")
    return _number(value[0], f"space.{name}.{key}[0]"), _number(value[1], f"space.{name}.{key}[1]")


def _keys(entry: Mapping[str, Any], allowed: Sequence[str], name: str) -> None:
    for key in entry:
        if key not in allowed:
            raise unknown_name_error(key, list(allowed), f"key of space.{name}")


def parse_space_entry(name: str, entry: Any) -> Grid | Distribution:
    """A space entry from its TOML form.

    Parameters
    ----------
    name : str
        The parameter (for messages).
    entry : list or mapping
        A list of values (a grid), or one of ``{uniform = [low, high]}``,
        ``{loguniform = [low, high]}``, ``{normal = [mean, std], low = ..,
        high = ..}``, ``{choice = [values], weights = [..]}``,
        ``{linspace = [start, stop, num]}``, ``{logspace = [start, stop, num]}``
        (the last two are grids).

    Returns
    -------
    Grid or Distribution
    """
    if isinstance(entry, (Grid, Distribution)):
        return entry
    if isinstance(entry, (list, tuple)):
        return Grid(tuple(_number(v, f"space.{name}[{i}]") for i, v in enumerate(entry)))
    if isinstance(entry, (int, float)) and not isinstance(entry, bool):
        return Grid((float(entry),))
    if not isinstance(entry, Mapping):
        raise TypeError(f"space.{name} must be a list of values or a table such as "
                        f"{{uniform = [low, high]}}, got {entry!r}")
    kinds = [k for k in ("uniform", "loguniform", "normal", "choice", "linspace", "logspace")
             if k in entry]
    if len(kinds) != 1:
        raise ValueError(f"space.{name} must name exactly one of uniform, loguniform, normal, "
                         f"choice, linspace, logspace; got keys {sorted(entry)}")
    kind = kinds[0]
    if kind == "uniform":
        _keys(entry, ("uniform",), name)
        return Uniform(*_pair(entry, kind, name))
    if kind == "loguniform":
        _keys(entry, ("loguniform",), name)
        return LogUniform(*_pair(entry, kind, name))
    if kind == "normal":
        _keys(entry, ("normal", "low", "high"), name)
        mean, std = _pair(entry, kind, name)
        return Normal(mean, std, _number(entry.get("low", -math.inf), f"space.{name}.low"),
                      _number(entry.get("high", math.inf), f"space.{name}.high"))
    if kind == "choice":
        _keys(entry, ("choice", "weights"), name)
        values = entry["choice"]
        if not isinstance(values, (list, tuple)):
            raise ValueError(f"space.{name}.choice takes a list of values, got {values!r}")
        weights = entry.get("weights")
        return Choice(tuple(_number(v, f"space.{name}.choice") for v in values),
                      None if weights is None else
                      tuple(_number(w, f"space.{name}.weights") for w in weights))
    _keys(entry, (kind,), name)
    value = entry[kind]
    if not isinstance(value, (list, tuple)) or len(value) != 3:
        raise ValueError(f"space.{name}: {kind} takes [start, stop, num], got {value!r}")
    start, stop = _number(value[0], f"space.{name}.{kind}"), _number(value[1],
                                                                    f"space.{name}.{kind}")
    num = value[2]
    return (Grid.linspace if kind == "linspace" else Grid.logspace)(start, stop, num)


def _positive_int(value: Any, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class StudySpec:
    """What a study runs.

    Parameters
    ----------
    name : str
        Name of the study (the output's title).
    controllers : sequence of str
        From :data:`fjctl.studies.CONTROLLERS` (the ``"tracking"`` scenario),
        or the names a custom ``scenario`` accepts.
    space : Space or mapping
        The parameters varied (a mapping is parsed by :func:`parse_space_entry`).
    samples : int
        Random samples per grid cell and controller, positive.
    seed : int
        Root seed: sample ``j`` draws from ``SeedSequence(seed).spawn(samples)[j]``.
    metrics : sequence of str
        From :data:`fjctl.studies.METRICS`.
    settings : ScenarioSettings or mapping
        Settings of the scenario.
    scenario : str or callable
        ``"tracking"`` (:mod:`fjctl.studies.scenario`), or a function
        ``scenario(controller, values, settings, metrics) -> dict`` with the
        contract of :func:`fjctl.studies.scenario.run_one`, defined at module
        level so that it pickles to the workers.
    chunk_size : int
        Runs per task sent to a worker (and per resumable chunk on disk).

    Raises
    ------
    ValueError, TypeError
        For unknown controllers, metrics or parameters, a non-positive
        ``samples`` or ``chunk_size``, empty ranges and bad settings.
    """

    name: str
    controllers: tuple[str, ...]
    space: Space
    samples: int
    seed: int = 0
    metrics: tuple[str, ...] = METRICS
    settings: ScenarioSettings = field(default_factory=ScenarioSettings)
    scenario: str | Callable[..., dict[str, Any]] = "tracking"
    chunk_size: int = 8

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ValueError(f"name must be a non-empty string, got {self.name!r}")
        controllers = (self.controllers,) if isinstance(self.controllers, str) else \
            tuple(self.controllers)
        if not controllers:
            raise ValueError("controllers: give at least one controller")
        if self.scenario == "tracking":
            for c in controllers:
                if c not in CONTROLLERS:
                    raise unknown_name_error(c, list(CONTROLLERS), "controller")
        elif not callable(self.scenario):
            raise unknown_name_error(str(self.scenario), ["tracking"], "scenario")
        if len(set(controllers)) != len(controllers):
            raise ValueError(f"controllers: each controller once, got {list(controllers)}")
        object.__setattr__(self, "controllers", controllers)
        metrics = (self.metrics,) if isinstance(self.metrics, str) else tuple(self.metrics)
        for m in metrics:
            if m not in METRICS:
                raise unknown_name_error(m, list(METRICS), "metric")
        object.__setattr__(self, "metrics", metrics)
        if not isinstance(self.space, Space):
            object.__setattr__(self, "space", Space(
                {k: parse_space_entry(k, v) for k, v in dict(self.space).items()}))
        if not isinstance(self.settings, ScenarioSettings):
            object.__setattr__(self, "settings",
                               ScenarioSettings.from_mapping(dict(self.settings)))
        object.__setattr__(self, "samples", _positive_int(self.samples, "samples"))
        object.__setattr__(self, "chunk_size", _positive_int(self.chunk_size, "chunk_size"))
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {self.seed!r}")
        self._check_windows()

    def _check_windows(self) -> None:
        """The disturbance must start after the chattering window opens and before the end."""
        space = self.space.parameters
        t_on = space.get("t_on")
        values = []
        if isinstance(t_on, Grid):
            values = list(t_on.values)
        elif isinstance(t_on, Choice):
            values = list(t_on.values)
        elif isinstance(t_on, (Uniform, LogUniform, Normal)):
            values = [t_on.low, t_on.high]
        for v in values:
            if math.isfinite(v) and not self.settings.chatter_start < v < self.settings.horizon:
                raise ValueError(f"space.t_on: values must lie in (chatter_start, horizon) = "
                                 f"({self.settings.chatter_start}, {self.settings.horizon}), "
                                 f"got {v}")

    @property
    def n_runs(self) -> int:
        """Number of runs: controllers x cells x samples."""
        return len(self.controllers) * len(self.space.cells()) * self.samples

    def with_samples(self, samples: int) -> StudySpec:
        """The same study with another number of samples (a quick run)."""
        import dataclasses

        return dataclasses.replace(self, samples=samples)

    def record(self) -> dict[str, Any]:
        """JSON description (what the study's digest covers)."""
        scenario = self.scenario if isinstance(self.scenario, str) else \
            f"{self.scenario.__module__}.{getattr(self.scenario, '__qualname__', '?')}"
        return {"name": self.name, "scenario": scenario, "controllers": list(self.controllers),
                "samples": self.samples, "seed": self.seed, "metrics": list(self.metrics),
                "chunk_size": self.chunk_size, "settings": self.settings.record(),
                "space": self.space.record()}

    def digest(self) -> str:
        """Content digest of :meth:`record`: the key of a study's resumable chunks."""
        text = json.dumps(self.record(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], base: str | Path | None = None) -> StudySpec:
        """A spec from the tables of a spec file (see the module docstring).

        Parameters
        ----------
        data : mapping
            The tables ``study``, ``settings``, ``robot`` and ``space``.
        base : path, optional
            Directory a relative URDF path in ``[robot]`` is read against
            (the spec file's); default the working directory.
        """
        tables = ["study", "settings", "robot", "space"]
        for key in data:
            if key not in tables:
                raise unknown_name_error(key, tables, "table")
        study = dict(data.get("study", {}))
        for key in study:
            if key not in _STUDY_KEYS:
                raise unknown_name_error(key, list(_STUDY_KEYS), "key of [study]")
        for key in ("name", "controllers", "samples"):
            if key not in study:
                raise ValueError(f"[study] needs {key!r}")
        space = data.get("space", {})
        if not isinstance(space, Mapping):
            raise TypeError("[space] must be a table")
        return cls(
            name=study["name"], controllers=tuple(study["controllers"]),
            space=Space({k: parse_space_entry(k, v) for k, v in space.items()}),
            samples=study["samples"], seed=study.get("seed", 0),
            metrics=tuple(study.get("metrics", METRICS)),
            settings=ScenarioSettings.from_mapping(dict(data.get("settings", {})),
                                                   robot=data.get("robot"), base=base),
            scenario=study.get("scenario", "tracking"), chunk_size=study.get("chunk_size", 8),
        )

    @classmethod
    def from_toml(cls, path: str | Path) -> StudySpec:
        """A spec from a TOML file, or the name of a shipped spec (:data:`SPECS`)."""
        if sys.version_info >= (3, 11):
            import tomllib
        else:  # pragma: no cover - Python 3.10
            import tomli as tomllib

        p = shipped_spec(str(path)) if str(path) in SPECS else Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"study spec {str(path)!r} is not a file (nor one of the "
                                    f"shipped specs: {', '.join(SPECS)})")
        try:
            data = tomllib.loads(p.read_text(encoding="utf-8"))
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{p}: not valid TOML: {exc}") from None
        return cls.from_dict(data, base=p.parent)


def shipped_spec(name: str) -> Path:
    """Path of a study spec shipped with fjctl (:data:`SPECS`).

    Parameters
    ----------
    name : str
        A key of :data:`SPECS`.

    Returns
    -------
    pathlib.Path
    """
    if name not in SPECS:
        raise unknown_name_error(name, list(SPECS), "shipped study spec")
    return Path(__file__).with_name("specs") / SPECS[name]
