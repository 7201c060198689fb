r"""Which robot a scenario runs on: a built-in model, a user's factory, or a URDF arm.

A :class:`RobotSpec` is data (it pickles to study workers, goes into a
study's digest and reads from a TOML table); :meth:`RobotSpec.build` makes
the :class:`~fjctl.robot.FlexibleJointRobot`, once per process and spec.
In a study spec it is the ``[robot]`` table::

    [robot]                       # a built-in model (the default)
    model = "paper_two_link"

    [robot]                       # a user's factory: a function without arguments
    model = "mylab.arms:two_link_with_gripper"

    [robot]                       # a serial chain from URDF (fjctl.urdf.from_urdf)
    urdf = "panda.urdf"           # relative to the spec file
    stiffness = 5000.0            # N m/rad, one value or one per joint
    motor_inertia = 0.5           # kg m^2, one value or one per joint
    locked = { panda_finger_joint1 = 0.0, panda_finger_joint2 = 0.0 }

``stiffness`` and ``motor_inertia`` also replace the joints of a model
(:meth:`~fjctl.robot.FlexibleJointRobot.with_joints`).
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["PAPER_ARM", "RobotSpec", "robot_by_name"]

#: The model name of the paper's Section 7 arm.
PAPER_ARM = "paper_two_link"

_KEYS = ("model", "urdf", "stiffness", "motor_inertia", "joints", "locked", "name")
# "package.module:function": dotted identifiers, one colon
_FACTORY = re.compile(r"^[A-Za-z_][\w.]*:[A-Za-z_]\w*$")


def robot_by_name(name: str, what: str = "robot") -> Any:
    """A robot from a built-in factory of :mod:`fjctl.models` or ``module:function``.

    Parameters
    ----------
    name : str
        ``paper_two_link``, ``three_link_arm``, ... (factories without
        arguments), or ``package.module:function`` for a user's robot.
    what : str
        How the caller names the value in messages (``"--robot"``,
        ``"robot.model"``).

    Returns
    -------
    FlexibleJointRobot

    Raises
    ------
    ValueError
        For a name that is neither, or a function that returns no robot.
    """
    from ..robot import FlexibleJointRobot

    if ":" in name:
        module_name, _, attribute = name.partition(":")
        try:
            factory = getattr(importlib.import_module(module_name), attribute)
        except (ImportError, AttributeError) as exc:
            raise ValueError(f"{what} {name!r}: cannot load {attribute!r} from module "
                             f"{module_name!r} ({exc})") from exc
    else:
        factory = _builtin_factory(name, what)
    robot = factory()
    if not isinstance(robot, FlexibleJointRobot):
        raise ValueError(f"{what} {name!r} gave a {type(robot).__name__}, not a robot")
    return robot


def _builtin_factory(name: str, what: str) -> Any:
    """The factory of :mod:`fjctl.models` called ``name``, or a ValueError naming ``what``."""
    from .. import models

    factory = getattr(models, name, None)
    if not callable(factory) or name.startswith("_"):
        raise ValueError(f"{what} {name!r}: no such built-in robot; use one of "
                         "paper_two_link, three_link_arm, ... or module:function")
    return factory


def _joint_values(value: Any, what: str) -> float | tuple[float, ...] | None:
    """A positive number or a sequence of them, as a hashable value."""
    if value is None:
        return None
    items = list(value) if isinstance(value, (list, tuple)) else [value]
    if not items:
        raise ValueError(f"{what} must be a positive number or a non-empty list of them")
    out = []
    for v in items:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not float(v) > 0 \
                or float(v) == float("inf"):
            raise ValueError(f"{what} must be positive finite numbers, got {value!r}")
        out.append(float(v))
    return tuple(out) if isinstance(value, (list, tuple)) else out[0]


@dataclass(frozen=True)
class RobotSpec:
    """Which robot a scenario runs on (see the module notes).

    Parameters
    ----------
    model : str or None
        A factory of :mod:`fjctl.models` called without arguments
        (``"paper_two_link"``, ``"three_link_arm"``), or
        ``"package.module:function"``.  Default (neither ``model`` nor
        ``urdf``): the paper's arm.
    urdf : str or None
        A URDF file of a serial chain (:func:`fjctl.urdf.from_urdf`).
    stiffness, motor_inertia : float or tuple of float, optional
        Joint stiffness ``K`` (N m/rad) and reflected motor inertia ``J``
        (kg m^2), one value or one per joint: required with ``urdf``; for a
        model they replace its joints.
    joints : tuple of str, optional
        The actuated joints of the URDF chain (default all movable ones).
    locked : tuple of (str, float), optional
        URDF joints locked at positions (rad); a mapping is accepted.
    name : str, optional
        Name of the URDF arm's generated model.

    Raises
    ------
    ValueError
        For both ``model`` and ``urdf``, a malformed or
        unknown model name, a URDF without ``stiffness`` or
        ``motor_inertia``, values that are not positive, or options that
        only a URDF takes given with a model.
    """

    model: str | None = None
    urdf: str | None = None
    stiffness: float | tuple[float, ...] | None = None
    motor_inertia: float | tuple[float, ...] | None = None
    joints: tuple[str, ...] | None = None
    locked: tuple[tuple[str, float], ...] = ()
    name: str | None = None

    def __post_init__(self) -> None:
        if self.model is not None and self.urdf is not None:
            raise ValueError("robot: give one of model and urdf, got "
                             f"model={self.model!r}, urdf={self.urdf!r}")
        model = PAPER_ARM if self.model is None and self.urdf is None else self.model
        object.__setattr__(self, "model", model)
        if model is not None:
            if not isinstance(model, str) or not (model.isidentifier()
                                                  or _FACTORY.match(model)):
                raise ValueError(f"robot.model must be a factory name of fjctl.models or "
                                 f"'package.module:function', got {model!r}")
            if ":" not in model:
                _builtin_factory(model, "robot.model")
            extra = [k for k in ("joints", "name") if getattr(self, k) is not None]
            if self.locked:
                extra.append("locked")
            if extra:
                raise ValueError(f"robot: {', '.join(extra)} apply to a URDF arm only")
        else:
            if not isinstance(self.urdf, str) or not self.urdf:
                raise ValueError(f"robot.urdf must be a file path, got {self.urdf!r}")
            for key in ("stiffness", "motor_inertia"):
                if getattr(self, key) is None:
                    raise ValueError(f"robot: a URDF arm needs {key} (one value or one per "
                                     "joint)")
        for key in ("stiffness", "motor_inertia"):
            object.__setattr__(self, key, _joint_values(getattr(self, key), f"robot.{key}"))
        if self.joints is not None:
            joints = (self.joints,) if isinstance(self.joints, str) else tuple(self.joints)
            if not joints or not all(isinstance(j, str) and j for j in joints):
                raise ValueError(f"robot.joints must be joint names, got {self.joints!r}")
            object.__setattr__(self, "joints", joints)
        locked = self.locked.items() if isinstance(self.locked, Mapping) else self.locked
        pairs = []
        for pair in locked:
            if not isinstance(pair, (tuple, list)) or len(pair) != 2 \
                    or not isinstance(pair[0], str) or isinstance(pair[1], bool) \
                    or not isinstance(pair[1], (int, float)):
                raise ValueError(f"robot.locked must map joint names to positions (rad), "
                                 f"got {self.locked!r}")
            pairs.append((pair[0], float(pair[1])))
        object.__setattr__(self, "locked", tuple(sorted(pairs)))
        if self.name is not None and (not isinstance(self.name, str) or not self.name):
            raise ValueError(f"robot.name must be a non-empty string, got {self.name!r}")

    @property
    def is_paper_arm(self) -> bool:
        """Whether this is the paper's Section 7 arm, its joints as published."""
        return self.model == PAPER_ARM and self.stiffness is None and self.motor_inertia is None

    @property
    def label(self) -> str:
        """A short name for tables and titles."""
        if self.urdf is not None:
            return self.name or Path(self.urdf).stem
        return str(self.model)

    def build(self) -> Any:
        """The robot (built once per process for equal specs).

        Returns
        -------
        FlexibleJointRobot

        Raises
        ------
        ValueError
            As :func:`robot_by_name`, :func:`fjctl.urdf.from_urdf` and
            :meth:`~fjctl.robot.FlexibleJointRobot.with_joints`.
        """
        return _build(self)

    def record(self) -> dict[str, Any]:
        """JSON description; a URDF arm's includes the SHA-256 of its file."""
        out: dict[str, Any] = {
            "model": self.model, "urdf": self.urdf,
            "stiffness": list(self.stiffness) if isinstance(self.stiffness, tuple)
            else self.stiffness,
            "motor_inertia": list(self.motor_inertia)
            if isinstance(self.motor_inertia, tuple) else self.motor_inertia,
            "joints": list(self.joints) if self.joints is not None else None,
            "locked": {k: v for k, v in self.locked}, "name": self.name,
        }
        if self.urdf is not None:
            path = Path(self.urdf)
            out["urdf_sha256"] = hashlib.sha256(path.read_bytes()).hexdigest() \
                if path.is_file() else None
        return out

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any], base: str | Path | None = None
                     ) -> RobotSpec:
        """A spec from a mapping (a TOML ``[robot]`` table), unknown keys refused.

        Parameters
        ----------
        values : mapping
            The keys of the parameters above.
        base : path, optional
            Directory a relative ``urdf`` path is read against (the spec
            file's); default the working directory.

        Returns
        -------
        RobotSpec

        Raises
        ------
        ValueError
            For an unknown key (listing the valid ones) or a bad value.
        """
        if not isinstance(values, Mapping):
            raise ValueError(f"[robot] must be a table, got {type(values).__name__}")
        unknown = [k for k in values if k not in _KEYS]
        if unknown:
            raise ValueError(f"[robot]: unknown keys {unknown}; valid: {', '.join(_KEYS)}")
        data = dict(values)
        if "urdf" in data:
            path = Path(str(data["urdf"]))
            if not path.is_absolute() and base is not None:
                path = Path(base) / path
            data["urdf"] = str(path)
        return cls(**data)


@functools.lru_cache(maxsize=16)
def _build(spec: RobotSpec) -> Any:
    if spec.urdf is not None:
        from ..urdf import from_urdf

        if not Path(spec.urdf).is_file():
            raise ValueError(f"robot.urdf {spec.urdf!r} is not a file")
        return from_urdf(spec.urdf, stiffness=spec.stiffness, motor_inertia=spec.motor_inertia,
                         joints=spec.joints, locked=dict(spec.locked) or None, name=spec.name)
    robot = robot_by_name(str(spec.model), "robot.model")
    if spec.stiffness is not None or spec.motor_inertia is not None:
        robot = robot.with_joints(K=spec.stiffness, J=spec.motor_inertia)
    return robot
