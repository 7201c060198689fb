"""The closed loop of Figure 2: its wiring and its initial state.

:func:`closed_loop` wires reference, controller, optional estimator, plant
and optional exogenous signals (disturbance torques, measurement noise)
with :func:`control.interconnect`, by signal name:

=====================  =============================================
controller input       comes from
=====================  =============================================
``qd, dqd, ddqd``      the reference
``q, dq``              the plant (full state) or ``q_hat, dq_hat``
``theta, dtheta``      the plant (full state) or ``theta_hat, dtheta_hat``
=====================  =============================================

The plant's ``u`` comes from the controller's ``u``; the estimator sees
``theta_m = theta (+ n_theta)``, ``dtheta_m = dtheta (+ n_dtheta)`` and the
controller's ``u`` (without an estimator the noise is added to the
controller's feedback of the same signals); the disturbance block drives the plant's ``d_link`` and
``d_motor``.  Any block can be replaced by a user's own
:class:`control.NonlinearIOSystem` with the same signal names.
:func:`closed_loop_x0` gives the diagram's initial state.

With ``dt=Ts`` the loop is a sampled-data one (:mod:`fjctl.digital`): every
block is discrete-time with that period, the plant integrates the robot over
each period with the torque held, and a disturbance acts inside the period
as the continuous function of time it is.  A loop has one timebase:
:func:`check_timebases` (also behind :func:`interconnect`) names the blocks
whose timebases differ, where python-control only says that some do.
"""

from __future__ import annotations

import difflib
import re
from collections.abc import Mapping, Sequence
from typing import Any

import control as ct
import numpy as np

from ..blocks import base_name
from ..plant import plant as make_plant
from ..reference import Trajectory, paper_trajectory_74, reference_system
from ..robot import FlexibleJointRobot

__all__ = [
    "check_timebases",
    "checked_connections",
    "checked_params",
    "closed_loop",
    "closed_loop_x0",
    "interconnect",
    "signal_labels",
]


def _timebase_text(dt: Any) -> str:
    if dt is None:
        return "dt=None (any)"
    if dt is True:
        return "dt=True (discrete, period unspecified)"
    return "dt=0 (continuous)" if dt == 0 else f"dt={dt:g} s"


def check_timebases(
    systems: Sequence[ct.InputOutputSystem], dt: Any = None, *, where: str = "the diagram"
) -> Any:
    """The common timebase of ``systems``, or a ValueError naming the blocks that differ.

    python-control cannot interconnect continuous- and discrete-time blocks,
    nor discrete blocks of different periods ("Systems have incompatible
    timebases"); this check says which blocks are which.

    Parameters
    ----------
    systems : sequence of control.InputOutputSystem
        The blocks of one diagram.
    dt : float, True or None, optional
        The timebase the diagram must have (None: whatever the blocks agree on).
    where : str
        What the blocks are, for the message.

    Returns
    -------
    float, True or None
        The common timebase (python-control's convention).

    Raises
    ------
    ValueError
        Listing every block with its timebase, when they are not compatible
        (with each other, or with ``dt``).
    """
    common = dt
    try:
        for sys in systems:
            common = ct.iosys.common_timebase(common, sys.dt)
    except ValueError:
        listing = ", ".join(f"{s.name!r} {_timebase_text(s.dt)}" for s in systems)
        wanted = "" if dt is None else f" ({_timebase_text(dt)} was asked for)"
        raise ValueError(
            f"the blocks of {where} have incompatible timebases{wanted}: {listing}. A diagram "
            "has one timebase: build every block continuous (dt=0) or every block "
            "sampled with the same dt=Ts (fjctl's factories take dt=Ts)"
        ) from None
    return common


def interconnect(syslist: Sequence[ct.InputOutputSystem], *args: Any,
                 **kwargs: Any) -> ct.InterconnectedSystem:
    """:func:`control.interconnect`, after :func:`check_timebases` of ``syslist``.

    Parameters
    ----------
    syslist : sequence of control.InputOutputSystem
        The blocks.
    *args, **kwargs
        Passed to :func:`control.interconnect`.

    Returns
    -------
    control.InterconnectedSystem

    Raises
    ------
    ValueError
        Naming the blocks, for incompatible timebases; otherwise whatever
        :func:`control.interconnect` raises.
    """
    check_timebases(list(syslist), kwargs.get("dt"), where=repr(kwargs.get("name", "the diagram")))
    return ct.interconnect(syslist, *args, **kwargs)


def _labels_by_base(sys: ct.InputOutputSystem, which: str) -> dict[str, list[str]]:
    labels = sys.input_labels if which == "inputs" else sys.output_labels
    groups: dict[str, list[str]] = {}
    for lab in labels:
        groups.setdefault(base_name(lab), []).append(lab)
    return groups


def signal_labels(sys: ct.InputOutputSystem, name: str, which: str) -> list[str]:
    """The labels ``"block.name"`` stands for in python-control's connections.

    As :func:`control.interconnect` expands a signal name: a slice
    ``"u[i:j]"`` stands for the labels ``u[k]``, ``i <= k < j``; otherwise
    the label ``name`` itself if the block has it, else every ``name[k]``
    (a base name).  Labels come in the block's order.

    Parameters
    ----------
    sys : control.InputOutputSystem
        The block.
    name : str
        A label (``"u[0]"``), a base name (``"u"``) or a slice (``"u[0:2]"``).
    which : {"inputs", "outputs"}
        Whether ``name`` is one of the block's inputs or outputs.

    Returns
    -------
    list of str
        The matching labels (empty if there are none).
    """
    labels = list(sys.input_labels if which == "inputs" else sys.output_labels)
    sliced = re.fullmatch(r"(\w+)\[(\d*):(\d*)\]", name)
    if sliced:
        base, start, stop = sliced.groups()
        low, high = int(start or 0), int(stop) if stop else None
        indices = [(lab, _index(lab, base)) for lab in labels]
        return [lab for lab, k in indices
                if k is not None and k >= low and (high is None or k < high)]
    if name in labels:
        return [name]
    return [lab for lab in labels if _index(lab, name) is not None]


def _index(label: str, base: str) -> int | None:
    """``k`` for a label ``base[k]``, else None."""
    m = re.fullmatch(re.escape(base) + r"\[(\d+)\]", label)
    return int(m.group(1)) if m else None


def checked_connections(
    blocks: Sequence[ct.InputOutputSystem], connections: Sequence[Sequence[str]]
) -> list[list[str]]:
    """Connections in python-control's syntax, checked against the blocks' signals.

    Each row is ``["dst.sig", "src1.sig", "src2.sig", ...]``: the input
    signal (a label, a base name such as ``"plant.u"`` for ``u[0]``,
    ``u[1]``, ..., or a slice, see :func:`signal_labels`) is the sum of the
    listed outputs (``"-src.sig"`` subtracts one), as
    :func:`control.interconnect` reads it.  python-control's own errors name
    neither the role of a missing signal nor the sizes that disagree; these
    do.

    Parameters
    ----------
    blocks : sequence of control.InputOutputSystem
        The blocks of the diagram.
    connections : sequence of sequence of str
        Rows of ``"block.signal"`` specifications, the input first.

    Returns
    -------
    list of list of str
        The rows, for ``control.interconnect(..., connections=...)``.

    Raises
    ------
    ValueError
        For a block name that is not among ``blocks``, an input or output
        signal a block does not have (the message lists the block's
        signals), or a source whose number of signals differs from the
        input's.
    TypeError
        For a specification that is not a string.
    """
    by_name = {b.name: b for b in blocks}

    def parse(spec: str) -> tuple[ct.InputOutputSystem, str]:
        if not isinstance(spec, str):
            raise TypeError(f"connections must hold 'block.signal' strings, got {spec!r}")
        # "-block.signal" is python-control's source with gain -1
        block, _, sig = spec.removeprefix("-").partition(".")
        if block not in by_name or not sig:
            raise ValueError(
                f"connection {spec!r} must be 'block.signal' with a block among {sorted(by_name)}"
            )
        return by_name[block], sig

    rows = []
    for row in connections:
        dst, dst_sig = parse(row[0])
        dst_labels = signal_labels(dst, dst_sig, "inputs")
        if not dst_labels:
            raise ValueError(
                f"block {dst.name!r} has no input {dst_sig!r}[i]; its inputs are {dst.input_labels}"
            )
        for spec in row[1:]:
            src, src_sig = parse(spec)
            src_labels = signal_labels(src, src_sig, "outputs")
            if not src_labels:
                raise ValueError(
                    f"block {src.name!r} has no output {src_sig!r}[i] for input "
                    f"{dst.name}.{dst_sig}; its outputs are {src.output_labels}"
                )
            if len(src_labels) != len(dst_labels):
                raise ValueError(
                    f"{src.name}.{src_sig} has {len(src_labels)} signals but "
                    f"{dst.name}.{dst_sig} has {len(dst_labels)}"
                )
        rows.append(list(row))
    return rows


def closed_loop(
    robot: FlexibleJointRobot,
    controller: ct.InputOutputSystem | None = None,
    *,
    plant: ct.InputOutputSystem | FlexibleJointRobot | None = None,
    estimator: ct.InputOutputSystem | None = None,
    reference: ct.InputOutputSystem | Trajectory | None = None,
    disturbance: ct.InputOutputSystem | None = None,
    noise: ct.InputOutputSystem | None = None,
    name: str = "closed_loop",
    dt: float | None = None,
    check_period: bool = True,
) -> ct.InterconnectedSystem:
    """The closed loop of the paper's Figure 2 as one interconnected system.

    Parameters
    ----------
    robot : FlexibleJointRobot
        The nominal robot (used for the default controller and plant).
    controller : control.InputOutputSystem, optional
        Inputs among ``qd, dqd, ddqd, q, dq, theta, dtheta`` (indexed),
        output ``u[i]``.  Default: :func:`fjctl.smc.smc_controller` with the
        paper's gains (SMC + RBF).
    plant : control.InputOutputSystem or FlexibleJointRobot, optional
        The plant block, or the true robot to build it from (for example
        ``robot.perturbed(1.2, 1.2, 1.2)``).  Default: the nominal robot.
    estimator : control.InputOutputSystem, optional
        An estimator with inputs ``theta_m, dtheta_m, u`` and outputs
        ``q_hat, dq_hat, theta_hat, dtheta_hat`` (for example
        :func:`fjctl.ekf.ekf`).  ``None`` means full-state feedback.  An
        input ``q_m`` (link encoders, ``sensors="motor+link"``) is wired
        from the plant's ``q``; an input ``tau_J_m`` (joint-torque sensors,
        ``sensors="motor+torque"``) from the plant's ``tau_J`` if it has
        one, else from a :func:`fjctl.sensors.joint_torque_sensor` block
        (named ``torque_sensor``) built from the plant's robot, the true
        stiffness.
    reference : control.InputOutputSystem or Trajectory, optional
        Outputs ``qd, dqd, ddqd``; default trajectory (74).
    disturbance : control.InputOutputSystem, optional
        Outputs ``d_link``, ``d_motor`` (see :func:`fjctl.signals.disturbance_pulse`).
    noise : control.InputOutputSystem, optional
        Outputs ``n_theta``, ``n_dtheta`` (and optionally ``n_q``,
        ``n_tau_J``, and for full-state feedback ``n_dq``): measurement
        noise added to the estimator's measurements (``n_q`` to a link
        encoder's, ``n_tau_J`` to a joint-torque sensor's), or, without an
        estimator, to the controller's feedback of those signals.
    name : str
        Name of the interconnected system.
    dt : float, optional
        Timebase of the loop: ``0`` for continuous time, a sampling period
        ``Ts > 0`` (s) for a sampled-data loop, whose default blocks are the
        discrete ones of :mod:`fjctl.digital` (``smc_controller(robot,
        dt=Ts)``, ``plant(robot, dt=Ts, disturbance=disturbance)``: the
        disturbance then acts inside each period) and whose given blocks
        must all have ``dt = Ts``.  None (default): the timebase of the
        given blocks, continuous if none is discrete.  A sampled loop
        whose fjctl controller, linearised at rest with its nominal robot,
        is unstable at ``Ts`` warns
        (:class:`fjctl.digital.stability.SamplingPeriodWarning`, with the
        largest stable period, :func:`fjctl.digital.stability.sampling_limit`).
    check_period : bool
        Make that check (default).  False skips it: for loops built where
        an unstable period is a result to record, not a mistake (the
        studies and the chattering map), since it linearises the loop.

    Returns
    -------
    control.InterconnectedSystem
        No external inputs; outputs are every block's outputs, labelled by
        their signal names (``"q[0]"``, ``"u[1]"``, ``"q_hat[0]"``, ...); a
        name that two blocks share is labelled ``"<block>_<signal>[i]"``.

    Raises
    ------
    TypeError
        For a block argument that is not a python-control system (or, for
        ``plant`` and ``reference``, a robot or a trajectory).
    ValueError
        For blocks with duplicate names, a block without the signals of its
        role (a controller without ``u``, a plant without ``q, dq, theta,
        dtheta``, ...), a controller input the loop cannot provide,
        mismatched signal sizes, or blocks of different timebases (the message names them).
    """
    if not isinstance(robot, FlexibleJointRobot):
        raise TypeError(f"robot must be a FlexibleJointRobot, got {type(robot).__name__}")
    # Every block argument is checked for its kind and its signals here:
    # otherwise a wrong value fails deep inside python-control with a
    # message that does not say which argument was wrong.
    kinds = {"plant": (FlexibleJointRobot,), "reference": (Trajectory,)}
    given = {"controller": controller, "plant": plant, "estimator": estimator,
             "reference": reference, "disturbance": disturbance, "noise": noise}
    for label, value in given.items():
        extra = kinds.get(label, ())
        if value is not None and not isinstance(value, (ct.InputOutputSystem, *extra)):
            expected = " or ".join(["a control.InputOutputSystem", *(k.__name__ for k in extra)])
            raise TypeError(f"{label} must be {expected} or None, got {type(value).__name__}")
    if not isinstance(name, str) or not name:
        raise TypeError(f"name must be a non-empty string, got {name!r}")
    for label, value in (("plant", plant), ("reference", reference)):
        if isinstance(value, (FlexibleJointRobot, Trajectory)) and value.n != robot.n:
            raise ValueError(
                f"{label} must be for {robot.n} joints like the robot, got {value.n} joints"
            )
    needs = {
        "controller": ("outputs", ("u",)),
        "plant": ("outputs", ("q", "dq", "theta", "dtheta")),
        "estimator": ("outputs", ("q_hat", "dq_hat", "theta_hat", "dtheta_hat")),
        "reference": ("outputs", ("qd", "dqd", "ddqd")),
    }
    for label, (which, bases) in needs.items():
        value = given[label]
        if isinstance(value, ct.InputOutputSystem):
            have = _labels_by_base(value, which)
            problems = [
                f"{b} has {len(have[b])} signals, expected {robot.n}" if b in have
                else f"{b} is missing"
                for b in bases if len(have.get(b, [])) != robot.n
            ]
            if problems:
                signals = ", ".join(f"{b}[0..{robot.n - 1}]" for b in bases)
                raise ValueError(
                    f"{label} must have {which} {signals} for the {robot.n}-link robot; "
                    f"in {value.name!r} {'; '.join(problems)} "
                    f"(its {which}: {getattr(value, which[:-1] + '_labels')})"
                )
    if isinstance(plant, ct.InputOutputSystem) and len(
        _labels_by_base(plant, "inputs").get("u", [])
    ) != robot.n:
        raise ValueError(f"plant must have inputs u[0..{robot.n - 1}], got {plant.input_labels}")
    if isinstance(estimator, ct.InputOutputSystem):
        have = _labels_by_base(estimator, "inputs")
        if any(len(have.get(b, [])) != robot.n for b in ("theta_m", "dtheta_m")):
            raise ValueError(
                f"estimator must have inputs theta_m[i] and dtheta_m[i] for the {robot.n}-link "
                f"robot, got {estimator.input_labels}"
            )
        for extra_input in ("q_m", "tau_J_m"):
            if extra_input in have and len(have[extra_input]) != robot.n:
                raise ValueError(f"estimator input {extra_input} has "
                                 f"{len(have[extra_input])} signals, expected {robot.n}")
    exogenous = (("disturbance", ("d_link", "d_motor")),
                 ("noise", ("n_theta", "n_dtheta", "n_q", "n_dq", "n_tau_J")))
    for label, bases in exogenous:
        value = given[label]
        if isinstance(value, ct.InputOutputSystem):
            have = _labels_by_base(value, "outputs")
            if not any(b in have for b in bases):
                raise ValueError(
                    f"{label} must have outputs {bases[0]}[i] and/or {bases[1]}[i], "
                    f"got {value.output_labels}"
                )
    given_systems = [v for v in given.values() if isinstance(v, ct.InputOutputSystem)]
    if dt is not None:
        from .._validate import as_timebase

        dt = as_timebase(dt, "dt")
    # The disturbance of a sampled loop goes into the plant fjctl builds
    # (evaluated inside each period); a given plant takes it as sampled inputs.
    embedded: dict[str, Any] = {"disturbance": disturbance} if (
        disturbance is not None and not isinstance(plant, ct.InputOutputSystem)) else {}
    timed = [s for s in given_systems if not (s is disturbance and embedded)]
    loop_dt = check_timebases(timed, dt, where=f"closed_loop {name!r}")
    loop_dt = 0.0 if loop_dt is None else loop_dt
    if loop_dt is True:
        raise ValueError("dt=True (a discrete loop without a period) cannot be simulated; "
                         "give the sampling period, dt=Ts")
    sampled = bool(loop_dt)
    if not sampled:
        embedded = {}
    if controller is None:
        from ..smc import smc_controller

        controller = smc_controller(robot, dt=loop_dt)
    if plant is None:
        plant = make_plant(robot, dt=loop_dt, **embedded)
    elif isinstance(plant, FlexibleJointRobot):
        plant = make_plant(plant, dt=loop_dt, **embedded)
    if embedded:
        disturbance = None
    if not isinstance(check_period, bool):
        raise TypeError(f"check_period must be True or False, got {check_period!r}")
    if sampled and check_period:
        # Like the stability conditions, the sampling period is checked
        # where the loop is built: a loop linearised at rest that is
        # unstable at Ts warns, with the largest stable period.
        from ..digital.stability import check_sampling_period

        check_sampling_period(controller, loop_dt)
    ref_sys: ct.InputOutputSystem
    if reference is None:
        ref_sys = reference_system(paper_trajectory_74(), dt=loop_dt)
    elif isinstance(reference, Trajectory):
        ref_sys = reference_system(reference, dt=loop_dt)
    else:
        ref_sys = reference


    # A joint-torque measurement (sensors="motor+torque") reads the plant
    # through the true stiffness: the plant's own tau_J, or a sensor block
    # built from the plant's robot.
    torque_sensor = None
    measures_torque = estimator is not None and "tau_J_m" in _labels_by_base(estimator, "inputs")
    plant_outputs = _labels_by_base(plant, "outputs")
    if estimator is not None and measures_torque and "tau_J" not in plant_outputs:
        from ..sensors import joint_torque_sensor

        true_robot = getattr(getattr(plant, "block", None), "info", {}).get("robot")
        if not isinstance(true_robot, FlexibleJointRobot):
            raise ValueError(
                f"estimator {estimator.name!r} measures the joint torques (tau_J_m), but the "
                f"plant {plant.name!r} has no output tau_J[i] and is no fjctl plant whose "
                "robot gives the true stiffness; give the plant as a FlexibleJointRobot or a "
                "block with outputs tau_J[i]")
        torque_sensor = joint_torque_sensor(true_robot, dt=loop_dt)

    candidates = (ref_sys, controller, estimator, plant, torque_sensor, disturbance, noise)
    blocks: list[ct.InputOutputSystem] = [b for b in candidates if b is not None]
    names = [b.name for b in blocks]
    if len(set(names)) != len(names):
        raise ValueError(f"block names must be unique, got {names}")

    conn: list[list[str]] = []
    ctrl_inputs = _labels_by_base(controller, "inputs")
    feedback = estimator if estimator is not None else plant
    suffix = "_hat" if estimator is not None else ""
    sources = {
        "qd": (ref_sys, "qd"),
        "dqd": (ref_sys, "dqd"),
        "ddqd": (ref_sys, "ddqd"),
        "q": (feedback, "q" + suffix),
        "dq": (feedback, "dq" + suffix),
        "theta": (feedback, "theta" + suffix),
        "dtheta": (feedback, "dtheta" + suffix),
    }
    if "d_hat" in ctrl_inputs:
        # the disturbance feed-forward (smc_controller(disturbance_feedforward=True))
        # reads the estimated link torque of an EKF with the disturbance state
        if estimator is None or "d_hat" not in _labels_by_base(estimator, "outputs"):
            raise ValueError(
                f"controller {controller.name!r} has the disturbance feed-forward (input "
                "d_hat), which needs an estimator with the disturbance state (outputs "
                "d_hat[i]: fjctl.ekf.ekf(..., disturbance=True)); "
                + ("the loop has no estimator" if estimator is None else
                   f"estimator {estimator.name!r} has outputs {estimator.output_labels}"))
        sources["d_hat"] = (estimator, "d_hat")
    for base in ctrl_inputs:
        if base not in sources:
            raise ValueError(
                f"controller input {base!r} is not provided by the loop; "
                f"available signals: {sorted(sources)}"
            )
        src, src_base = sources[base]
        row = [f"{controller.name}.{base}", f"{src.name}.{src_base}"]
        if noise is not None and estimator is None and base in ("q", "dq", "theta", "dtheta") \
                and f"n_{base}" in _labels_by_base(noise, "outputs"):
            row.append(f"{noise.name}.n_{base}")  # a noisy full-state measurement
        conn.append(row)
    conn.append([f"{plant.name}.u", f"{controller.name}.u"])
    if disturbance is not None:
        for base in ("d_link", "d_motor"):
            if base in _labels_by_base(disturbance, "outputs"):
                conn.append([f"{plant.name}.{base}", f"{disturbance.name}.{base}"])
    if torque_sensor is not None:
        for base in ("q", "theta"):
            conn.append([f"{torque_sensor.name}.{base}", f"{plant.name}.{base}"])
    if estimator is not None:
        est_inputs = _labels_by_base(estimator, "inputs")
        readings = [("theta_m", plant, "theta"), ("dtheta_m", plant, "dtheta")]
        if "q_m" in est_inputs:
            readings.append(("q_m", plant, "q"))  # link encoders
        if "tau_J_m" in est_inputs:
            readings.append(("tau_J_m", torque_sensor or plant, "tau_J"))
        for meas, src, state in readings:
            row = [f"{estimator.name}.{meas}", f"{src.name}.{state}"]
            if noise is not None and f"n_{state}" in _labels_by_base(noise, "outputs"):
                row.append(f"{noise.name}.n_{state}")
            conn.append(row)
        conn.append([f"{estimator.name}.u", f"{controller.name}.u"])

    outlist = [f"{b.name}.{lab}" for b in blocks for lab in b.output_labels]
    # Output labels are the blocks' own signal names ("q[0]", "u[1]", ...);
    # a name used by two blocks is prefixed with the block name instead.
    counts: dict[str, int] = {}
    for b in blocks:
        for lab in b.output_labels:
            counts[lab] = counts.get(lab, 0) + 1
    labels = [
        lab if counts[lab] == 1 else f"{b.name}_{lab}" for b in blocks for lab in b.output_labels
    ]
    return ct.interconnect(
        blocks,
        connections=checked_connections(blocks, conn),
        inplist=[],
        outlist=outlist,
        outputs=labels,
        name=name,
        check_unused=False,
    )


def checked_params(sys: ct.InputOutputSystem, params: Any) -> dict[str, Any]:
    """``params`` checked against the parameters of ``sys``.

    :func:`fjctl.closedloop.simulate` and :func:`closed_loop_x0` check
    their ``params=`` here: python-control ignores a key that is no
    parameter of the system, so a misspelt gain would silently keep its
    default.

    Parameters
    ----------
    sys : control.InputOutputSystem
        The diagram (or fused system) whose ``params`` are the valid keys.
    params : dict or None
        Overrides by prefixed key (``"smc.eps_s"``).

    Returns
    -------
    dict
        A copy of ``params`` (empty for None).

    Raises
    ------
    ValueError
        For keys that are no parameter of ``sys``; the message lists the
        valid keys and suggests close matches (a key without its block
        prefix is told the prefixed ones).
    TypeError
        For ``params`` that is not a mapping, a key that is not a string or
        a value that is not a number or an array of numbers.
    """
    if params is None:
        return {}
    if not isinstance(params, Mapping):
        raise TypeError(f"params must be a dict, got {type(params).__name__}")
    valid = sorted(getattr(sys, "params", {}) or {})
    unknown = [key for key in params if key not in valid]
    if unknown:
        hints = []
        for key in unknown:
            if not isinstance(key, str):
                raise TypeError(f"params keys must be strings, got {key!r}")
            prefixed = [k for k in valid if k.split(".", 1)[-1] == key]
            close = prefixed or difflib.get_close_matches(key, valid, n=3)
            hint = f"{key!r}"
            if prefixed:
                hint += f" (keys are prefixed with the block name: {', '.join(map(repr, close))})"
            elif close:
                hint += f" (did you mean {', '.join(map(repr, close))}?)"
            hints.append(hint)
        raise ValueError(
            f"params: unknown key{'s' if len(unknown) > 1 else ''} {'; '.join(hints)}; "
            f"the parameters of {sys.name!r} are {valid}"
        )
    for key, value in params.items():
        try:
            kind = np.asarray(value).dtype.kind
        except (TypeError, ValueError):
            kind = "O"
        if kind not in "biuf":
            raise TypeError(f"params[{key!r}] must be a number or an array of numbers, "
                            f"got {type(value).__name__} {value!r}")
    return dict(params)


def closed_loop_x0(
    sys: ct.InterconnectedSystem, params: Mapping[str, Any] | None = None, **overrides: Any
) -> np.ndarray:
    """Initial state of a diagram from its blocks' natural initial states.

    Each block contributes its ``x0`` attribute (fjctl blocks define one:
    the plant's rest state, an EKF's ``[xhat0, P0]``, zero RBF weights) or
    zeros; keyword arguments override blocks by name.  A block whose
    natural initial state depends on its inputs at ``t = 0`` (the
    sliding-mode controller's filtered ``dh_s/dt``, started at ``h_s(0)``)
    is then initialised from the diagram's signals at ``t = 0``.

    Parameters
    ----------
    sys : control.InterconnectedSystem
        A diagram (or a fused system's ``diagram``).
    params : dict, optional
        The parameter overrides the simulation will use (initial states
        computed from the signals at ``t = 0`` depend on them).
    **overrides : array_like
        ``block_name=x0`` replacements.

    Returns
    -------
    ndarray, shape (sys.nstates,)

    Raises
    ------
    TypeError
        For a ``sys`` that is neither a diagram nor a fused system, and bad
        ``params`` (see :func:`checked_params`).
    ValueError
        For ``params`` keys that are no parameter of ``sys`` (listing the
        valid ones), overrides naming no block, or an override of the wrong
        size.
    """
    diagram = getattr(sys, "diagram", sys)
    if not isinstance(diagram, ct.InterconnectedSystem):
        raise TypeError(
            "sys must be a diagram (control.InterconnectedSystem) or a fused system, "
            f"got {type(sys).__name__}"
        )
    params = checked_params(sys, params)
    names = [s.name for s in diagram.syslist]
    unknown = set(overrides) - set(names)
    if unknown:
        raise ValueError(f"no blocks named {sorted(unknown)}; blocks are {names}")
    parts = []
    for s in diagram.syslist:
        if s.name in overrides:
            x = np.asarray(overrides[s.name], dtype=float).reshape(-1)
        else:
            x = np.asarray(getattr(s, "x0", np.zeros(s.nstates)), dtype=float).reshape(-1)
        if x.shape != (s.nstates,):
            raise ValueError(
                f"initial state of {s.name!r} must have {s.nstates} entries, got {x.size}"
            )
        parts.append(x)
    x0 = np.concatenate(parts) if parts else np.zeros(0)
    # Blocks whose natural initial state depends on their inputs at t = 0
    # (a filtered derivative started at h_s(0), say) declare an
    # "initializer"; evaluate the diagram's signals at t = 0 and apply it.
    pending = [
        i
        for i, s in enumerate(diagram.syslist)
        if s.name not in overrides
        and callable(getattr(getattr(s, "block", None), "info", {}).get("initializer"))
    ]
    if pending:
        diagram._update_params(params)
        ulist, _ = diagram._compute_static_io(0.0, x0, np.zeros(diagram.ninputs))
        for i in pending:
            s = diagram.syslist[i]
            start = diagram.input_offset[i]
            inputs = ulist[start : start + s.ninputs]
            x_block = np.asarray(
                s.block.info["initializer"](inputs, params=dict(params)), dtype=float
            )
            offset = diagram.state_offset[i]
            x0[offset : offset + s.nstates] = x_block
    return x0

