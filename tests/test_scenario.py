"""One scenario description, any robot: fjctl.scenario and the studies built on it."""

from __future__ import annotations

import math
import sys
import textwrap

import numpy as np
import pytest

import fjctl
from fjctl.gains import PAPER_GAINS, inverse_mass_bound
from fjctl.reference import paper_trajectory_74
from fjctl.scenario import (
    RobotSpec,
    TrackingScenario,
    scenario_disturbance,
    scenario_gains,
)
from fjctl.signals import disturbance_pulse
from fjctl.studies import ScenarioSettings, StudySpec
from fjctl.studies.scenario import build_loop, run_one

PANDA_READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)


def _rel(a, b):
    a, b = np.asarray(a, float), np.asarray(b, float)
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


# -- RobotSpec --------------------------------------------------------------------------


def test_robot_spec_defaults_to_the_paper_arm():
    spec = RobotSpec()
    assert spec.model == "paper_two_link" and spec.is_paper_arm
    robot = spec.build()
    assert robot.n == 2 and np.allclose(robot.K, 1e4) and np.allclose(robot.J, 0.1)
    assert spec.build() is robot  # built once per process


def test_robot_spec_replaces_a_models_joints():
    spec = RobotSpec(model="three_link_arm", stiffness=(3e3, 2e3, 1e3), motor_inertia=0.05)
    robot = spec.build()
    assert list(robot.K) == [3e3, 2e3, 1e3] and np.allclose(robot.J, 0.05)
    assert not spec.is_paper_arm
    assert not RobotSpec(model="paper_two_link", stiffness=5e3).is_paper_arm


@pytest.mark.parametrize("kwargs, match", [
    ({"model": "paper_two_link", "urdf": "a.urdf"}, "one of model and urdf"),
    ({"model": "no_such_arm"}, "no such built-in robot"),
    ({"model": "not a name"}, "robot.model"),
    ({"model": "three_link_arm", "joints": ("j1",)}, "URDF arm only"),
    ({"model": "three_link_arm", "locked": {"j": 0.0}}, "URDF arm only"),
    ({"urdf": "a.urdf", "motor_inertia": 0.1}, "needs stiffness"),
    ({"urdf": "a.urdf", "stiffness": 1e3}, "needs motor_inertia"),
    ({"model": "three_link_arm", "stiffness": -1.0}, "robot.stiffness"),
    ({"model": "three_link_arm", "stiffness": [1e3, math.inf]}, "robot.stiffness"),
    ({"urdf": "a.urdf", "stiffness": 1.0, "motor_inertia": 1.0, "locked": {"j": "x"}},
     "robot.locked"),
])
def test_robot_spec_refuses_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        RobotSpec(**kwargs)


def test_robot_spec_from_a_table(tmp_path):
    with pytest.raises(ValueError, match="unknown keys"):
        RobotSpec.from_mapping({"modle": "paper_two_link"})
    (tmp_path / "arm.urdf").write_text("<robot/>")
    spec = RobotSpec.from_mapping({"urdf": "arm.urdf", "stiffness": 1e3, "motor_inertia": 0.1},
                                  base=tmp_path)
    assert spec.urdf == str(tmp_path / "arm.urdf") and spec.model is None
    record = spec.record()
    assert len(record["urdf_sha256"]) == 64
    (tmp_path / "arm.urdf").write_text("<robot name='x'/>")
    assert spec.record()["urdf_sha256"] != record["urdf_sha256"]
    with pytest.raises(ValueError, match="is not a file"):
        RobotSpec(urdf=str(tmp_path / "missing.urdf"), stiffness=1.0, motor_inertia=1.0).build()


def test_a_users_factory(tmp_path, monkeypatch):
    (tmp_path / "my_arms.py").write_text(textwrap.dedent("""
        import fjctl
        def stiff_paper_arm():
            return fjctl.models.paper_two_link(K=2e4)
        def not_a_robot():
            return 3
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    assert np.allclose(RobotSpec(model="my_arms:stiff_paper_arm").build().K, 2e4)
    with pytest.raises(ValueError, match="not a robot"):
        RobotSpec(model="my_arms:not_a_robot").build()
    with pytest.raises(ValueError, match="cannot load"):
        RobotSpec(model="my_arms:missing").build()
    sys.modules.pop("my_arms", None)


# -- TrackingScenario on the paper's arm: the Section 7 loop --------------------------


def test_the_paper_arm_scenario_is_the_section_7_loop():
    """The description's loop equals one wired by hand from the paper's values."""
    scenario = TrackingScenario(controller="smc_rbf", Ts=1e-4, scale_M=1.2, scale_C=1.2,
                                scale_G=1.2, t_on=5.5)
    loop, x0, info = scenario.build()
    assert info["gains"] is PAPER_GAINS
    robot = fjctl.models.paper_two_link()
    by_hand = fjctl.closed_loop(
        robot, fjctl.smc_controller(robot, PAPER_GAINS, rbf=True, eps_s=10.0, dt=1e-4),
        plant=robot.perturbed(1.2, 1.2, 1.2), reference=paper_trajectory_74(),
        disturbance=disturbance_pulse(2, link=15.0, motor=5.0, t_on=5.5, t_off=6.5, dt=1e-4),
        dt=1e-4)
    assert loop.nstates == by_hand.nstates
    rng = np.random.default_rng(7)
    for t in (0.0, 5.6):
        x = x0 + 1e-2 * rng.standard_normal(x0.size)
        np.testing.assert_allclose(loop.dynamics(t, x, []), by_hand.dynamics(t, x, []),
                                   rtol=1e-13, atol=1e-13)
        np.testing.assert_allclose(loop.output(t, x, []), by_hand.output(t, x, []),
                                   rtol=1e-13, atol=1e-13)
    traj = scenario.trajectory()
    for t in (0.0, 0.13, 1.7):
        for a, b in zip(traj.evaluate(t), paper_trajectory_74().evaluate(t), strict=True):
            np.testing.assert_array_equal(a, b)


def test_the_paper_disturbance_and_its_scaling():
    link, motor = scenario_disturbance(RobotSpec())
    assert list(link) == [15.0, 15.0] and list(motor) == [5.0, 5.0]
    arm = RobotSpec(model="three_link_arm")
    link, motor = scenario_disturbance(arm)
    ratio = inverse_mass_bound(fjctl.models.paper_two_link()) / inverse_mass_bound(
        fjctl.models.three_link_arm())
    np.testing.assert_allclose(link, np.full(3, 15.0 * ratio), rtol=1e-12)
    np.testing.assert_allclose(motor, 5.0 * fjctl.models.three_link_arm().J / 0.1, rtol=1e-12)
    scenario = TrackingScenario(robot=arm, disturbance_link=[1.0, 2.0, 3.0],
                                disturbance_scale=2.0)
    link2, motor2 = scenario.disturbance_torques()
    assert list(link2) == [2.0, 4.0, 6.0]
    np.testing.assert_allclose(motor2, 2.0 * motor, rtol=1e-15)
    with pytest.raises(ValueError, match="disturbance_link"):
        TrackingScenario(robot=arm, disturbance_link=[1.0, 2.0]).disturbance_torques()


def test_gains_on_another_arm_are_designed_for_its_period():
    from fjctl.gain_design import design_gains

    arm = RobotSpec(model="three_link_arm")
    gains = scenario_gains(arm, "auto", 1e-4)
    expected = design_gains(fjctl.models.three_link_arm(), 1e-4).gains
    for name in ("A_f", "B_f", "B_s", "K_d", "gamma_s"):
        np.testing.assert_array_equal(getattr(gains, name), getattr(expected, name))
    assert scenario_gains(arm, "paper", 1e-4) is PAPER_GAINS
    assert scenario_gains(RobotSpec(), "auto", 0.0) is PAPER_GAINS
    with pytest.raises(ValueError, match="Ts > 0"):
        scenario_gains(arm, "designed", 0.0)
    with pytest.raises(ValueError, match="gains must be one of"):
        scenario_gains(arm, "tuned", 1e-4)


def test_an_arm_started_about_an_offset():
    offset = (0.3, -0.2, 0.1)
    scenario = TrackingScenario(robot=RobotSpec(model="three_link_arm"),
                                controller="smc_rbf_ekf", Ts=1e-4, offset=offset, horizon=0.5,
                                t_on=0.2, disturbance_duration=0.1)
    loop, x0, info = scenario.build()
    names = list(loop.state_labels)
    plant = [x0[names.index(f"plant_{s}[{i}]")] for s in ("q", "theta") for i in range(3)]
    assert plant == [*offset, *offset]
    ekf = [lab for lab in names if lab.startswith("ekf")]
    xhat = x0[[names.index(lab) for lab in ekf[:12]]]
    # new state (45): Z = K (q - theta) = 0, dZ = 0, theta = offset, dtheta = 0
    np.testing.assert_allclose(xhat, [0, 0, 0, 0, 0, 0, *offset, 0, 0, 0], atol=1e-15)
    traj = scenario.trajectory()
    qd, _, _ = traj.evaluate(0.0)
    np.testing.assert_allclose(qd, np.array(offset) + np.sin(np.pi / (6.0 + np.arange(3)))
                               / (5 * np.pi), rtol=1e-14)


@pytest.mark.parametrize("kwargs, match", [
    ({"controller": "pid"}, "controller must be one of"),
    ({"gains": "tuned"}, "gains must be one of"),
    ({"Ts": -1e-4}, "Ts"),
    ({"scale_K": 0.0}, "scale_K"),
    ({"disturbance_duration": -1.0}, "disturbance window"),
    ({"robot": RobotSpec(model="three_link_arm"), "payload": 1.0}, "payload"),
    ({"ekf_sensors": "camera"}, "ekf_sensors"),
    ({"ekf_covariances": "identity"}, "ekf_covariances"),
    ({"ekf_sample_time": 0.0}, "ekf_sample_time"),
    ({"velocity_noise": -1.0}, "velocity_noise"),
    ({"ekf_stiffness": 0.0}, "ekf_stiffness"),
    ({"controller": "smc_rbf_ekf", "feedback_noise": True}, "feedback_noise"),
])
def test_tracking_scenario_refuses_bad_input(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TrackingScenario(**kwargs)
    with pytest.raises(TypeError, match="feedback_noise"):
        TrackingScenario(feedback_noise=1)


@pytest.mark.parametrize("reading", ["printed", "per_sample"])
def test_the_reproductions_continuous_ekf_loop_is_the_one_wired_by_hand(reading):
    """fjctl reproduce builds its runs from the scenario: the continuous SMC+RBF+EKF
    loop with the paper's Q = R = I, as printed or per 1 ms sample, equals the loop
    wired from the blocks."""
    from fjctl.experiments.config import Section7Config
    from fjctl.experiments.runs import ControllerSpec, section7_scenario, tracking_loop
    from fjctl.signals import measurement_noise

    cfg = Section7Config()
    robot = fjctl.models.paper_two_link()
    spec = ControllerSpec("smc", rbf=True)
    scenario = section7_scenario(cfg, spec, with_ekf=True, reading=reading)
    assert scenario.controller == "smc_rbf_ekf" and scenario.Ts == 0.0
    loop, x0, _, settings = tracking_loop(cfg, robot, spec, with_ekf=True, reading=reading)
    assert settings["scenario"] == scenario.record()
    tau = 1e-3 if reading == "per_sample" else 1.0
    estimator = fjctl.ekf(robot, "new", "paper", Q=np.eye(8) / tau, R=np.eye(4) * tau,
                          P0=np.eye(8), name="ekf")
    by_hand = fjctl.closed_loop(
        robot, fjctl.smc_controller(robot, PAPER_GAINS, rbf=True, eps_s=10.0),
        plant=robot.perturbed(1.2, 1.2, 1.2), reference=paper_trajectory_74(),
        disturbance=disturbance_pulse(2, link=15.0, motor=5.0, t_on=5.5, t_off=6.5),
        estimator=estimator, noise=measurement_noise(2, 1e-3, duration=10.0, seed=cfg.seed))
    assert list(loop.state_labels) == list(by_hand.state_labels)
    rng = np.random.default_rng(11)
    for t in (0.0, 5.7):
        x = x0 + 1e-3 * rng.standard_normal(x0.size)
        np.testing.assert_allclose(loop.dynamics(t, x, []), by_hand.dynamics(t, x, []),
                                   rtol=1e-13, atol=1e-13)


def test_the_reproduction_refuses_what_its_scenario_cannot_be():
    from fjctl.experiments.config import Section7Config
    from fjctl.experiments.runs import ControllerSpec, section7_scenario, tracking_loop

    cfg = Section7Config()
    with pytest.raises(ValueError, match="feeds SMC\\+RBF"):
        section7_scenario(cfg, ControllerSpec("smc_do"), with_ekf=True)
    with pytest.raises(ValueError, match="paper's gains"):
        section7_scenario(cfg, ControllerSpec("smc", gains=PAPER_GAINS.replace(B_f=1.0)))
    with pytest.raises(ValueError, match="reading must be one of"):
        section7_scenario(cfg, ControllerSpec("smc"), reading="hourly")
    with pytest.raises(ValueError, match="paper's two-link arm"):
        tracking_loop(cfg, fjctl.models.paper_two_link().with_joints(K=[5e3, 5e3]),
                      ControllerSpec("smc"))


# -- studies on any robot ---------------------------------------------------------------


def test_study_spec_names_its_robot(tmp_path):
    spec_file = tmp_path / "three.toml"
    spec_file.write_text(textwrap.dedent("""
        [study]
        name = "three"
        controllers = ["smc_rbf"]
        samples = 1
        metrics = ["rms_e", "margins"]

        [settings]
        horizon = 0.6
        Ts = 1.0e-4
        t_on = 0.3
        chatter_start = 0.1
        trajectory_offset = [0.1, 0.0, -0.1]

        [robot]
        model = "three_link_arm"

        [space]
        scale_K = [1.1]
    """))
    spec = StudySpec.from_toml(spec_file)
    assert spec.settings.robot == RobotSpec(model="three_link_arm")
    assert spec.record()["settings"]["robot"]["model"] == "three_link_arm"
    assert spec.digest() != StudySpec.from_dict(
        {**_tables(spec_file), "robot": {"model": "paper_two_link"}}).digest()
    run = spec.space.cells()[0]
    row = run_one("smc_rbf", dict(run), spec.settings, spec.metrics)
    assert row["status"] == "ok", row["reason"]
    assert {"rms_e[0]", "rms_e[1]", "rms_e[2]"} <= set(row)
    assert math.isfinite(row["margin_57"]) and row["margin_57"] > 0
    # the reference's excursion about the offset, not its distance from 0
    assert row["reference_peak"] < 1.0 / (5 * np.pi) + 1e-9


def _tables(path):
    import tomllib

    return tomllib.loads(path.read_text())


def test_study_settings_refuse_bad_robot_settings():
    with pytest.raises(ValueError, match="unknown keys"):
        ScenarioSettings.from_mapping({}, robot={"model": "three_link_arm", "stiff": 1.0})
    with pytest.raises(ValueError, match="trajectory_offset"):
        ScenarioSettings(trajectory_offset=[0.0, "a"])
    with pytest.raises(ValueError, match="settings.gains"):
        ScenarioSettings(gains="tuned")
    with pytest.raises(ValueError, match="table"):
        StudySpec.from_dict({"study": {}, "robots": {}})


def test_payload_on_another_arm_fails_the_run_with_the_reason():
    settings = ScenarioSettings(robot=RobotSpec(model="three_link_arm"), horizon=0.4, t_on=0.2,
                                chatter_start=0.1)
    row = run_one("smc", {"payload": 1.0}, settings, ["rms_e"])
    assert row["status"] == "failed" and "payload" in row["reason"]
    assert {"rms_e[0]", "rms_e[2]"} <= set(row)


def test_a_urdf_arm_and_the_same_arm_as_a_model_run_alike(tmp_path, monkeypatch):
    """The same planar arm from URDF (Newton-Euler) and from planar_arm (Lagrange)."""
    from test_urdf import _planar_urdf

    masses, lengths, coms, inertias = [2.0, 1.0], [0.6, 0.4], [0.3, 0.2], [0.05, 0.02]
    urdf = tmp_path / "planar.urdf"
    urdf.write_text(_planar_urdf(masses, lengths, coms, inertias))
    (tmp_path / "planar_model.py").write_text(textwrap.dedent(f"""
        import fjctl
        def arm():
            return fjctl.models.planar_arm({masses}, {lengths}, {coms}, {inertias},
                                           stiffness=2e3, motor_inertia=0.05)
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    common = {"horizon": 0.5, "Ts": 1e-4, "t_on": 0.3, "chatter_start": 0.1,
              "trajectory_offset": [0.2, 0.1]}
    rows = []
    for robot in (RobotSpec(urdf=str(urdf), stiffness=2e3, motor_inertia=0.05,
                            name="planar_scenario"),
                  RobotSpec(model="planar_model:arm")):
        settings = ScenarioSettings(robot=robot, **common)
        loop, x0, info = build_loop("smc_rbf", {"scale_M": 1.1}, settings)
        rows.append(run_one("smc_rbf", {"scale_M": 1.1}, settings, ["rms_e"]))
        assert rows[-1]["status"] == "ok", rows[-1]["reason"]
    sys.modules.pop("planar_model", None)
    for key in ("rms_e[0]", "rms_e[1]", "tracking_rms", "tracking_peak"):
        assert rows[0][key] == pytest.approx(rows[1][key], rel=1e-8)


# -- the chattering map on any robot ----------------------------------------------------


def test_a_chattering_map_cell_on_the_paper_arm_is_the_loop_it_was():
    """The map's cell, built from the scenario, equals the loop wired by hand."""
    from fjctl.experiments.chattering_map import Cell, ChatteringMapSpec
    from fjctl.signals import measurement_noise

    spec = ChatteringMapSpec(horizon=0.5, window=(0.2, 0.5))
    cell = Cell("smc_rbf", 40.0, 2e-4, 0.1, True)
    loop, x0, _ = spec.scenario(cell).build()
    robot = fjctl.models.paper_two_link()
    controller = fjctl.smc_controller(robot, rbf=True, eps_s=40.0, saturation_factor=10.0,
                                      dt=2e-4)
    noise = measurement_noise(2, 1e-3, duration=0.5 + 2e-4, rate=1.0 / 2e-4, seed=0,
                              velocity_amplitude=0.0, dt=2e-4)
    by_hand = fjctl.closed_loop(robot, controller,
                                plant=fjctl.plant(robot.perturbed(1.2, 1.2, 1.2), dt=2e-4),
                                noise=noise, dt=2e-4)
    np.testing.assert_array_equal(x0, fjctl.closedloop.closed_loop_x0(by_hand))
    rng = np.random.default_rng(3)
    for t in (0.0, 0.3):
        x = x0 + 1e-3 * rng.standard_normal(x0.size)
        np.testing.assert_allclose(loop.dynamics(t, x, []), by_hand.dynamics(t, x, []),
                                   rtol=1e-14, atol=1e-14)


def test_a_chattering_map_on_another_arm(tmp_path):
    from fjctl.experiments.chattering_map import (
        ChatteringMapSpec,
        robot_option,
        run_map,
    )

    offset = (0.1, 0.0, -0.1)
    spec = ChatteringMapSpec(eps_s=(10.0,), periods=(1e-4,), widths=(1.0,),
                             controllers=("smc_rbf",), noise=(False,), horizon=0.4,
                             window=(0.2, 0.4), robot=RobotSpec(model="three_link_arm"),
                             offset=offset)
    rows = run_map(spec, progress=lambda *_: None)
    assert rows[0]["status"] == "ok", rows[0]["reason"]
    assert len(rows[0]["tv_u"]) == 3 and max(rows[0]["rms_e"]) < 0.05
    assert spec.record()["robot"]["model"] == "three_link_arm"
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(textwrap.dedent("""
        [study]
        name = "s"
        controllers = ["smc"]
        samples = 1
        [settings]
        trajectory_offset = [0.1, 0.0, -0.1]
        [robot]
        model = "three_link_arm"
    """))
    assert robot_option(str(spec_file)) == (RobotSpec(model="three_link_arm"), offset)
    assert robot_option("three_link_arm") == (RobotSpec(model="three_link_arm"), 0.0)
    with pytest.raises(ValueError, match="no such built-in robot"):
        robot_option("no_such_arm")
    import fjctl.cli

    assert fjctl.cli.main(["chattering-map", "--robot", "no_such_arm", "--quick",
                           "--out", str(tmp_path / "m")]) == 2


def test_the_physical_filter_of_another_arm_knows_its_scenario():
    """Its Q and R come from the scenario's own torques and motion, not the paper arm's."""
    from fjctl.ekf import covariances

    arm = RobotSpec(model="three_link_arm")
    scenario = TrackingScenario(robot=arm, controller="smc_rbf_ekf", Ts=1e-4,
                                ekf_covariances="physical", disturbance_scale=2.0,
                                offset=(0.1, 0.0, -0.1))
    link, motor = scenario_disturbance(arm)
    want = covariances(fjctl.models.three_link_arm(), "new", ts=1e-4,
                       torque_noise={"link": float(link.max()), "motor": float(motor.max())},
                       trajectory=scenario.trajectory())
    got = scenario.filter_covariances()
    for key in ("Q", "R", "P0"):
        np.testing.assert_array_equal(got[key], want[key])
    default = covariances(fjctl.models.three_link_arm(), "new", ts=1e-4)
    assert not np.allclose(got["Q"], default["Q"])
    loop, _, _ = scenario.build()
    block = next(s for s in loop.syslist if s.name == "ekf")
    np.testing.assert_array_equal(np.asarray(block.params["ekf.Q"]).reshape(want["Q"].shape),
                                  want["Q"])


def test_the_shipped_panda_spec_names_the_shipped_urdf():
    from pathlib import Path

    from fjctl.urdf import PANDA_LOCKED, PANDA_READY, PANDA_URDF

    spec = StudySpec.from_toml("panda_robustness")
    robot = spec.settings.robot
    assert Path(robot.urdf).resolve() == PANDA_URDF.resolve() and PANDA_URDF.is_file()
    assert dict(robot.locked) == PANDA_LOCKED
    np.testing.assert_allclose(spec.settings.trajectory_offset, PANDA_READY, rtol=1e-15)
    assert spec.n_runs == 500 and spec.settings.ekf_covariances == "physical"


# -- the runner: TrackingScenario.simulate and run_status --------------------------------


def test_a_scenario_simulates_itself_and_a_stopped_run_is_judged():
    from fjctl.closedloop import SimulationError
    from fjctl.scenario import run_status

    scenario = TrackingScenario(controller="smc_rbf", Ts=1e-4, horizon=0.05)
    resp, loop, info = scenario.simulate()
    assert resp.time.size == 501 and resp.time[-1] == pytest.approx(0.05)
    assert info["Ts"] == 1e-4 and loop.dt == 1e-4
    # a continuous run records at the rate asked for
    cont, _, _ = TrackingScenario(controller="spc_ffc", Ts=0.0, horizon=0.02).simulate(rate=500)
    assert cont.time.size == 11
    # a period far beyond the sampling limit: the run diverges and is stopped
    heavy = TrackingScenario(controller="smc", Ts=3e-3, horizon=2.0)
    with pytest.raises(SimulationError) as err:
        heavy.simulate()
    assert run_status(err.value) == "diverged"
    assert run_status(SimulationError("budget", reason="budget")) == "failed"
    assert run_status(ValueError("bad")) == "failed"


def test_a_filter_told_the_payloads_torque_keeps_the_arm():
    """An unmodelled 1.5 kg payload loses the arm under the default covariances (their
    15 N m of link torque); stating the payload's torque (ekf_link_torque) keeps it."""
    base = TrackingScenario(controller="smc_rbf_ekf", Ts=1e-4, horizon=1.0, t_on=0.8,
                            disturbance_duration=0.1, payload=1.5, ekf_covariances="physical")
    with pytest.raises(fjctl.SimulationError) as err:
        base.simulate()
    assert err.value.reason == "bound"
    told = base.replace(ekf_link_torque=60.0)
    resp, loop, _ = told.simulate()
    labels = list(loop.state_labels)
    q = resp.states[[labels.index(f"plant_q[{i}]") for i in range(2)]]
    qd, _, _ = told.trajectory().evaluate_many(resp.time)
    assert np.abs(qd - q)[:, resp.time >= 0.5].max() < 0.1


def test_the_link_torque_of_the_physical_filter_enters_q_as_its_variance():
    def q_of(value):
        scenario = TrackingScenario(controller="smc_rbf_ekf", Ts=1e-4, horizon=0.1,
                                    ekf_covariances="physical", ekf_link_torque=value)
        return np.asarray(scenario.build()[0].params["ekf.Q"], float)

    q0, q15, q60 = q_of(0.0), q_of(15.0), q_of(60.0)
    grown = q60 - q0
    assert np.abs(grown).max() > 0
    # a source of standard deviation s adds s^2 times one matrix
    np.testing.assert_allclose(grown, 16.0 * (q15 - q0), rtol=1e-6,
                               atol=1e-9 * np.abs(grown).max())
    # None is the pulse's 15 N m: fjctl.ekf's own default on the paper's arm
    default = TrackingScenario(controller="smc_rbf_ekf", Ts=1e-4, horizon=0.1,
                               ekf_covariances="physical").build()[0].params["ekf.Q"]
    np.testing.assert_allclose(np.asarray(default, float), q15, rtol=1e-9,
                               atol=1e-12 * np.abs(q15).max())
    with pytest.raises(ValueError, match="ekf_link_torque"):
        TrackingScenario(ekf_link_torque=-1.0)


def test_the_payload_torque_the_studies_page_derives():
    """docs/studies.rst: 2 kg at the tip multiplies the second link's inertia by about
    five and makes torques of 284 and 177 N m (peaks), 201 N m RMS on joint 1, along
    (74); a uniform 0-2 kg payload's torque spread is then about 58 N m."""
    from fjctl.models import paper_two_link_payload

    arm, loaded = fjctl.models.paper_two_link(), paper_two_link_payload(2.0)
    assert loaded.M(np.zeros(2))[1, 1] / arm.M(np.zeros(2))[1, 1] == pytest.approx(5.0,
                                                                                   rel=0.02)
    t = np.linspace(0.0, 1.0, 401)
    qd, dqd, ddqd = paper_trajectory_74().evaluate_many(t)
    extra = np.array([
        (loaded.M(q) - arm.M(q)) @ a + (loaded.C(q, v) - arm.C(q, v)) @ v
        + loaded.G(q) - arm.G(q) for q, v, a in zip(qd.T, dqd.T, ddqd.T, strict=True)])
    np.testing.assert_allclose(np.abs(extra).max(axis=0), [284.0, 177.0], rtol=0.005)
    rms = np.sqrt(np.mean(extra**2, axis=0))
    assert rms[0] == pytest.approx(201.0, rel=0.005)
    spread = (2.0 / np.sqrt(12.0)) / 2.0 * rms[0]  # sigma of U(0, 2) kg, per kg of torque
    assert spread == pytest.approx(58.0, rel=0.01)
