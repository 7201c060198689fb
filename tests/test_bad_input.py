"""Bad input across the public API: every case raises TypeError or ValueError naming the argument.

One row per case: ``(label, call, exception, match)``; ``match`` is a regular
expression that must occur in the message, normally the argument's name.
"""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp

from fjctl import closed_loop, metrics, models
from fjctl.baselines import smc_do_controller, spc_ffc_controller, spc_ffc_default_gains
from fjctl.blocks import KernelArgumentError, KernelBlock, KernelSystem
from fjctl.ekf import (
    covariance_matrix,
    covariance_states,
    ekf,
    initial_estimate,
    physical_covariances,
)
from fjctl.gains import (
    PAPER_GAINS,
    PaperGains,
    condition_51,
    condition_57,
    inverse_mass_bound,
    printed_fast_gains,
    stability_conditions,
)
from fjctl.plant import plant, plant_state_labels
from fjctl.reference import (
    Trajectory,
    paper_trajectory_74,
    polynomial,
    reference_system,
    sinusoid,
)
from fjctl.robot import FlexibleJointRobot
from fjctl.saturation import atan, get_saturation, tanh
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import smc_controller
from fjctl.symbolic import (
    christoffel_coriolis,
    custom_arm,
    elastic_rhs,
    flexible_joint_model,
    gravity_from_potential,
    potential_from_gravity,
    slow_manifold,
)

ROBOT = models.paper_two_link()
PLANAR = models.planar_arm([2.0, 1.0], [0.5, 0.4])
X8, U2 = np.zeros(8), np.zeros(2)
Q1, DQ1 = sp.symbols("q0:1", real=True), sp.symbols("dq0:1", real=True)
Q2, DQ2 = sp.symbols("q0:2", real=True), sp.symbols("dq0:2", real=True)
A = sp.Symbol("a", positive=True)
T_GRID = np.linspace(0.0, 1.0, 201)
E_GRID = np.sin(2 * np.pi * T_GRID)


def _planar_params(**changes: float) -> np.ndarray:
    """PLANAR's parameter vector with entries replaced by name."""
    names = list(PLANAR.module.PARAMETERS)
    p = np.array(PLANAR.parameters)
    for key, value in changes.items():
        p[names.index(key)] = value
    return p


def _robot_from(p: np.ndarray) -> FlexibleJointRobot:
    return FlexibleJointRobot(PLANAR.module, 1.0e4, 0.1, p)


def _pendulum(**kwargs):
    args = dict(M=[[1]], G=[sp.sin(Q1[0])], q=Q1, dq=DQ1, K=100.0, J=0.1, name="bad_input_1")
    args.update(kwargs)
    return models.custom_robot(**args)


# --------------------------------------------------------------------------- code execution

def test_string_matrix_entries_are_never_evaluated(tmp_path):
    marker = tmp_path / "PWNED"
    payload = f"__import__('os').system('touch {marker}')"
    calls = [
        lambda: _pendulum(M=[[payload]]),
        lambda: _pendulum(G=[payload]),
        lambda: _pendulum(C=[[payload]]),
        lambda: _pendulum(M=payload),
        lambda: custom_arm([[payload]], [0], Q1, DQ1),
        lambda: potential_from_gravity([payload], Q1),
        lambda: gravity_from_potential(payload, Q1),
        lambda: christoffel_coriolis([[payload]], Q1, DQ1),
        lambda: _pendulum(q=[payload]),
        lambda: _pendulum(parameters={payload: 1.0}),
        lambda: custom_arm([[1]], [0], Q1, DQ1, defaults={"a": payload}),
    ]
    for call in calls:
        with pytest.raises(TypeError):
            call()
    assert not marker.exists()


SYMBOLIC_CASES = [
    ("M string entry", lambda: _pendulum(M=[["1 + q0"]]), TypeError, "M entries"),
    ("G string entry", lambda: _pendulum(G=["sin(q0)"]), TypeError, "G entries"),
    ("C string entry", lambda: _pendulum(C=[["0"]]), TypeError, "C entries"),
    ("M whole string", lambda: _pendulum(M="[[1]]"), TypeError, "M must be a SymPy matrix"),
    ("M bool entry", lambda: _pendulum(M=[[True]]), TypeError, "M entries"),
    ("M object entry", lambda: _pendulum(M=[[object()]]), TypeError, "M entries"),
    ("M complex entry", lambda: _pendulum(M=[[1 + sp.I]]), ValueError, "M entries must be real"),
    ("M infinite entry", lambda: _pendulum(M=[[sp.oo]]), ValueError, "M entries"),
    ("M ragged", lambda: custom_arm([[1, 0], [0]], [0, 0], Q2, DQ2), ValueError, "M must"),
    ("M relation", lambda: _pendulum(M=[[sp.Eq(Q1[0], 1)]]), TypeError, "M entries"),
    ("q strings", lambda: _pendulum(q=["q0"]), TypeError, "q must contain sympy.Symbol"),
    ("q one string", lambda: _pendulum(q="q0"), TypeError, "q must be a sequence"),
    ("dq strings", lambda: _pendulum(dq=["dq0"]), TypeError, "dq must contain"),
    ("q repeated", lambda: custom_arm(sp.eye(2), [0, 0], (Q2[0], Q2[0]), DQ2), ValueError,
     "q must not repeat"),
    ("q is dq", lambda: _pendulum(dq=Q1), ValueError, "q and dq must be different"),
    ("parameters key str", lambda: _pendulum(parameters={"a": 1.0}), TypeError,
     "parameters keys"),
    ("parameters value str", lambda: _pendulum(M=[[A]], parameters={A: "1"}), TypeError,
     r"parameters\[a\]"),
    ("parameters value bool", lambda: _pendulum(M=[[A]], parameters={A: True}), TypeError,
     r"parameters\[a\]"),
    ("parameters value nan", lambda: _pendulum(M=[[A]], parameters={A: np.nan}), ValueError,
     r"parameters\[a\]"),
    ("parameters not a mapping", lambda: _pendulum(parameters=[A]), TypeError,
     "parameters must be a mapping"),
    ("arm parameters strings", lambda: custom_arm([[1]], [0], Q1, DQ1, parameters=["a"]),
     TypeError, "parameters must contain"),
    ("defaults value str", lambda: custom_arm([[1]], [0], Q1, DQ1, defaults={"a": "1"}),
     TypeError, "defaults"),
    ("name not identifier", lambda: _pendulum(name="my-arm"), ValueError, "name must be"),
    ("name keyword", lambda: _pendulum(name="class"), ValueError, "name must be"),
    ("name not str", lambda: _pendulum(name=3), TypeError, "name must be a string"),
    ("K string", lambda: _pendulum(K="100"), TypeError, "K"),
    ("J negative", lambda: _pendulum(J=-0.1), ValueError, "J must be positive"),
    ("G from potential, V string", lambda: gravity_from_potential("q0**2", Q1), TypeError, "V"),
    ("potential, q strings", lambda: potential_from_gravity([sp.sin(Q1[0])], ["q0"]), TypeError,
     "q must contain"),
    ("slow manifold u_s string", lambda: slow_manifold(
        flexible_joint_model(custom_arm([[1]], [0], Q1, DQ1)), ["u"]), TypeError, "u_s"),
    ("elastic rhs Z shape", lambda: elastic_rhs(
        flexible_joint_model(custom_arm([[1]], [0], Q1, DQ1)), sp.Matrix([1, 2]), [0]),
     ValueError, "Z must have length 1"),
    ("elastic rhs model", lambda: elastic_rhs("model", [0], [0]), TypeError, "model"),
    ("flexible model arm", lambda: flexible_joint_model("arm"), TypeError, "arm"),
    ("christoffel, dq strings", lambda: christoffel_coriolis(sp.eye(1), Q1, ["dq0"]), TypeError,
     "dq must contain"),
]


def test_sympy_constants_are_accepted_as_parameter_values():
    robot = _pendulum(M=[[A]], parameters={A: sp.pi}, name="bad_input_pi")
    np.testing.assert_allclose(robot.M([0.3]), [[np.pi]], rtol=1e-15, atol=0)


# --------------------------------------------------------------------------- inertia

INERTIA_CASES = [
    ("custom M negative", lambda: _pendulum(M=[[-1]], name="bad_m_neg"), ValueError,
     "positive definite"),
    ("custom M singular", lambda: _pendulum(M=[[0]], name="bad_m_zero"), ValueError,
     "positive definite"),
    ("custom M indefinite", lambda: models.custom_robot(
        sp.Matrix([[1, 0], [0, -1]]), [0, 0], Q2, DQ2, K=1.0, J=1.0, name="bad_m_indef"),
     ValueError, "positive definite"),
    ("custom M indefinite somewhere", lambda: models.custom_robot(
        sp.Matrix([[1 + 2 * sp.cos(Q2[1]), 0], [0, 1]]), [0, 0], Q2, DQ2, K=1.0, J=1.0,
        name="bad_m_cos"), ValueError, "positive definite"),
    ("custom M negative parameter", lambda: _pendulum(
        M=[[A]], parameters={A: -2.0}, name="bad_m_param"), ValueError, "positive definite"),
    ("custom M singular 2x2", lambda: models.custom_robot(
        sp.Matrix([[1, 1], [1, 1]]), [0, 0], Q2, DQ2, K=1.0, J=1.0, name="bad_m_sing"),
     ValueError, "positive definite"),
    ("robot negative mass", lambda: _robot_from(_planar_params(m0=-2.0)), ValueError, "m0"),
    ("robot zero mass", lambda: _robot_from(_planar_params(m1=0.0)), ValueError, "m1"),
    ("robot negative inertia", lambda: _robot_from(_planar_params(I1=-0.1)), ValueError, "I1"),
    ("robot negative length", lambda: _robot_from(_planar_params(l0=-0.5)), ValueError, "l0"),
    ("robot com beyond link", lambda: _robot_from(_planar_params(lc1=0.9)), ValueError, "lc1"),
    ("robot negative gravity", lambda: _robot_from(_planar_params(g=-9.8)), ValueError,
     "gravity"),
    ("robot nan parameter", lambda: _robot_from(_planar_params(m0=np.nan)), ValueError,
     "parameters must be finite"),
    # small enough to leave M(q) positive definite: the range check catches it
    ("robot negative payload", lambda: FlexibleJointRobot(
        models.paper_two_link_payload().module, 1.0e4, 0.1, [-0.01]), ValueError, "m_p"),
    ("robot parameters wrong length", lambda: FlexibleJointRobot(PLANAR.module, 1.0, 1.0, [1.0]),
     ValueError, "parameters must have shape"),
    ("robot parameters string", lambda: FlexibleJointRobot(PLANAR.module, 1.0, 1.0, "p"),
     TypeError, "parameters"),
    ("robot module", lambda: FlexibleJointRobot("planar_2", 1.0, 1.0), TypeError, "module"),
    ("robot K string", lambda: FlexibleJointRobot(ROBOT.module, "1e4", 0.1), TypeError, "K"),
    ("robot K bool", lambda: FlexibleJointRobot(ROBOT.module, True, 0.1), TypeError, "K"),
    ("robot K nan", lambda: FlexibleJointRobot(ROBOT.module, np.nan, 0.1), ValueError, "K"),
    ("robot J zero", lambda: FlexibleJointRobot(ROBOT.module, 1e4, [0.1, 0.0]), ValueError, "J"),
    ("robot J complex", lambda: FlexibleJointRobot(ROBOT.module, 1e4, 0.1j), TypeError, "J"),
    ("robot scale negative", lambda: FlexibleJointRobot(ROBOT.module, 1e4, 0.1,
                                                       scale=[1, -1, 1]), ValueError, "scale"),
    ("robot name", lambda: FlexibleJointRobot(ROBOT.module, 1e4, 0.1, name=3), TypeError, "name"),
    ("perturbed mass negative", lambda: ROBOT.perturbed(-1.2), ValueError, "mass"),
    ("perturbed mass zero", lambda: ROBOT.perturbed(0.0), ValueError, "mass"),
    ("perturbed mass string", lambda: ROBOT.perturbed("1.2"), TypeError, "mass"),
    ("perturbed coriolis bool", lambda: ROBOT.perturbed(coriolis=True), TypeError, "coriolis"),
    ("perturbed gravity inf", lambda: ROBOT.perturbed(gravity=np.inf), ValueError, "gravity"),
    ("perturbed gravity array", lambda: ROBOT.perturbed(gravity=[1.0, 1.0]), TypeError,
     "gravity"),
    ("with_joints K negative", lambda: ROBOT.with_joints(K=-1.0), ValueError, "K"),
    ("planar masses negative", lambda: models.planar_arm([-1.0, 1.0], 0.5), ValueError, "masses"),
    ("planar masses string", lambda: models.planar_arm("heavy", 0.5), TypeError, "masses"),
    ("planar masses mixed", lambda: models.planar_arm([1.0, "2"], 0.5), TypeError, "masses"),
    ("planar masses bool", lambda: models.planar_arm([True, 1.0], 0.5), TypeError, "masses"),
    ("planar masses empty", lambda: models.planar_arm([], 0.5), ValueError, "masses"),
    ("planar lengths string", lambda: models.planar_arm([1.0, 1.0], "long"), TypeError,
     "lengths"),
    ("planar inertias negative", lambda: models.planar_arm([1.0, 1.0], 0.5, inertias=[-1, 1]),
     ValueError, "inertias"),
    ("planar com string", lambda: models.planar_arm([1.0, 1.0], 0.5, com_distances="x"),
     TypeError, "com_distances"),
    ("planar gravity string", lambda: models.planar_arm([1.0, 1.0], 0.5, gravity="9.8"),
     TypeError, "gravity"),
    ("planar gravity bool", lambda: models.planar_arm([1.0, 1.0], 0.5, gravity=True), TypeError,
     "gravity"),
    ("planar stiffness complex", lambda: models.planar_arm([1.0, 1.0], 0.5, stiffness=1j),
     TypeError, "stiffness"),
    ("planar motor inertia zero", lambda: models.planar_arm([1.0, 1.0], 0.5, motor_inertia=0),
     ValueError, "motor_inertia"),
    ("planar name", lambda: models.planar_arm([1.0, 1.0], 0.5, name=1), TypeError, "name"),
    ("paper arm K string", lambda: models.paper_two_link(K="stiff"), TypeError, "K"),
]


# --------------------------------------------------------------------------- robot numerics

ROBOT_CASES = [
    ("M short q", lambda: ROBOT.M([0.0]), ValueError, "q must have shape"),
    ("M string q", lambda: ROBOT.M("ab"), TypeError, "q"),
    ("M nan q", lambda: ROBOT.M([np.nan, 0.0]), ValueError, "q must be finite"),
    ("C string dq", lambda: ROBOT.C(U2, ["a", "b"]), TypeError, "dq"),
    ("G long q", lambda: ROBOT.G(np.zeros(3)), ValueError, "q must have shape"),
    ("dynamics short x", lambda: ROBOT.dynamics(np.zeros(7), U2), ValueError, "x must have"),
    ("dynamics long u", lambda: ROBOT.dynamics(X8, np.zeros(3)), ValueError, "u must have"),
    ("dynamics None u", lambda: ROBOT.dynamics(X8, None), TypeError, "u"),
    ("dynamics state", lambda: ROBOT.dynamics(X8, U2, state="old"), ValueError, "state"),
    ("jacobian form", lambda: ROBOT.jacobian(X8, U2, form=1), ValueError, "form"),
    ("jacobian x 2-D", lambda: ROBOT.jacobian(np.zeros((2, 4)), U2), ValueError, "x must have"),
    ("slow manifold u_s", lambda: ROBOT.slow_manifold(U2, U2, [1.0]), ValueError, "u_s"),
    ("total energy x", lambda: ROBOT.total_energy(np.zeros(3)), ValueError, "x must have"),
    ("conventional_to_new x", lambda: ROBOT.conventional_to_new("x"), TypeError, "x"),
]


# --------------------------------------------------------------------------- blocks

def _tiny_block() -> KernelBlock:
    def update(t, x, u, theta):
        out = np.empty(2)
        out[0] = x[1] * theta[0][1]
        out[1] = u[0] - x[0]
        return out

    def output(t, x, u, theta):
        return x.copy()

    return KernelBlock(name="tiny", states=["a", "b"], inputs=["f"], outputs=["a", "b"],
                       update=update, output=output, params={"w": [1.0, 2.0]},
                       feedthrough=False)


SMC = smc_controller(ROBOT, rbf=False, deta="dZ")
SMC_THETA = SMC.block.pack(SMC.params)
EKF = ekf(ROBOT, "new", "paper")
EKF_THETA = EKF.block.pack(EKF.params)
PLANT = plant(ROBOT)
PLANT_THETA = PLANT.block.pack(PLANT.params)

BLOCK_CASES = [
    ("pack string", lambda: SMC.block.pack({"smc.eps_s": "ten"}), TypeError, "smc.eps_s"),
    ("pack bool", lambda: SMC.block.pack({"smc.eps_s": True}), TypeError, "smc.eps_s"),
    ("pack complex", lambda: SMC.block.pack({"smc.A_s": 7j}), TypeError, "smc.A_s"),
    ("pack None", lambda: SMC.block.pack({"smc.A_s": None}), TypeError, "smc.A_s"),
    ("pack shape", lambda: SMC.block.pack({"smc.A_s": [1, 2, 3]}), ValueError, "smc.A_s"),
    ("pack nan", lambda: SMC.block.pack({"smc.B_s": np.nan}), ValueError, "smc.B_s"),
    ("pack negative", lambda: SMC.block.pack({"smc.eps_s": -1.0}), ValueError, "eps_s"),
    ("output params string", lambda: SMC.output(0.0, [], np.zeros(14),
                                                params={"smc.eps_s": "a"}), TypeError,
     "smc.eps_s"),
    ("ekf pack Q string", lambda: EKF.block.pack({"ekf.Q": "eye"}), TypeError, "ekf.Q"),
    ("ekf pack Q indefinite", lambda: EKF.block.pack({"ekf.Q": -np.eye(8)}), ValueError,
     "ekf.Q"),
    ("reference pack string", lambda: reference_system(paper_trajectory_74()).block.pack(
        {"reference.offsets": ["a", "b"]}), TypeError, "reference.offsets"),
    ("block param string", lambda: KernelBlock(name="b", states=[], inputs=[], outputs=["y"],
                                               output=lambda t, x, u, th: x,
                                               params={"k": "one"}), TypeError,
     "parameter 'b.k'"),
    ("block name dot", lambda: KernelBlock(name="a.b", states=[], inputs=[], outputs=["y"],
                                           output=lambda t, x, u, th: x), ValueError,
     "block name"),
    ("block x0 string", lambda: KernelBlock(name="b", states=["s"], inputs=[], outputs=["y"],
                                            output=lambda t, x, u, th: x, x0="zero"), TypeError,
     "x0 of block 'b'"),
    ("block x0 shape", lambda: KernelBlock(name="b", states=["s"], inputs=[], outputs=["y"],
                                           output=lambda t, x, u, th: x, x0=[0.0, 1.0]),
     ValueError, "x0 of block 'b' must have shape"),
    ("block output not callable", lambda: KernelBlock(name="b", states=[], inputs=[],
                                                      outputs=["y"], output=3), TypeError,
     "output of block"),
    ("system of a non-block", lambda: KernelSystem("block"), TypeError, "block must be"),
    ("interpreted update short x", lambda: SMC.block.output(0.0, np.zeros(1), np.zeros(14),
                                                            SMC_THETA), ValueError,
     "x must have length 0"),
    ("interpreted plant short x", lambda: PLANT.block.update(0.0, np.zeros(7), np.zeros(6),
                                                             PLANT_THETA), ValueError,
     "block 'plant' update: x must have length 8, got length 7"),
    ("interpreted plant long u", lambda: PLANT.block.update(0.0, X8, np.zeros(7), PLANT_THETA),
     ValueError, "u must have length 6"),
    ("interpreted plant list x", lambda: PLANT.block.update(0.0, [0.0] * 8, np.zeros(6),
                                                            PLANT_THETA), TypeError,
     "x must be a float64 numpy array"),
    ("interpreted plant 2-D x", lambda: PLANT.block.update(0.0, np.zeros((8, 1)), np.zeros(6),
                                                           PLANT_THETA), ValueError,
     "x must be 1-D"),
    ("interpreted plant theta short", lambda: PLANT.block.update(0.0, X8, np.zeros(6),
                                                                 PLANT_THETA[:2]), TypeError,
     "theta must be a tuple of 4"),
    ("interpreted plant theta K", lambda: PLANT.block.update(
        0.0, X8, np.zeros(6), (PLANT_THETA[0], np.ones(1), PLANT_THETA[2], PLANT_THETA[3])),
     ValueError, r"parameter plant\.K"),
    ("ekf update short x", lambda: EKF.block.update(0.0, np.zeros(8), np.zeros(6), EKF_THETA),
     ValueError, "x must have length 44"),
    ("ekf output short u", lambda: EKF.block.output(0.0, EKF.x0, np.zeros(2), EKF_THETA),
     ValueError, "u must have length 6"),
    ("system _rhs short x", lambda: PLANT._rhs(0.0, np.zeros(4), np.zeros(6)), ValueError,
     "x must have length 8"),
    ("system _out short u", lambda: SMC._out(0.0, np.zeros(0), np.zeros(3)), ValueError,
     "u must have length 14"),
    ("system state string", lambda: PLANT._rhs(0.0, ["a"] * 8, np.zeros(6)), TypeError,
     "state or input"),
]


# --------------------------------------------------------------------------- block factories

FACTORY_CASES = [
    ("plant robot", lambda: plant("robot"), TypeError, "robot"),
    ("plant labels n", lambda: plant_state_labels(2.0), TypeError, "n must be an integer"),
    ("plant x0 shape", lambda: plant(ROBOT, x0=np.zeros(3)), ValueError, "x0"),
    ("plant x0 string", lambda: plant(ROBOT, x0="rest"), TypeError, "x0"),
    ("plant name", lambda: plant(ROBOT, name="p.q"), ValueError, "name"),
    ("smc robot", lambda: smc_controller("robot"), TypeError, "robot"),
    ("smc gains", lambda: smc_controller(ROBOT, gains="paper"), TypeError, "gains"),
    ("smc eps_s string", lambda: smc_controller(ROBOT, eps_s="10"), TypeError, "eps_s"),
    ("smc eps_s bool", lambda: smc_controller(ROBOT, eps_s=True), TypeError, "eps_s"),
    ("smc eps_s negative", lambda: smc_controller(ROBOT, eps_s=-1.0), ValueError, "eps_s"),
    ("smc A_s shape", lambda: smc_controller(ROBOT, A_s=[1.0, 2.0, 3.0]), ValueError, "A_s"),
    ("smc unknown gain", lambda: smc_controller(ROBOT, epsilon=1.0), TypeError, "epsilon"),
    ("smc rbf string", lambda: smc_controller(ROBOT, rbf="yes"), TypeError, "rbf"),
    ("smc deta", lambda: smc_controller(ROBOT, deta="raw"), ValueError, "deta"),
    ("smc saturation", lambda: smc_controller(ROBOT, saturation="cubic"), ValueError,
     "saturation"),
    ("smc name", lambda: smc_controller(ROBOT, name=""), ValueError, "name"),
    ("smc x0", lambda: smc_controller(ROBOT, x0=[1.0, 2.0]), ValueError, "x0"),
    ("smc x0 string", lambda: smc_controller(ROBOT, x0="zeros"), TypeError, "x0"),
    ("smc filter time", lambda: smc_controller(ROBOT, filter_time_constant=0.0), ValueError,
     "filter_time_constant"),
    ("smc gamma_s string", lambda: smc_controller(ROBOT, gamma_s="fast"), TypeError, "gamma_s"),
    ("smc_do observer gain string", lambda: smc_do_controller(ROBOT, observer_gain="fast"),
     TypeError, "observer_gain"),
    ("smc_do observer gain negative", lambda: smc_do_controller(ROBOT, observer_gain=-50.0),
     ValueError, "observer_gain"),
    ("smc_do deta", lambda: smc_do_controller(ROBOT, deta="raw"), ValueError, "deta"),
    ("smc_do gains", lambda: smc_do_controller(ROBOT, gains=1), TypeError, "gains"),
    ("spc_ffc robot", lambda: spc_ffc_controller("robot"), TypeError, "robot"),
    ("spc_ffc K_P string", lambda: spc_ffc_controller(ROBOT, K_P="1"), TypeError, "K_P"),
    ("spc_ffc K_D shape", lambda: spc_ffc_controller(ROBOT, K_D=[1.0, 2.0, 3.0]), ValueError,
     "K_D"),
    ("spc_ffc K_v nan", lambda: spc_ffc_controller(ROBOT, K_v=np.nan), ValueError, "K_v"),
    ("spc_ffc name", lambda: spc_ffc_controller(ROBOT, name=5), TypeError, "name"),
    ("spc_ffc default gains robot", lambda: spc_ffc_default_gains(None), TypeError, "robot"),
    ("ekf robot", lambda: ekf("robot"), TypeError, "robot"),
    ("ekf Q string", lambda: ekf(ROBOT, Q="eye"), TypeError, "Q"),
    ("ekf Q shape", lambda: ekf(ROBOT, Q=np.eye(3)), ValueError, "Q must be"),
    ("ekf Q asymmetric", lambda: ekf(ROBOT, Q=np.eye(8) + np.triu(np.ones((8, 8)), 1)),
     ValueError, "Q must be symmetric"),
    ("ekf Q negative", lambda: ekf(ROBOT, Q=-1.0), ValueError, "Q must be positive definite"),
    ("ekf Q nan", lambda: ekf(ROBOT, Q=np.full(8, np.nan)), ValueError, "Q must be finite"),
    ("ekf Q complex", lambda: ekf(ROBOT, Q=1j), TypeError, "Q"),
    ("ekf R bool", lambda: ekf(ROBOT, R=np.ones(4, dtype=bool)), TypeError, "R"),
    ("ekf R shape", lambda: ekf(ROBOT, R=np.eye(8)), ValueError, "R must be"),
    ("ekf R empty", lambda: ekf(ROBOT, R=[]), ValueError, "R must be"),
    ("ekf P0 singular", lambda: ekf(ROBOT, P0=np.zeros((8, 8))), ValueError, "P0 must be"),
    ("ekf P0 None entries", lambda: ekf(ROBOT, P0=[None] * 8), TypeError, "P0"),
    ("ekf sensors unknown", lambda: ekf(ROBOT, sensors="torque"), ValueError,
     r"sensors must be one of \['motor', 'motor\+torque', 'motor\+link'\], got 'torque'"),
    ("ekf sensors list", lambda: ekf(ROBOT, sensors=["motor"]), ValueError,
     "sensors must be one of"),
    ("discrete ekf sensors unknown", lambda: ekf(ROBOT, sensors="link", dt=1e-3), ValueError,
     "sensors must be one of"),
    ("ekf disturbance string", lambda: ekf(ROBOT, disturbance="on"), ValueError,
     "disturbance must be True or False"),
    ("ekf R shape with torque sensors", lambda: ekf(ROBOT, sensors="motor+torque",
                                                    R=np.eye(4)), ValueError, "R must be"),
    ("ekf Q shape with disturbance", lambda: ekf(ROBOT, disturbance=True, Q=np.eye(8)),
     ValueError, "Q must be"),
    ("ekf xhat0 shape", lambda: ekf(ROBOT, xhat0=np.zeros(3)), ValueError, "xhat0"),
    ("ekf xhat0 string", lambda: ekf(ROBOT, xhat0="zeros"), TypeError, "xhat0"),
    ("ekf state", lambda: ekf(ROBOT, "old"), ValueError, "state"),
    ("ekf jacobian", lambda: ekf(ROBOT, "new", 3), ValueError, "jacobian"),
    ("ekf name", lambda: ekf(ROBOT, name=""), ValueError, "name"),
    ("physical covariances variance", lambda: physical_covariances(ROBOT, position_var=-1.0),
     ValueError, "position_var"),
    ("physical covariances string", lambda: physical_covariances(
        ROBOT, encoder_velocity_var="small"), TypeError, "encoder_velocity_var"),
    ("physical covariances robot", lambda: physical_covariances("robot"), TypeError, "robot"),
    ("initial estimate q", lambda: initial_estimate(ROBOT, "new", [0.0], U2, U2, U2), ValueError,
     "q must be"),
    ("initial estimate dtheta", lambda: initial_estimate(ROBOT, "new", U2, U2, U2, "x"),
     TypeError, "dtheta"),
    ("covariance matrix m", lambda: covariance_matrix(np.zeros(36), "8"), TypeError, "m"),
    ("covariance states P", lambda: covariance_states("P"), TypeError, "P"),
]


# --------------------------------------------------------------------------- references and signals

REFERENCE_CASES = [
    ("sinusoid amplitude string", lambda: sinusoid("abc", omega=1.0), TypeError, "amplitude"),
    ("sinusoid omega string", lambda: sinusoid([0.1], omega="fast"), TypeError, "omega"),
    ("sinusoid phase bool", lambda: sinusoid([0.1], omega=1.0, phase=[True]), TypeError,
     "phase"),
    ("sinusoid frequency complex", lambda: sinusoid([0.1], frequency_hz=1j), TypeError,
     "frequency_hz"),
    ("sinusoid offset None", lambda: sinusoid([0.1], omega=1.0, offset=None), TypeError,
     "offset"),
    ("sinusoid empty", lambda: sinusoid([], omega=1.0), ValueError, "amplitude"),
    ("polynomial string", lambda: polynomial("1, 2"), TypeError, "coefficients"),
    ("polynomial None", lambda: polynomial([[1.0, None]]), TypeError, "coefficients"),
    ("polynomial ragged", lambda: polynomial([[1.0, 2.0], [1.0]]), ValueError, "coefficients"),
    ("trajectory amplitudes strings", lambda: Trajectory([["a"], ["b"]], [[1.0], [2.0]]),
     TypeError, "amplitudes"),
    ("trajectory omegas inf", lambda: Trajectory([[0.1]], [[np.inf]]), ValueError, "omegas"),
    ("evaluate string", lambda: paper_trajectory_74().evaluate("x"), TypeError, "t"),
    ("evaluate bool", lambda: paper_trajectory_74().evaluate(True), TypeError, "t"),
    ("evaluate nan", lambda: paper_trajectory_74().evaluate(np.nan), ValueError, "t"),
    ("evaluate_many strings", lambda: paper_trajectory_74().evaluate_many(["a"]), TypeError, "t"),
    ("reference trajectory", lambda: reference_system("traj"), TypeError, "trajectory"),
    ("reference name", lambda: reference_system(paper_trajectory_74(), name=3), TypeError,
     "name"),
    ("reference dt string", lambda: reference_system(paper_trajectory_74(), dt="fast"),
     ValueError, "dt must be"),
    ("reference dt negative", lambda: reference_system(paper_trajectory_74(), dt=-0.1),
     ValueError, "dt must be"),
    ("pulse n string", lambda: disturbance_pulse("2"), TypeError, "n must be an integer"),
    ("pulse n float", lambda: disturbance_pulse(2.0), TypeError, "n must be an integer"),
    ("pulse n bool", lambda: disturbance_pulse(True), TypeError, "n must be an integer"),
    ("pulse n zero", lambda: disturbance_pulse(0), ValueError, "n must be"),
    ("pulse link string", lambda: disturbance_pulse(2, link="15"), TypeError, "link"),
    ("pulse link shape", lambda: disturbance_pulse(2, link=[1.0, 2.0, 3.0]), ValueError, "link"),
    ("pulse motor nan", lambda: disturbance_pulse(2, motor=np.nan), ValueError, "motor"),
    ("pulse motor complex", lambda: disturbance_pulse(2, motor=[1j, 1]), TypeError, "motor"),
    ("pulse t_on string", lambda: disturbance_pulse(2, t_on="5.5"), TypeError, "t_on"),
    ("pulse t_off inf", lambda: disturbance_pulse(2, t_off=np.inf), ValueError, "t_off"),
    ("pulse window reversed", lambda: disturbance_pulse(2, t_on=7.0, t_off=6.0), ValueError,
     "t_on < t_off"),
    ("pulse name", lambda: disturbance_pulse(2, name="d.1"), ValueError, "name"),
    ("noise amplitude string", lambda: measurement_noise(2, "big", duration=1.0), TypeError,
     "amplitude"),
    ("noise amplitude negative", lambda: measurement_noise(2, -1e-3, duration=1.0), ValueError,
     "amplitude"),
    ("noise amplitude array", lambda: measurement_noise(2, [1e-3, 1e-3], duration=1.0),
     TypeError, "amplitude"),
    ("noise velocity complex", lambda: measurement_noise(2, duration=1.0,
                                                         velocity_amplitude=1j), TypeError,
     "velocity_amplitude"),
    ("noise duration zero", lambda: measurement_noise(2, duration=0.0), ValueError, "duration"),
    ("noise duration string", lambda: measurement_noise(2, duration="1"), TypeError, "duration"),
    ("noise duration huge", lambda: measurement_noise(2, duration=1e9), ValueError, "duration"),
    ("noise rate nan", lambda: measurement_noise(2, duration=1.0, rate=np.nan), ValueError,
     "rate"),
    ("noise rate bool", lambda: measurement_noise(2, duration=1.0, rate=True), TypeError, "rate"),
    ("noise seed float", lambda: measurement_noise(2, duration=1.0, seed=1.5), TypeError, "seed"),
    ("noise seed string", lambda: measurement_noise(2, duration=1.0, seed="0"), TypeError,
     "seed"),
    ("noise seed negative", lambda: measurement_noise(2, duration=1.0, seed=-1), ValueError,
     "seed"),
    ("noise seed None", lambda: measurement_noise(2, duration=1.0, seed=None), TypeError, "seed"),
    ("noise n", lambda: measurement_noise(-2, duration=1.0), ValueError, "n must be"),
    ("noise pack rate zero", lambda: measurement_noise(2, duration=1.0).block.pack(
        {"noise.rate": 0.0}), ValueError, "noise.rate"),
]


# ------------------------------------------------------------- gains, metrics, saturation

GAIN_METRIC_CASES = [
    ("gains A_s string", lambda: PaperGains(A_s="7"), TypeError, "A_s"),
    ("gains B_s bool", lambda: PaperGains(B_s=True), TypeError, "B_s"),
    ("gains eps_s negative", lambda: PaperGains(eps_s=[1.0, -1.0]), ValueError, "eps_s"),
    ("gains U matrix", lambda: PaperGains(U=np.ones((2, 2))), ValueError, "U"),
    ("gains K_d empty", lambda: PaperGains(K_d=[]), ValueError, "K_d"),
    ("gains saturation", lambda: PaperGains(saturation=3), ValueError, "saturation"),
    ("gains replace unknown", lambda: PAPER_GAINS.replace(speed=1.0), TypeError, "speed"),
    ("gains diagonal n", lambda: PAPER_GAINS.diagonal("A_s", "2"), TypeError, "n"),
    ("gains diagonal name", lambda: PAPER_GAINS.diagonal(["A_s"], 2), ValueError, "unknown gain"),
    ("condition 51 string", lambda: condition_51("400", 250.0), TypeError, "A_f"),
    ("condition 57 bound", lambda: condition_57(10.0, 250.0, 400.0, -1.0), ValueError,
     "sigma_max_minv"),
    ("stability gains", lambda: stability_conditions("gains", sigma_max_minv=1.0), TypeError,
     "gains"),
    ("stability bound string", lambda: stability_conditions(PAPER_GAINS, sigma_max_minv="1"),
     TypeError, "sigma_max_minv"),
    ("mass bound samples", lambda: inverse_mass_bound(ROBOT, samples=0), ValueError, "samples"),
    ("mass bound seed", lambda: inverse_mass_bound(ROBOT, seed=0.5), TypeError, "seed"),
    ("mass bound q strings", lambda: inverse_mass_bound(ROBOT, q=[["a", "b"]]), TypeError, "q"),
    ("mass bound bounds", lambda: inverse_mass_bound(ROBOT, bounds=(1.0, -1.0)), ValueError,
     "bounds"),
    ("printed gains A_f", lambda: printed_fast_gains(ROBOT, U2, "1", 1.0, 1.0), TypeError,
     "A_f"),
    ("printed gains robot", lambda: printed_fast_gains("r", U2, 1.0, 1.0, 1.0), TypeError,
     "robot"),
    ("rms t string", lambda: metrics.rms("t", E_GRID), TypeError, "t"),
    ("rms e strings", lambda: metrics.rms(T_GRID, ["a"] * T_GRID.size), TypeError, "e"),
    ("rms t_start nan", lambda: metrics.rms(T_GRID, E_GRID, t_start=np.nan), ValueError,
     "t_start"),
    ("rms t_stop string", lambda: metrics.rms(T_GRID, E_GRID, t_stop="1"), TypeError, "t_stop"),
    ("adjusting band string", lambda: metrics.adjusting_time(T_GRID, E_GRID, "0.1"), TypeError,
     "band"),
    ("adjusting relative string", lambda: metrics.adjusting_time(T_GRID, E_GRID, 0.1,
                                                                 relative="yes"), TypeError,
     "relative"),
    ("adjusting t0 string", lambda: metrics.adjusting_time(T_GRID, E_GRID, 0.1, t0="0"),
     TypeError, "t0"),
    ("steady window string", lambda: metrics.steady_state_error(T_GRID, E_GRID, "0.5"),
     TypeError, "window"),
    ("power cutoff string", lambda: metrics.high_frequency_power_share(T_GRID, E_GRID, "10"),
     TypeError, "cutoff_hz"),
    ("power fs negative", lambda: metrics.high_frequency_power_share(T_GRID, E_GRID, 10.0,
                                                                     fs=-1.0), ValueError, "fs"),
    ("atan s string", lambda: atan("s"), TypeError, "s"),
    ("tanh s bool", lambda: tanh([True, False]), TypeError, "s"),
    ("atan factor string", lambda: atan(1.0, factor="2"), ValueError, "factor"),
    ("saturation name", lambda: get_saturation(3), ValueError, "saturation"),
]


# --------------------------------------------------------------------------- closed loop

PLANT3 = plant(models.three_link_arm())

CLOSED_LOOP_CASES = [
    ("robot", lambda: closed_loop("robot"), TypeError, "robot"),
    ("controller string", lambda: closed_loop(ROBOT, "smc"), TypeError, "controller"),
    ("controller robot", lambda: closed_loop(ROBOT, ROBOT), TypeError, "controller"),
    ("plant string", lambda: closed_loop(ROBOT, SMC, plant="plant"), TypeError, "plant"),
    ("estimator robot", lambda: closed_loop(ROBOT, SMC, estimator=ROBOT), TypeError,
     "estimator"),
    ("reference list", lambda: closed_loop(ROBOT, SMC, reference=[1.0, 2.0]), TypeError,
     "reference"),
    ("disturbance number", lambda: closed_loop(ROBOT, SMC, disturbance=1.0), TypeError,
     "disturbance"),
    ("noise string", lambda: closed_loop(ROBOT, SMC, estimator=EKF, noise="noise"), TypeError,
     "noise"),
    ("name", lambda: closed_loop(ROBOT, SMC, name=3), TypeError, "name"),
    ("controller without u", lambda: closed_loop(ROBOT, plant(ROBOT, name="p2")), ValueError,
     "controller must have outputs u.*u is missing"),
    ("plant of another arm", lambda: closed_loop(ROBOT, SMC, plant=PLANT3), ValueError,
     "plant must have outputs"),
    ("plant robot of another arm", lambda: closed_loop(ROBOT, SMC, plant=models.three_link_arm()),
     ValueError, "plant must be for 2 joints"),
    ("reference of another arm", lambda: closed_loop(ROBOT, SMC, reference=sinusoid(
        [0.1, 0.1, 0.1], omega=1.0)), ValueError, "reference must be for 2 joints"),
    ("estimator without estimates", lambda: closed_loop(ROBOT, SMC, estimator=plant(
        ROBOT, name="p2")), ValueError, "estimator must have outputs q_hat"),
    ("reference without qd", lambda: closed_loop(ROBOT, SMC, reference=disturbance_pulse(2)),
     ValueError, "reference must have outputs qd"),
    ("disturbance without torques", lambda: closed_loop(
        ROBOT, SMC, disturbance=reference_system(paper_trajectory_74(), name="r2")), ValueError,
     "disturbance must have outputs d_link"),
    ("noise without noise outputs", lambda: closed_loop(
        ROBOT, SMC, estimator=EKF, noise=disturbance_pulse(2)), ValueError,
     "noise must have outputs n_theta"),
]

ALL_CASES = (
    SYMBOLIC_CASES + INERTIA_CASES + ROBOT_CASES + BLOCK_CASES + FACTORY_CASES
    + REFERENCE_CASES + GAIN_METRIC_CASES + CLOSED_LOOP_CASES
)


@pytest.mark.parametrize(("call", "exc", "match"), [c[1:] for c in ALL_CASES],
                         ids=[c[0] for c in ALL_CASES])
def test_bad_input_raises_naming_the_argument(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_case_labels_are_unique():
    labels = [c[0] for c in ALL_CASES]
    assert len(labels) == len(set(labels))


# --------------------------------------------------------------------------- checked kernels


def test_kernels_check_lengths_and_keep_the_raw_ones():
    block = _tiny_block()
    theta = block.pack({})
    x, u = np.array([1.0, 2.0]), np.array([3.0])
    # The checked kernel computes what the raw one does.
    np.testing.assert_array_equal(block.update(0.0, x, u, theta), [4.0, 2.0])
    cases = [
        ((np.zeros(1), u, theta), "x must have length 2, got length 1"),
        ((np.zeros(50), u, theta), "x must have length 2, got length 50"),
        ((x, np.zeros(0), theta), "u must have length 1, got length 0"),
    ]
    for args, match in cases:
        with pytest.raises(KernelArgumentError, match=match) as info:
            block.update(0.0, *args)
        assert isinstance(info.value, ValueError)
    with pytest.raises(ValueError, match=r"theta\[0\] \(parameter tiny\.w\) must have shape "
                                         r"\(2,\), got \(1,\)"):
        block.update(0.0, x, u, (np.zeros(1),))
    with pytest.raises(KernelArgumentError, match="block 'tiny' output: x must have length 2"):
        block.output(0.0, np.zeros(3), u, theta)
    # The raw kernels are the ones given; the checked ones wrap them.
    assert block.raw_update is not block.update
    # Rebuilding a block from its checked kernels wraps the raw ones again.
    again = KernelBlock(name="tiny2", states=["a", "b"], inputs=["f"], outputs=["a", "b"],
                        update=block.update, output=block.output, params={"w": [1.0, 2.0]})
    assert again.raw_update is block.raw_update


# ------------------------------------------------ disturbance windows, sampling periods

def _study(**changes):
    from fjctl.studies import StudySpec

    base = dict(name="bad", controllers=["smc"], samples=1, space={},
                settings={"horizon": 2.0, "t_on": 1.2, "Ts": 2e-4})
    for key, value in changes.items():
        base[key] = {**base[key], **value}
    return StudySpec(**base)


def _config(**changes):
    from fjctl.experiments.config import Section7Config

    return Section7Config(**changes)


def _chattering(**changes):
    from fjctl.experiments.chattering_map import ChatteringMapSpec

    return ChatteringMapSpec(**changes)


PULSE = disturbance_pulse(2)

WINDOW_CASES = [
    ("pulse window empty", lambda: disturbance_pulse(2, t_on=5.5, t_off=5.5), ValueError,
     r"need t_on < t_off.*an empty window"),
    ("pulse window reversed named", lambda: disturbance_pulse(2, t_on=6.5, t_off=5.5),
     ValueError, r"disturbance_pulse window: need t_on < t_off.*reversed"),
    ("pulse override reversed", lambda: PULSE.block.pack({"disturbance.window": [6.5, 5.5]}),
     ValueError, r"parameter 'disturbance\.window' must be a time window.*reversed"),
    ("pulse override empty", lambda: PULSE.block.pack({"disturbance.window": [5.5, 5.5]}),
     ValueError, r"parameter 'disturbance\.window' must be a time window.*empty"),
    ("pulse override nan", lambda: PULSE.block.pack({"disturbance.window": [np.nan, 5.5]}),
     ValueError, r"disturbance\.window"),
    ("sampled plant window override", lambda: plant(
        ROBOT, dt=1e-3, disturbance=PULSE).block.pack({"plant.disturbance_window": [6.5, 5.5]}),
     ValueError, r"parameter 'plant\.disturbance_window' must be a time window.*reversed"),
    ("simulate window override", lambda: __import__("fjctl").simulate(
        closed_loop(ROBOT, SMC, disturbance=PULSE), 0.01,
        params={"disturbance.window": [6.5, 5.5]}, fused=False), ValueError,
     r"parameter 'disturbance\.window' must be a time window.*reversed"),
    ("config window reversed", lambda: _config(disturbance_window=(6.5, 5.5)), ValueError,
     r"disturbance_window: need t_on < t_off, got t_on = 6\.5 and t_off = 5\.5 "
     r"\(a reversed window\)"),
    ("config window empty", lambda: _config(disturbance_window=(5.5, 5.5)), ValueError,
     r"disturbance_window: need t_on < t_off.*an empty window"),
    ("config window length", lambda: _config(disturbance_window=(5.5,)), ValueError,
     r"disturbance_window must be a pair \(t_on, t_off\)"),
    ("config window string", lambda: _config(disturbance_window="5.5-6.5"), TypeError,
     "disturbance_window"),
    ("config window past horizon", lambda: _config(disturbance_window=(11.0, 12.0)),
     ValueError, "disturbance_window must start before the horizon"),
    ("config chattering window reversed", lambda: _config(chattering_window=(5.0, 1.0)),
     ValueError, r"chattering_window: need start < stop"),
    ("criteria windows reversed", lambda: __import__(
        "fjctl.experiments.config", fromlist=["Table2Criteria"]).Table2Criteria().windows(
        6.5, 5.5, 10.0), ValueError, r"disturbance window: need t_on < t_off"),
    ("chattering map window reversed", lambda: _chattering(window=(3.0, 1.0)), ValueError,
     r"ChatteringMapSpec\.window: need start < stop"),
    ("study duration zero", lambda: _study(space={"disturbance_duration": [0.0]}), ValueError,
     r"disturbance_duration must be > 0 \(length of the disturbance: its window"),
    ("study duration negative range", lambda: _study(
        space={"disturbance_duration": {"uniform": [-1.0, 1.0]}}), ValueError,
     "disturbance_duration must be > 0"),
]


def _discrete_smc(dt):
    from fjctl.digital.controllers import discrete_controller

    return discrete_controller(SMC, SMC.block.info["kernels"], dt=dt)


def _period_cases(label, call, match):
    """One case per bad period: 0, negative, NaN, inf and a denormal (its rate overflows)."""
    return [(f"{label} {name}", (lambda v=value: call(v)), ValueError, match)
            for name, value in (("zero", 0.0), ("negative", -1e-4), ("nan", np.nan),
                                ("inf", np.inf), ("denormal", 1e-320))]


def _timebase_cases(label, call, match):
    """As :func:`_period_cases` without zero (a timebase of 0 is continuous time)."""
    return [c for c in _period_cases(label, call, match) if not c[0].endswith(" zero")]


def _sampled_plant(dt):
    from fjctl.digital.plant import sampled_plant

    return sampled_plant(ROBOT, dt)


def _discrete_ekf(dt):
    from fjctl.digital.ekf import discrete_ekf

    return discrete_ekf(ROBOT, "new", "paper", dt=dt)


def _loop_matrix(Ts):
    from fjctl.digital.stability import sampled_loop_matrix

    return sampled_loop_matrix(SMC, Ts)


def _covariances(Ts):
    from fjctl.digital.ekf import discrete_covariances

    return discrete_covariances(1.0, 1.0, Ts)


def _scenario_settings(Ts):
    from fjctl.studies.scenario import ScenarioSettings

    return ScenarioSettings(Ts=Ts)


PERIOD_CASES = (
    _period_cases("sampled plant dt", _sampled_plant,
                  "dt must be a positive, finite sampling period in seconds")
    + _period_cases("discrete ekf dt", _discrete_ekf,
                    "dt must be a positive, finite sampling period in seconds")
    + _period_cases("discrete controller dt", _discrete_smc, "dt must be")
    + _period_cases("loop matrix Ts", _loop_matrix,
                    "Ts must be a positive, finite sampling period in seconds")
    + _period_cases("discrete covariances Ts", _covariances,
                    "Ts must be a positive, finite sampling period in seconds")
    + _period_cases("config Ts", lambda v: _config(Ts=v),
                    "Ts must be a positive, finite sampling period in seconds")
    + _period_cases("config ekf_sample_time", lambda v: _config(ekf_sample_time=v),
                    "ekf_sample_time must be a positive, finite sampling period in seconds")
    + _period_cases("chattering map periods", lambda v: _chattering(periods=(1e-4, v)),
                    r"ChatteringMapSpec\.periods must be a positive, finite sampling period")
    + _timebase_cases("plant dt", lambda v: plant(ROBOT, dt=v), "dt must be 0 .*or a positive")
    + _timebase_cases("smc dt", lambda v: smc_controller(ROBOT, dt=v), "dt must be 0")
    + _timebase_cases("ekf dt", lambda v: ekf(ROBOT, dt=v), "dt must be 0")
    + _timebase_cases("spc_ffc dt", lambda v: spc_ffc_controller(ROBOT, dt=v), "dt must be 0")
    + _timebase_cases("closed_loop dt", lambda v: closed_loop(ROBOT, dt=v), "dt must be 0")
    + _timebase_cases("pulse dt", lambda v: disturbance_pulse(2, dt=v), "dt must be 0")
    + _timebase_cases("scenario settings Ts", _scenario_settings, r"settings\.Ts must be")
    + _timebase_cases("study Ts grid", lambda v: _study(space={"Ts": [1e-4, v]}), "Ts must be")
    + [("config rate zero", lambda: _config(rate=0.0), ValueError, "rate must be positive"),
       ("config rate nan", lambda: _config(rate=np.nan), ValueError, "rate must be"),
       ("sampling limit Ts_min zero", lambda: __import__(
           "fjctl.digital.stability", fromlist=["sampling_limit"]).sampling_limit(
           SMC, Ts_min=0.0), ValueError, "Ts_min must be a positive, finite sampling period")]
)

OVERFLOW_CASES = [
    ("dynamics overflow", lambda: ROBOT.dynamics(np.full(8, 1e200), U2), OverflowError,
     r"FlexibleJointRobot\.dynamics: the result overflows float64.*largest \|x\| = 1e\+200"),
    ("dynamics new overflow", lambda: ROBOT.dynamics(np.full(8, 1e200), U2, "new"),
     OverflowError, r"dynamics: the result overflows"),
    ("dynamics torque overflow", lambda: ROBOT.dynamics(X8, np.full(2, 1.7e308)),
     OverflowError, r"largest \|u\| = 1\.7e\+308"),
    ("jacobian overflow", lambda: ROBOT.jacobian(np.full(8, 1e200), U2), OverflowError,
     r"FlexibleJointRobot\.jacobian: the result overflows float64"),
    ("jacobian new overflow", lambda: ROBOT.jacobian(np.full(8, 1e200), U2, "new"),
     OverflowError, r"jacobian: the result overflows"),
]

LATE_CASES = WINDOW_CASES + PERIOD_CASES + OVERFLOW_CASES


@pytest.mark.parametrize(("call", "exc", "match"), [c[1:] for c in LATE_CASES],
                         ids=[c[0] for c in LATE_CASES])
def test_bad_windows_periods_and_overflow_raise(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


def test_late_case_labels_are_unique():
    labels = [c[0] for c in ALL_CASES + LATE_CASES]
    assert len(labels) == len(set(labels))


def test_timebase_zero_is_continuous_time():
    # dt=0 is python-control's continuous timebase (every factory's default), not a period
    assert plant(ROBOT, dt=0.0).dt == 0
    assert smc_controller(ROBOT, dt=0).dt == 0
    assert disturbance_pulse(2, dt=0.0).dt == 0


def test_dynamics_of_a_large_finite_state_is_finite_or_refused():
    # a large but representable state still gives the model's finite derivative
    x = np.zeros(8)
    x[4:6] = 1e3  # motor angles 1000 rad against links at 0: Z = -1e7 N m
    f = ROBOT.dynamics(x, U2)
    assert np.all(np.isfinite(f))
    np.testing.assert_allclose(f[6:], -1e4 * 1e3 / 0.1 * np.ones(2), rtol=1e-12)


# --------------------------------------------------------- a state turning non-finite

def _ramp_loop(dt: float):
    """One state: finite up to t = 0.5 s then NaN (sampled), or growing as e^(10 t)."""
    import control as ct

    def update(t, x, u, theta):
        out = np.empty(1)
        if dt:
            out[0] = x[0] + dt * theta[0][0] if t < 0.5 else np.nan
        else:
            out[0] = theta[0][0] * x[0]
        return out

    def output(t, x, u, theta):
        return x.copy()

    block = KernelBlock(name="ramp", states=["r"], inputs=[], outputs=["y"], update=update,
                        output=output, params={"rate": [1.0 if dt else 10.0]},
                        feedthrough=False)
    return ct.interconnect([KernelSystem(block, dt=dt)], inplist=[], outlist=["ramp.y"],
                           name="loop", dt=dt)


@pytest.mark.filterwarnings("ignore:simulate.*cannot compile")  # the test's block is Python
@pytest.mark.parametrize("fused", [False, True], ids=["interpreted", "fused"])
def test_sampled_state_turning_nan_names_time_state_and_last_finite_value(fused):
    import fjctl

    with pytest.raises(fjctl.SimulationError,
                       match=r"state 'r' of block 'ramp' is non-finite \(nan\) at t = 0\.501 s; "
                             r"last finite value 0\.5 at t = 0\.5 s") as info:
        fjctl.simulate(_ramp_loop(1e-3), 1.0, [0.0], fused=fused)
    err = info.value
    assert err.reason == "non-finite" and err.state == "ramp.r"
    assert err.t == pytest.approx(0.501, abs=1e-12)
    assert np.isnan(err.value)
    # the ramp r_k = k dt at the sample before: 0.5 up to the rounding of 500 sums of 1e-3
    assert err.last_finite == pytest.approx(0.5, abs=1e-12)
    assert err.last_finite_t == pytest.approx(0.5, abs=1e-12)


def test_continuous_state_overflowing_names_time_state_and_last_finite_value():
    import fjctl
    from fjctl.closedloop import SolverSettings

    # dr/dt = 10 r from r = 1 overflows float64 at t = ln(1.8e308) / 10 = 71.0 s; the
    # solver rejects the steps into inf until its step size collapses
    with pytest.raises(fjctl.SimulationError,
                       match=r"at t = 7\d\.\d+ s; largest state against its scale: ramp\.r = "
                             r"\d\.\d+e\+30\d") as info:
        fjctl.simulate(_ramp_loop(0.0), 100.0, [1.0], fused=False,
                       solver=SolverSettings("RK45"))
    err = info.value
    assert err.reason == "solver" and err.state == "ramp.r"
    assert 70.0 < err.t < 71.0
    assert np.isfinite(err.value) and err.value > 1e300
    # the last accepted state is the solution e^(10 t) at its time (to the solver's rtol 1e-6)
    assert err.value == pytest.approx(np.exp(10.0 * err.t), rel=1e-3)
