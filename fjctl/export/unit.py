"""The unit an export compiles: the blocks the digital loop runs once per period, wired.

:func:`controller_unit` wires a discrete controller and, optionally, a
discrete EKF into one discrete-time :class:`control.InterconnectedSystem`
whose inputs are the reference ``r = [q_d, dq_d, ddq_d]`` and the
measurements ``y`` and whose outputs are the torques ``u``: the
controller's feedback signals come from the filter's estimates
(``q <- q_hat``, ...), the filter's torque input from the controller.
:func:`plant_unit` takes a zero-order-hold plant (:func:`fjctl.plant` with
``dt=Ts``) alone.  Both describe every signal of the exported interface
(:class:`Signal`), with its meaning and unit, for the generated header.
"""

from __future__ import annotations

import inspect
import re
import warnings
from dataclasses import dataclass
from typing import Any

import control as ct
import numpy as np

from ..blocks import KernelSystem, base_name
from ..contract import RECIPE_KEY, Recipe

__all__ = ["SUPPORTED", "ExportError", "Signal", "Unit", "controller_unit", "plant_unit"]

#: Block types an export accepts, by the first entry of their kernel key.
SUPPORTED = {
    "digital_controller": "a discrete controller (fjctl.smc.smc_controller, "
                          "fjctl.baselines.smc_do_controller or spc_ffc_controller with dt=Ts)",
    "discrete_ekf": "a discrete EKF (fjctl.ekf.ekf(..., dt=Ts))",
    "plant_zoh": "a zero-order-hold plant (fjctl.plant(robot, dt=Ts))",
}

#: Meaning and unit of each signal an exported interface may carry.
SIGNAL_MEANINGS: dict[str, tuple[str, str]] = {
    "qd": ("desired link angle q_d", "rad"),
    "dqd": ("desired link velocity dq_d/dt", "rad/s"),
    "ddqd": ("desired link acceleration d2q_d/dt2", "rad/s^2"),
    "q": ("link angle q", "rad"),
    "dq": ("link velocity dq/dt", "rad/s"),
    "theta": ("motor angle theta (link side of the gear)", "rad"),
    "dtheta": ("motor velocity dtheta/dt", "rad/s"),
    "theta_m": ("measured motor angle (motor encoder)", "rad"),
    "dtheta_m": ("measured motor velocity", "rad/s"),
    "q_m": ("measured link angle (link encoder)", "rad"),
    "tau_J_m": ("measured joint torque K (q - theta) (torque sensor)", "N m"),
    "d_hat": ("estimated link-side disturbance torque", "N m"),
    "u": ("motor torque", "N m"),
    "d_link": ("external torque on the link", "N m"),
    "d_motor": ("external torque on the motor", "N m"),
}


class ExportError(ValueError):
    """A block or an option that the C export cannot represent."""


@dataclass(frozen=True)
class Signal:
    """One entry of an exported input or output vector.

    Attributes
    ----------
    label : str
        Its fjctl signal name (``"theta_m[0]"``).
    meaning : str
        What it is, with the joint.
    unit : str
        Its SI unit.
    """

    label: str
    meaning: str
    unit: str


@dataclass
class Unit:
    """What an export compiles.

    Attributes
    ----------
    kind : {"controller", "plant"}
    system : control.InterconnectedSystem
        The wired blocks (one block for a plant).
    blocks : list of KernelSystem
        The blocks, in the diagram's order.
    dt : float
        The sampling period (s).
    r, y, u : list of Signal
        A controller's reference, measurement and torque vectors; a plant's
        inputs are ``u`` and its outputs ``y`` (``r`` empty).
    x0 : ndarray
        The blocks' own initial states (``block.x0``), in state order.
    """

    kind: str
    system: ct.InterconnectedSystem
    blocks: list[KernelSystem]
    dt: float
    r: list[Signal]
    y: list[Signal]
    u: list[Signal]
    x0: np.ndarray


def _signal(label: str) -> Signal:
    base = base_name(label)
    meaning, unit = SIGNAL_MEANINGS.get(base, (base, "-"))
    index = label[len(base):]
    return Signal(label, f"{meaning}, joint {index.strip('[]')}" if index else meaning, unit)


def _kind(sys: Any) -> str | None:
    block = getattr(sys, "block", None)
    key = getattr(block, "kernel_key", None)
    return str(key[0]) if isinstance(key, tuple) and key else None


def _sampled(sys: Any, role: str, dt: float | None) -> KernelSystem:
    """``sys`` as a discrete fjctl block of period ``dt`` (a continuous one rebuilt)."""
    if not isinstance(sys, KernelSystem):
        raise ExportError(f"{role} must be an fjctl block ({'; '.join(SUPPORTED.values())}), "
                          f"got {type(sys).__name__}")
    if sys.dt == 0:
        recipe = sys.block.info.get(RECIPE_KEY)
        if dt is None:
            raise ExportError(f"{role} {sys.name!r} is continuous-time: pass dt=Ts, or build it "
                              "with dt=Ts")
        if not isinstance(recipe, Recipe) or \
                "dt" not in inspect.signature(recipe.factory).parameters:
            raise ExportError(f"{role} {sys.name!r} is continuous-time and cannot be rebuilt "
                              "with a sampling period; build it with dt=Ts")
        sys = Recipe(recipe.factory, recipe.args, {**recipe.kwargs, "dt": dt}).build()
    elif dt is not None and not np.isclose(float(sys.dt), dt, rtol=1e-12, atol=0.0):
        raise ExportError(f"dt={dt!r} differs from the sampling period of {role} "
                          f"{sys.name!r} ({sys.dt!r})")
    return sys


def _check_name(sys: KernelSystem, role: str) -> None:
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", sys.name):
        raise ExportError(f"{role} block name {sys.name!r} must be a C identifier "
                          "(letters, digits, underscores): it names the params struct's member")


def _period(dt: Any) -> float | None:
    if dt is None:
        return None
    value = float(dt)
    if not (np.isfinite(value) and value > 0):
        raise ExportError(f"dt must be a positive, finite sampling period (s), got {dt!r}")
    return value


def controller_unit(controller: Any, estimator: Any = None, dt: Any = None) -> Unit:
    """The discrete controller (and EKF) wired as the unit the digital loop runs.

    Parameters
    ----------
    controller : KernelSystem
        A discrete fjctl controller, or a continuous one (rebuilt with ``dt``).
    estimator : KernelSystem, optional
        A discrete EKF of the same period (or a continuous one, rebuilt).
    dt : float, optional
        The sampling period (s); by default the blocks'.

    Returns
    -------
    Unit

    Raises
    ------
    ExportError
        For blocks of other types, mismatched periods, a controller without
        the reference or torque signals, or a controller input that neither
        the filter estimates nor a measurement supplies.
    """
    period = _period(dt)
    ctrl = _sampled(controller, "controller", period)
    if _kind(ctrl) != "digital_controller":
        raise ExportError(f"controller {ctrl.name!r} is not {SUPPORTED['digital_controller']}")
    _check_name(ctrl, "controller")
    period = float(ctrl.dt)
    n = int(ctrl.block.info["robot"].n)
    inputs = list(ctrl.input_labels)
    references = [f"{b}[{i}]" for b in ("qd", "dqd", "ddqd") for i in range(n)]
    missing = [s for s in references + [f"u[{i}]" for i in range(n)]
               if s not in inputs + list(ctrl.output_labels)]
    if missing:
        raise ExportError(f"controller {ctrl.name!r} lacks the signals {missing}")
    blocks = [ctrl]
    connections: list[list[str]] = []
    measured: list[tuple[str, str]] = []  # (exported label, block.signal)
    feedback = [s for s in inputs if s not in references]
    if estimator is not None:
        est = _sampled(estimator, "estimator", period)
        if _kind(est) != "discrete_ekf":
            raise ExportError(f"estimator {est.name!r} is not {SUPPORTED['discrete_ekf']}")
        _check_name(est, "estimator")
        if est.name == ctrl.name:
            raise ExportError(f"the controller and the estimator are both named {ctrl.name!r}")
        blocks.append(est)
        # The filter's measurements first, then any feedback it does not estimate.
        for s in est.input_labels:
            if base_name(s) == "u":
                connections.append([f"{est.name}.{s}", f"{ctrl.name}.{s}"])
            else:
                measured.append((s, f"{est.name}.{s}"))
        outputs = set(est.output_labels)
        for s in feedback:
            base, index = base_name(s), s[len(base_name(s)):]
            source = next((c for c in (f"{base}_hat{index}", s) if c in outputs), None)
            if source is None:
                measured.append((s, f"{ctrl.name}.{s}"))
            else:
                connections.append([f"{ctrl.name}.{s}", f"{est.name}.{source}"])
    else:
        measured = [(s, f"{ctrl.name}.{s}") for s in feedback]
    labels = references + [m[0] for m in measured]
    if len(set(labels)) != len(labels):
        raise ExportError(f"the unit's inputs repeat a signal name: {labels}")
    torques = [f"u[{i}]" for i in range(n)]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # the diagnostic outputs go unused
        system = ct.interconnect(
            blocks, connections=connections if connections else False,
            inplist=[f"{ctrl.name}.{s}" for s in references] + [m[1] for m in measured],
            outlist=[f"{ctrl.name}.{s}" for s in torques],
            inputs=labels, outputs=torques, dt=period, name="unit", check_unused=False)
    return Unit("controller", system, blocks, period, [_signal(s) for s in references],
                [_signal(m[0]) for m in measured], [_signal(s) for s in torques],
                _natural_x0(blocks))


def plant_unit(plant: Any, dt: Any = None) -> Unit:
    """A zero-order-hold plant as an export unit (for software-in-the-loop tests).

    Parameters
    ----------
    plant : KernelSystem
        :func:`fjctl.plant` with ``dt=Ts``.
    dt : float, optional
        The sampling period (s); by default the plant's.

    Returns
    -------
    Unit
        Inputs ``u`` (the plant's: torques and the external torques),
        outputs ``y`` (its state samples).

    Raises
    ------
    ExportError
        For another block type or a mismatched period.
    """
    sys = _sampled(plant, "plant", _period(dt))
    if _kind(sys) != "plant_zoh":
        raise ExportError(f"plant {sys.name!r} is not {SUPPORTED['plant_zoh']}")
    _check_name(sys, "plant")
    system = ct.interconnect([sys], inplist=[f"{sys.name}.{s}" for s in sys.input_labels],
                             outlist=[f"{sys.name}.{s}" for s in sys.output_labels],
                             inputs=list(sys.input_labels), outputs=list(sys.output_labels),
                             dt=float(sys.dt), name="unit")
    return Unit("plant", system, [sys], float(sys.dt), [],
                [_signal(s) for s in sys.output_labels], [_signal(s) for s in sys.input_labels],
                _natural_x0([sys]))


def _natural_x0(blocks: list[KernelSystem]) -> np.ndarray:
    parts = [np.asarray(getattr(b, "x0", np.zeros(b.nstates)), dtype=float).reshape(-1)
             for b in blocks]
    return np.concatenate(parts) if parts else np.zeros(0)
