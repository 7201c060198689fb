"""Diagrams for the fused-against-interpreted differential tests.

Every diagram the package builds (``closed_loop`` with and without an
estimator, with noise and disturbance, the baselines, the 3-link arm, the
reproduction's loops exactly as :mod:`fjctl.experiments.runs` wires them),
the gallery's diagrams, and randomly assembled ones: the same blocks in
shuffled orders, with duplicated estimators and with outputs left
unconnected.  Each entry is a zero-argument factory returning a
:class:`Case` so that a test only builds (and compiles) what it uses.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

import fjctl
from fjctl.baselines import smc_do_controller, spc_ffc_controller
from fjctl.ekf import ekf
from fjctl.plant import plant as make_plant
from fjctl.reference import (
    paper_trajectory_74,
    paper_trajectory_75,
    reference_system,
    sinusoid,
)
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import smc_controller


@dataclass
class Case:
    """A diagram, the state it starts from and the parameters it runs with."""

    diagram: ct.InterconnectedSystem
    x0: np.ndarray
    params: Mapping[str, Any] = field(default_factory=dict)


def _robot() -> fjctl.FlexibleJointRobot:
    return fjctl.models.paper_two_link()


def _case(diagram: ct.InterconnectedSystem, params: Mapping[str, Any] | None = None) -> Case:
    return Case(diagram, fjctl.closed_loop_x0(diagram, params), dict(params or {}))


def _noise(n: int, duration: float = 1.0, dt: float = 0.0) -> ct.InputOutputSystem:
    return measurement_noise(n, 1e-3, duration=duration, seed=0, dt=dt)


# -- diagrams fjctl.closed_loop builds -------------------------------------


def closed_loop_smc_rbf() -> Case:
    return _case(fjctl.closed_loop(_robot()))


def closed_loop_smc_disturbed() -> Case:
    robot = _robot()
    return _case(
        fjctl.closed_loop(
            robot,
            smc_controller(robot, rbf=False, deta="filtered", eps_s=40.0),
            plant=robot.perturbed(1.2, 1.2, 1.2),
            disturbance=disturbance_pulse(robot.n),
        ),
        {"smc.eps_s": 50.0},
    )


def _with_estimator(state: str, jacobian: str | None) -> Case:
    robot = _robot()
    args = (robot, state) if jacobian is None else (robot, state, jacobian)
    return _case(
        fjctl.closed_loop(
            robot,
            plant=robot.perturbed(1.2, 1.2, 1.2),
            estimator=ekf(*args),  # type: ignore[arg-type]
            noise=_noise(robot.n),
            disturbance=disturbance_pulse(robot.n),
        )
    )


def closed_loop_ekf_new_paper() -> Case:
    return _with_estimator("new", "paper")


def closed_loop_ekf_new_exact() -> Case:
    return _with_estimator("new", "exact")


def closed_loop_ekf_conventional() -> Case:
    return _with_estimator("conventional", None)


def closed_loop_smc_do() -> Case:
    robot = _robot()
    return _case(
        fjctl.closed_loop(robot, smc_do_controller(robot, deta="filtered"),
                          plant=robot.perturbed(1.2, 1.2, 1.2),
                          disturbance=disturbance_pulse(robot.n))
    )


def closed_loop_spc_ffc() -> Case:
    robot = _robot()
    return _case(
        fjctl.closed_loop(robot, spc_ffc_controller(robot), plant=robot.perturbed(1.2, 1.2, 1.2),
                          disturbance=disturbance_pulse(robot.n))
    )


def three_link_smc_rbf() -> Case:
    """plot_three_link_arm.py, with a disturbance and an EKF in the loop as well."""
    robot = fjctl.models.three_link_arm()
    return _case(
        fjctl.closed_loop(robot, plant=robot.perturbed(1.2, 1.2, 1.2),
                          reference=sinusoid([0.3, 0.4, 0.5], frequency_hz=0.5, phase=0.0),
                          estimator=ekf(robot, "new", "paper"), noise=_noise(robot.n),
                          disturbance=disturbance_pulse(robot.n))
    )


def twin_ekf() -> Case:
    from fjctl.experiments.loops import twin_ekf_loop

    robot = _robot()
    estimators = [ekf(robot, "conventional", name="ekf_conv"),
                  ekf(robot, "new", "paper", name="ekf_new"),
                  ekf(robot, "new", "exact", name="ekf_exact")]
    loop = twin_ekf_loop(smc_controller(robot, deta="filtered"), robot.perturbed(1.2, 1.2, 1.2),
                         paper_trajectory_75(), estimators, _noise(robot.n, 0.6))
    return _case(loop)


# -- the gallery's diagrams (docs/examples) ---------------------------------


def gallery_ekf_comparison() -> Case:
    """plot_ekf_comparison.py: both EKFs observing one full-state loop, hand-wired."""
    robot = _robot()
    n = robot.n
    reference = reference_system(paper_trajectory_75())
    controller = smc_controller(robot)
    true_plant = make_plant(robot.perturbed(1.2, 1.2, 1.2))
    noise = _noise(n, 0.6)
    filters = [ekf(robot, "conventional", name="ekf_conv"), ekf(robot, "new", "paper",
                                                                 name="ekf_new")]

    def wire(dst: str, base: str, *sources: tuple[str, str]) -> list[list[str]]:
        return [[f"{dst}.{base}[{i}]"] + [f"{src}.{sb}[{i}]" for src, sb in sources]
                for i in range(n)]

    connections: list[list[str]] = []
    for s in ("qd", "dqd", "ddqd"):
        connections += wire("smc", s, ("reference", s))
    for s in ("q", "dq", "theta", "dtheta"):
        connections += wire("smc", s, ("plant", s))
    connections += wire("plant", "u", ("smc", "u"))
    for f in filters:
        connections += wire(f.name, "theta_m", ("plant", "theta"), ("noise", "n_theta"))
        connections += wire(f.name, "dtheta_m", ("plant", "dtheta"), ("noise", "n_dtheta"))
        connections += wire(f.name, "u", ("smc", "u"))
    outlist, outputs = [], []
    for block in (reference, controller, true_plant):
        outlist += [f"{block.name}.{lab}" for lab in block.output_labels]
        outputs += list(block.output_labels)
    for block in filters:
        outlist += [f"{block.name}.{lab}" for lab in block.output_labels]
        outputs += [f"{block.name}_{lab}" for lab in block.output_labels]
    diagram = ct.interconnect(
        [reference, controller, true_plant, noise, *filters], connections=connections,
        inplist=[], outlist=outlist, outputs=outputs, name="twin_ekf", check_unused=False,
    )
    return _case(diagram)


def gallery_jacobian_47() -> Case:
    """plot_jacobian_47_vs_exact.py and plot_quickstart.py: SMC+RBF+EKF with noise."""
    robot = _robot()
    return _case(
        fjctl.closed_loop(robot, plant=robot.perturbed(1.2, 1.2, 1.2),
                          estimator=ekf(robot, "new", "paper"), noise=_noise(robot.n, 1.5))
    )


def gallery_chattering() -> Case:
    """plot_chattering_switching_gain.py: SMC without RBF at a raised switching gain."""
    robot = _robot()
    return _case(
        fjctl.closed_loop(robot, smc_controller(robot, rbf=False), plant=robot.perturbed(1.2, 1.2,
                                                                                        1.2),
                          disturbance=disturbance_pulse(robot.n)),
        {"smc.eps_s": 40.0},
    )


# -- the reproduction's diagrams, captured from fjctl.experiments.runs -------


class _Captured(Exception):
    def __init__(self, loop: ct.InterconnectedSystem, x0: np.ndarray) -> None:
        super().__init__("captured")
        self.loop, self.x0 = loop, x0


def _capture(run: Callable[..., Any], *args: Any, **kwargs: Any) -> Case:
    """The diagram and initial state a reproduction run would simulate."""
    import fjctl.experiments.runs as runs
    from fjctl.experiments.config import Section7Config
    from fjctl.experiments.runner import RunCache

    def stop(key: str, label: str, loop: Any, x0: Any, *a: Any, **k: Any) -> Any:
        raise _Captured(loop, np.asarray(x0, dtype=float))

    original = runs.run_loop
    runs.run_loop = stop
    try:
        run(RunCache(), Section7Config(), _robot(), *args, **kwargs)
    except _Captured as captured:
        return Case(captured.loop, captured.x0)
    finally:
        runs.run_loop = original
    raise AssertionError("the run did not simulate a loop")


def reproduction_tracking(kind: str, rbf: bool, with_ekf: bool, reading: str = "printed") -> Case:
    from fjctl.experiments.runs import ControllerSpec, tracking_run

    return _capture(tracking_run, ControllerSpec(kind, rbf=rbf), with_ekf=with_ekf,
                    reading=reading, progress=lambda *_: None)


def reproduction_ekf_comparison() -> Case:
    from fjctl.experiments.runs import ekf_comparison_run

    return _capture(ekf_comparison_run, progress=lambda *_: None)


# -- randomly assembled diagrams -------------------------------------------


# -- diagrams with python-control blocks of a user's (fjctl.foreign) ---------


def _pairs(dst: str, src: str, n: int) -> list[list[str]]:
    """``[dst[i], src[i]]`` for every i: one connection per signal."""
    return [[f"{dst}[{i}]", f"{src}[{i}]"] for i in range(n)]


def ekf_loop_with_measurement_filter(tau: float = 2e-4) -> ct.InterconnectedSystem:
    """SMC+RBF+EKF of the paper with a user's ``control.ss`` low-pass on the measured motor angles.

    The filter ``tau dtheta_f/dt = theta - theta_f`` sits between the plant's
    ``theta`` and the EKF's ``theta_m``; everything else is wired as
    :func:`fjctl.closed_loop` wires it.
    """
    robot = _robot()
    n = robot.n
    reference = reference_system(paper_trajectory_74(), name="reference")
    controller = smc_controller(robot, rbf=True, name="smc")
    estimator = ekf(robot, "new", name="ekf")
    plant = make_plant(robot)
    lowpass = ct.ss(
        -np.eye(n) / tau, np.eye(n) / tau, np.eye(n), np.zeros((n, n)),
        states=[f"theta_f[{i}]" for i in range(n)],
        inputs=[f"theta[{i}]" for i in range(n)],
        outputs=[f"theta_f[{i}]" for i in range(n)],
        name="lowpass",
    )
    connections = []
    for sig in ("qd", "dqd", "ddqd"):
        connections += _pairs(f"smc.{sig}", f"reference.{sig}", n)
    for sig in ("q", "dq", "theta", "dtheta"):
        connections += _pairs(f"smc.{sig}", f"ekf.{sig}_hat", n)
    connections += _pairs("plant.u", "smc.u", n)
    connections += _pairs("lowpass.theta", "plant.theta", n)
    connections += _pairs("ekf.theta_m", "lowpass.theta_f", n)
    connections += _pairs("ekf.dtheta_m", "plant.dtheta", n)
    connections += _pairs("ekf.u", "smc.u", n)
    return ct.interconnect(
        [reference, controller, estimator, lowpass, plant],
        connections=connections,
        outlist=[f"plant.q[{i}]" for i in range(n)] + [f"smc.u[{i}]" for i in range(n)]
        + [f"ekf.q_hat[{i}]" for i in range(n)],
        name="ekf_with_lowpass",
        check_unused=False,
    )


def user_pd_controller(n: int, kp: float = 200.0, kd: float = 20.0) -> ct.NonlinearIOSystem:
    """A user's motor-side PD law as a plain ``control.nlsys``.

    ``u = kp (qd - theta) + kd (dqd - dtheta)``.

    Its gains are python-control parameters (``"kp"``, ``"kd"``), so a
    simulation can override them.
    """

    def output(t, x, u, params):
        qd, dqd = u[:n], u[n : 2 * n]
        theta, dtheta = u[5 * n : 6 * n], u[6 * n :]
        return params["kp"] * (qd - theta) + params["kd"] * (dqd - dtheta)

    inputs = [f"{sig}[{i}]" for sig in ("qd", "dqd", "ddqd", "q", "dq", "theta", "dtheta")
              for i in range(n)]
    return ct.nlsys(None, output, inputs=inputs, outputs=[f"u[{i}]" for i in range(n)],
                    params={"kp": kp, "kd": kd}, name="pd")


def ekf_loop_with_user_pd() -> ct.InterconnectedSystem:
    """The EKF loop of :func:`fjctl.closed_loop`, :func:`user_pd_controller` as its controller."""
    robot = _robot()
    return fjctl.closed_loop(robot, user_pd_controller(robot.n), estimator=ekf(robot, "new"),
                             name="ekf_with_user_pd")


def foreign_blocks_mixed() -> Case:
    """A stateful user ``nlsys`` and a transfer function (realised by python-control) in one loop.

    The nlsys filters the measured link speeds (``tau dv/dt = dq - v``) and
    feeds them, through a static gain, to a PD law ``u = kp (qd - theta) -
    kd v`` built from ``control.tf`` gains; the plant carries a disturbance.
    """
    robot = _robot()
    n = robot.n
    reference = reference_system(paper_trajectory_74(), name="reference")
    plant = make_plant(robot)
    tau = 5e-3

    def speed_update(t, x, u, params):
        return (u - x) / params["tau"]

    speed = ct.nlsys(speed_update, lambda t, x, u, params: x, states=[f"v[{i}]" for i in range(n)],
                     inputs=[f"dq[{i}]" for i in range(n)], outputs=[f"v[{i}]" for i in range(n)],
                     params={"tau": tau}, name="speed")
    # u = 150 (qd - theta) - 15 v as transfer functions of one input each (static gains)
    gains = ct.ss(ct.tf([[[150.0], [0.0], [-15.0], [0.0]], [[0.0], [150.0], [0.0], [-15.0]]],
                        [[[1.0]] * 4] * 2))
    gains = ct.ss(gains.A, gains.B, gains.C, gains.D,
                  inputs=[f"e[{i}]" for i in range(n)] + [f"v[{i}]" for i in range(n)],
                  outputs=[f"u[{i}]" for i in range(n)], name="gains")
    connections = []
    for i in range(n):
        connections.append([f"gains.e[{i}]", f"reference.qd[{i}]", f"-plant.theta[{i}]"])
    connections += _pairs("gains.v", "speed.v", n)
    connections += _pairs("speed.dq", "plant.dq", n)
    connections += _pairs("plant.u", "gains.u", n)
    disturbance = disturbance_pulse(n)
    connections += _pairs("plant.d_link", "disturbance.d_link", n)
    connections += _pairs("plant.d_motor", "disturbance.d_motor", n)
    diagram = ct.interconnect(
        [reference, speed, gains, disturbance, plant], connections=connections,
        outlist=[f"plant.q[{i}]" for i in range(n)] + [f"gains.u[{i}]" for i in range(n)],
        name="foreign_mixed", check_unused=False,
    )
    return _case(diagram)


def _labels(sys: ct.InputOutputSystem, base: str, which: str) -> list[str]:
    labels = sys.input_labels if which == "inputs" else sys.output_labels
    return [lab for lab in labels if lab.split("[", 1)[0] == base]


def random_diagram(seed: int, dt: float = 0.0) -> Case:
    """A closed loop of the paper's blocks assembled at random.

    The blocks come in a shuffled order; one to three EKFs (duplicates of
    the same kind among them) observe the plant, one of them or none feeds
    the controller; noise and disturbance are present or not; a random
    subset of the outputs is exposed (the rest left unconnected), in a
    shuffled order.  With ``dt > 0`` every block is discrete at that
    period (and the controller may have a computational delay and
    quantised encoders); the same seed draws the same structure.
    """
    rng = np.random.default_rng(seed)
    robot = _robot()
    kinds = [("conventional", None), ("new", "paper"), ("new", "exact")]
    picks = rng.integers(0, len(kinds), size=int(rng.integers(1, 4)))
    estimators = []
    for k, pick in enumerate(picks):
        state, jac = kinds[int(pick)]
        args = (robot, state) if jac is None else (robot, state, jac)
        estimators.append(ekf(*args, name=f"ekf{k}", dt=dt))  # type: ignore[arg-type]
    feedback = estimators[int(rng.integers(0, len(estimators)))] if rng.random() < 0.6 else None
    reference = reference_system(paper_trajectory_74(), dt=dt)
    options: dict[str, Any] = {}
    sampled_draws = rng.random(2)  # drawn for every dt: the structure stays the seed's
    if dt:
        options = {"delay": bool(sampled_draws[0] < 0.5),
                   "quantisation": 2 * np.pi / 2**16 if sampled_draws[1] < 0.5 else None}
    controller = smc_controller(robot, rbf=bool(rng.random() < 0.7), deta="filtered", dt=dt,
                                **options)
    plant = make_plant(robot.perturbed(*rng.uniform(0.8, 1.3, size=3)), dt=dt)
    noise = _noise(robot.n, dt=dt) if rng.random() < 0.7 else None
    disturbance = disturbance_pulse(robot.n, dt=dt) if rng.random() < 0.7 else None

    rows: list[list[str]] = []

    def connect(dst: Any, dst_base: str, *sources: tuple[Any, str]) -> None:
        for i, lab in enumerate(_labels(dst, dst_base, "inputs")):
            rows.append([f"{dst.name}.{lab}"]
                        + [f"{src.name}.{_labels(src, sb, 'outputs')[i]}" for src, sb in sources])

    for base in ("qd", "dqd", "ddqd"):
        connect(controller, base, (reference, base))
    for base in ("q", "dq", "theta", "dtheta"):
        if feedback is None:
            connect(controller, base, (plant, base))
        else:
            connect(controller, base, (feedback, base + "_hat"))
    connect(plant, "u", (controller, "u"))
    if disturbance is not None:
        connect(plant, "d_link", (disturbance, "d_link"))
        connect(plant, "d_motor", (disturbance, "d_motor"))
    for est in estimators:
        for meas, state in (("theta_m", "theta"), ("dtheta_m", "dtheta")):
            sources: list[tuple[Any, str]] = [(plant, state)]
            if noise is not None:
                sources.append((noise, f"n_{state}"))
            connect(est, meas, *sources)
        connect(est, "u", (controller, "u"))

    blocks = [b for b in (reference, controller, plant, noise, disturbance, *estimators)
              if b is not None]
    blocks = [blocks[i] for i in rng.permutation(len(blocks))]
    every = [f"{b.name}.{lab}" for b in blocks for lab in b.output_labels]
    keep = rng.random(len(every)) < 0.5
    keep[int(rng.integers(0, len(every)))] = True  # at least one output
    outlist = [every[i] for i in rng.permutation(len(every)) if keep[i]]
    diagram = ct.interconnect(blocks, connections=rows, inplist=[], outlist=outlist,
                              outputs=[s.replace(".", "_") for s in outlist],
                              name=f"random{seed}" + ("_sampled" if dt else ""),
                              check_unused=False)
    return _case(diagram)


# -- sampled-data loops (fjctl.digital) ---------------------------------------

#: Sampling period of the sampled-data diagrams (s).
TS = 1e-4


def sampled_smc_rbf_disturbed() -> Case:
    """closed_loop(..., dt=Ts): the ZOH plant with the disturbance inside the period."""
    robot = _robot()
    return _case(fjctl.closed_loop(robot, plant=robot.perturbed(1.2, 1.2, 1.2),
                                   disturbance=disturbance_pulse(robot.n), dt=TS))


def sampled_ekf_loop() -> Case:
    """A discrete EKF feeding a delayed, quantised SMC+RBF; noise; intersample states."""
    robot = _robot()
    return _case(fjctl.closed_loop(
        robot,
        smc_controller(robot, dt=TS, delay=True, quantisation=2 * np.pi / 2**16),
        plant=make_plant(robot.perturbed(1.2, 1.2, 1.2), dt=TS, intersample=3,
                         disturbance=disturbance_pulse(robot.n)),
        estimator=ekf(robot, "new", "paper", dt=TS), noise=_noise(robot.n, dt=TS), dt=TS))


# -- the measurement models and the disturbance state (fjctl.sensors) ---------


def _sensor_noise(n: int, dt: float = 0.0) -> ct.InputOutputSystem:
    return measurement_noise(n, 1e-3, duration=1.0, seed=0, dt=dt, link_amplitude=1e-3,
                             torque_amplitude=0.1)


def sensors_loop(sensors: str, state: str, jacobian: str, disturbance: bool,
                 feedforward: bool, dt: float = 0.0) -> Case:
    """closed_loop with an EKF of another measurement model, a softer plant (the
    torque sensor built from its K), noise on every sensor, the feed-forward."""
    robot = _robot()
    plant = robot.perturbed(1.2, 1.2, 1.2).with_joints(K=robot.K / 1.3)
    controller = smc_controller(robot, dt=dt, disturbance_feedforward=feedforward)
    est = ekf(robot, state, jacobian, dt=dt, sensors=sensors, disturbance=disturbance)
    return _case(fjctl.closed_loop(robot, controller, plant=plant, estimator=est,
                                   noise=_sensor_noise(robot.n, dt), dt=dt or None))


def sampled_smc_do() -> Case:
    robot = _robot()
    return _case(fjctl.closed_loop(robot, smc_do_controller(robot, deta="filtered", dt=TS),
                                   plant=robot.perturbed(1.2, 1.2, 1.2),
                                   disturbance=disturbance_pulse(robot.n), dt=TS))


def sampled_spc_ffc() -> Case:
    robot = _robot()
    return _case(fjctl.closed_loop(robot, spc_ffc_controller(robot, dt=TS),
                                   plant=robot.perturbed(1.2, 1.2, 1.2),
                                   disturbance=disturbance_pulse(robot.n), dt=TS))


#: Every fixed diagram, by name.
CATALOGUE: dict[str, Callable[[], Case]] = {
    "closed_loop_smc_rbf": closed_loop_smc_rbf,
    "closed_loop_smc_disturbed": closed_loop_smc_disturbed,
    "closed_loop_ekf_new_paper": closed_loop_ekf_new_paper,
    "closed_loop_ekf_new_exact": closed_loop_ekf_new_exact,
    "closed_loop_ekf_conventional": closed_loop_ekf_conventional,
    "closed_loop_smc_do": closed_loop_smc_do,
    "closed_loop_spc_ffc": closed_loop_spc_ffc,
    "three_link_smc_rbf": three_link_smc_rbf,
    "twin_ekf": twin_ekf,
    "gallery_ekf_comparison": gallery_ekf_comparison,
    "gallery_jacobian_47": gallery_jacobian_47,
    "gallery_chattering": gallery_chattering,
    "reproduction_smc_eps10": lambda: reproduction_tracking("smc", False, False),
    "reproduction_smc_rbf": lambda: reproduction_tracking("smc", True, False),
    "reproduction_smc_rbf_ekf": lambda: reproduction_tracking("smc", True, True),
    "reproduction_smc_rbf_ekf_per_sample": lambda: reproduction_tracking(
        "smc", True, True, "per_sample"),
    "reproduction_smc_do": lambda: reproduction_tracking("smc_do", False, False),
    "reproduction_spc_ffc": lambda: reproduction_tracking("spc_ffc", False, False),
    "reproduction_ekf_comparison": reproduction_ekf_comparison,
    "foreign_ekf_with_lowpass": lambda: _case(ekf_loop_with_measurement_filter()),
    "foreign_ekf_with_user_pd": lambda: _case(ekf_loop_with_user_pd()),
    "foreign_mixed": foreign_blocks_mixed,
    "sampled_smc_rbf_disturbed": sampled_smc_rbf_disturbed,
    "sampled_ekf_loop": sampled_ekf_loop,
    "sampled_smc_do": sampled_smc_do,
    "sensors_torque_new_exact": lambda: sensors_loop("motor+torque", "new", "exact", False,
                                                     False),
    "sensors_torque_conventional_disturbance": lambda: sensors_loop(
        "motor+torque", "conventional", "exact", True, False),
    "sensors_link_new_paper_disturbance_ff": lambda: sensors_loop(
        "motor+link", "new", "paper", True, True),
    "sensors_motor_disturbance_ff": lambda: sensors_loop("motor", "new", "exact", True, True),
    "sampled_sensors_torque_disturbance_ff": lambda: sensors_loop(
        "motor+torque", "new", "exact", True, True, dt=TS),
    "sampled_sensors_link_conventional": lambda: sensors_loop(
        "motor+link", "conventional", "exact", False, False, dt=TS),
    "sampled_spc_ffc": sampled_spc_ffc,
}

#: Diagrams whose compilation is long enough to leave them to the slow run
#: (each sampled-data loop compiles its own discrete kernels; the default run
#: keeps the one that holds every discrete block type and option).
SLOW_CATALOGUE = frozenset({"sampled_smc_rbf_disturbed", "sampled_smc_do", "sampled_spc_ffc"})
