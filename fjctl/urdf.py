"""Flexible-joint models of serial arms described by URDF.

:func:`read_chain` reads the serial chain of revolute joints of a URDF file
or string into a :class:`fjctl.symbolic.rnea.SerialChain` (numeric
geometry and inertias), and :func:`from_urdf` turns it into a
:class:`fjctl.robot.FlexibleJointRobot` with a motor and a spring at each
joint: its rigid dynamics are derived as straight-line programs by the
recursive Newton-Euler algorithm (:mod:`fjctl.symbolic.rnea`), printed as
Python and C and cached as a custom robot's are (:mod:`fjctl.derive`).

The parser is Pinocchio's (``pin`` on PyPI), the reference implementation
of rigid-body algorithms for URDF arms: it resolves fixed joints by lumping
their bodies into their parents, and ``buildReducedModel`` locks joints
(the Panda's fingers) at given positions with the same lumping, so fjctl
reads the bodies as Pinocchio's algorithms see them -- and the tests check
fjctl's dynamics against those algorithms.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .symbolic.rnea import ChainLink, SerialChain

__all__ = ["PANDA_LOCKED", "PANDA_READY", "PANDA_URDF", "URDFError", "derived_path",
           "from_urdf", "read_chain"]

#: The Franka Emika Panda's URDF shipped with fjctl: the kinematic and
#: inertial data of ``example-robot-data`` 6.0.0's ``panda_description``
#: (Apache-2.0, its licence beside it), without meshes.
PANDA_URDF = Path(__file__).with_name("data") / "urdf" / "panda.urdf"
#: The Panda's finger joints, locked closed: its arm is the serial chain of
#: the seven revolute joints.
PANDA_LOCKED = {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
#: The Panda's "ready" configuration (rad), inside every joint's limits
#: (joint 4 of the Panda cannot reach 0).
PANDA_READY = (0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4)

# Pinocchio's revolute joints about a frame axis; the "unbounded" ones
# (URDF "continuous") keep (cos q, sin q) as their configuration, and are the
# same joint for the dynamics.
_AXES = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0),
         "JointModelRZ": (0.0, 0.0, 1.0), "JointModelRUBX": (1.0, 0.0, 0.0),
         "JointModelRUBY": (0.0, 1.0, 0.0), "JointModelRUBZ": (0.0, 0.0, 1.0)}


class URDFError(ValueError):
    """A URDF the flexible-joint model cannot represent."""


def _pinocchio() -> Any:
    try:
        import pinocchio
    except ImportError as exc:  # pragma: no cover - pin is a dependency of the urdf extra
        raise ImportError("reading URDF needs Pinocchio: pip install pin") from exc
    return pinocchio


def _text(source: Any) -> tuple[str, str]:
    """The URDF's XML and a name for messages."""
    if isinstance(source, Path) or (isinstance(source, str) and "<robot" not in source):
        path = Path(source)
        if not path.is_file():
            raise URDFError(f"source: no URDF file at {str(path)!r} (pass a path or the XML)")
        return path.read_text(), str(path)
    if not isinstance(source, str):
        raise TypeError(f"source must be a path or a URDF string, got {type(source).__name__}")
    return source, "the URDF string"


def _check_xml(xml: str, where: str) -> set[str]:
    """Refuse what the serial flexible-joint model cannot represent; the mimic joints."""
    import xml.etree.ElementTree as ET

    try:
        root = ET.fromstring(xml)
    except ET.ParseError as exc:
        raise URDFError(f"{where} is not well-formed XML: {exc}") from exc
    mimic = {str(j.get("name")) for j in root.iter("joint") if j.find("mimic") is not None}
    # the link a moving joint carries starts a body: it must state its inertia
    moved = {child.get("link") for j in root.iter("joint")
             if (child := j.find("child")) is not None and j.get("type") != "fixed"}
    for link in root.iter("link"):
        inertial = link.find("inertial")
        if link.get("name") in moved and inertial is None:
            raise URDFError(f"{where}: link {link.get('name')!r} has no <inertial>; every "
                            "link a moving joint carries needs a mass and an inertia")
        if inertial is not None:
            mass = inertial.find("mass")
            value = float(mass.get("value", "nan")) if mass is not None else float("nan")
            if not value >= 0:
                raise URDFError(f"{where}: link {link.get('name')!r} has mass {value}; "
                                "masses must be non-negative")
    return mimic


def read_chain(source: Any, *, joints: Sequence[str] | None = None,
               locked: Mapping[str, float] | None = None, gravity: Any = None,
               name: str | None = None) -> SerialChain:
    """The serial chain of revolute joints of a URDF, with the other joints locked.

    Parameters
    ----------
    source : str or pathlib.Path
        A URDF file, or its XML text.
    joints : sequence of str, optional
        The actuated joints, from the base outwards; default every
        non-fixed joint not in ``locked``.
    locked : mapping, optional
        Joint name to the position it is locked at (rad or m); joints left
        out of ``joints`` and of ``locked`` are locked at 0.
    gravity : array_like, shape (3,), optional
        Gravitational acceleration in the base frame (m/s^2); default
        standard gravity along -z (:data:`fjctl.models.STANDARD_GRAVITY`,
        as fjctl's planar arms; Pinocchio's default is 9.81).
    name : str, optional
        The model's name; default the URDF's robot name.

    Returns
    -------
    SerialChain

    Raises
    ------
    URDFError
        For malformed XML, a mimic joint, a moving link without inertial or
        with a non-positive mass, an unknown joint name, an actuated joint
        that is not revolute, a branch (an actuated joint whose parent is
        not the one before it), or a lumped body whose inertia is not
        positive definite.
    """
    pin = _pinocchio()
    xml, where = _text(source)
    mimic = _check_xml(xml, where)
    try:
        model = pin.buildModelFromXML(xml)
    except (RuntimeError, ValueError) as exc:
        raise URDFError(f"{where}: Pinocchio cannot read it: {exc}") from exc
    names = [str(model.names[i]) for i in range(1, model.njoints)]
    locked = dict(locked or {})
    unknown = [j for j in list(joints or []) + list(locked) if j not in names]
    if unknown:
        raise URDFError(f"{where}: no joints named {unknown}; its joints are {names}")
    chosen = list(joints) if joints is not None else [j for j in names if j not in locked]
    if not chosen:
        raise URDFError(f"{where}: no joint is left to actuate")
    if mimic & set(chosen):
        raise URDFError(f"{where}: joints {sorted(mimic & set(chosen))} are mimic joints, "
                        "which the model cannot actuate (lock them with locked=)")
    lock_ids = [model.getJointId(j) for j in names if j not in chosen]
    reference = pin.neutral(model)
    for j, value in locked.items():
        joint = model.joints[model.getJointId(j)]
        if joint.nq == 2 and joint.shortname().startswith("JointModelRUB"):
            reference[joint.idx_q:joint.idx_q + 2] = np.cos(value), np.sin(value)
        elif joint.nq == 1:
            reference[joint.idx_q] = float(value)
        else:
            raise URDFError(f"{where}: joint {j!r} has {joint.nq} coordinates; only "
                            "one-coordinate joints can be locked at a value")
    reduced = pin.buildReducedModel(model, lock_ids, reference) if lock_ids else model
    reduced_names = [str(reduced.names[i]) for i in range(1, reduced.njoints)]
    if reduced_names != chosen:
        raise URDFError(f"{where}: joints must run from the base outwards along one chain; "
                        f"got {chosen}, whose chain order is {reduced_names}")
    links = []
    for i in range(1, reduced.njoints):
        joint = reduced.joints[i]
        kind = joint.shortname()
        if kind in _AXES:
            axis = np.array(_AXES[kind])
        elif kind == "JointModelRevoluteUnaligned":
            axis = np.asarray(joint.extract().axis, dtype=float).reshape(3)
        else:
            raise URDFError(f"{where}: joint {reduced_names[i - 1]!r} is "
                            f"{re.sub('JointModel', '', kind)}; only revolute joints are "
                            "modelled (lock the others with locked=)")
        if int(reduced.parents[i]) != i - 1:
            raise URDFError(f"{where}: joint {reduced_names[i - 1]!r} branches off joint "
                            f"{str(reduced.names[int(reduced.parents[i])])!r}; the model is a "
                            "serial chain")
        placement = reduced.jointPlacements[i]
        inertia = reduced.inertias[i]
        body = np.asarray(inertia.inertia, dtype=float)
        if not (inertia.mass > 0 and np.all(np.linalg.eigvalsh(0.5 * (body + body.T)) > 0)):
            raise URDFError(f"{where}: the body moved by joint {reduced_names[i - 1]!r} has "
                            f"mass {inertia.mass} and inertia eigenvalues "
                            f"{np.linalg.eigvalsh(0.5 * (body + body.T))}; both must be "
                            "positive")
        links.append(ChainLink(reduced_names[i - 1], np.asarray(placement.rotation, float),
                               np.asarray(placement.translation, float).reshape(3), axis,
                               float(inertia.mass), np.asarray(inertia.lever, float).reshape(3),
                               body))
    if gravity is None:
        from .models import STANDARD_GRAVITY

        gravity = (0.0, 0.0, -STANDARD_GRAVITY)
    g = np.asarray(gravity, dtype=float).reshape(-1)
    if g.shape != (3,) or not np.all(np.isfinite(g)):
        raise URDFError(f"gravity must be a finite 3-vector (m/s^2), got {gravity!r}")
    robot_name = name or re.sub(r"\W", "_", str(model.name) or "urdf_arm")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", robot_name):
        raise URDFError(f"name must be an identifier, got {robot_name!r}")
    return SerialChain(robot_name, tuple(links), g)


def from_urdf(source: Any, *, stiffness: Any, motor_inertia: Any,
              joints: Sequence[str] | None = None, locked: Mapping[str, float] | None = None,
              gravity: Any = None, name: str | None = None) -> Any:
    """A flexible-joint robot (Spong model) of the serial chain of a URDF.

    Parameters
    ----------
    source : str or pathlib.Path
        A URDF file, or its XML text.
    stiffness : float or array_like
        Joint stiffness ``K`` (N m/rad), one value or one per joint.
    motor_inertia : float or array_like
        Reflected motor inertia ``J`` (kg m^2), one value or one per joint.
    joints, locked, gravity, name
        As :func:`read_chain`.

    Returns
    -------
    FlexibleJointRobot
        Its rigid dynamics derived from the chain (cached by the chain's
        numbers, :func:`fjctl.derive.load_or_derive`).

    Raises
    ------
    URDFError
        As :func:`read_chain`.
    ValueError
        For stiffness or motor inertia that are not positive.
    """
    from .derive import load_or_derive
    from .robot import FlexibleJointRobot
    from .symbolic.rnea import chain_arm

    chain = read_chain(source, joints=joints, locked=locked, gravity=gravity, name=name)
    module = load_or_derive(chain.name, chain.spec(), lambda: chain_arm(chain))
    return FlexibleJointRobot(module, stiffness, motor_inertia, name=chain.name)


def derived_path(chain: SerialChain) -> Path:
    """Where :func:`from_urdf` caches the generated module of ``chain`` (its ``.c`` beside it).

    Parameters
    ----------
    chain : SerialChain

    Returns
    -------
    pathlib.Path
    """
    from ._cache import cache_dir
    from ._specs import inputs_hash

    return cache_dir() / f"{chain.name}_{inputs_hash(chain.spec())[:16]}.py"
