"""Flexible-joint models from URDF (fjctl.urdf) against Pinocchio's rigid-body algorithms."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin  # a test dependency (the "test" extra): never skipped
import pytest

import fjctl
from fjctl.urdf import PANDA_LOCKED, PANDA_URDF, URDFError, from_urdf, read_chain

DATA = Path(__file__).parent / "data" / "urdf"
#: The arms of example-robot-data (kinematic and inertial data only; see
#: data/urdf/README; the Panda's ships with fjctl), with the joints a
#: flexible-joint model locks.
ARMS = {
    "panda": (PANDA_URDF, PANDA_LOCKED),
    "ur5": (DATA / "ur5.urdf", {}),
    "kinova": (DATA / "kinova.urdf", {}),
}
STATES = 100


def _rel(a, b):
    return float(np.max(np.abs(a - b)) / max(np.max(np.abs(b)), 1e-300))


@pytest.fixture(scope="module", params=sorted(ARMS))
def arm(request):
    filename, locked = ARMS[request.param]
    path = filename
    robot = from_urdf(path, stiffness=5000.0, motor_inertia=0.5, locked=locked)
    model = pin.buildModelFromUrdf(str(path))
    lock = [model.getJointId(j) for j in locked]
    reduced = pin.buildReducedModel(model, lock, pin.neutral(model)) if lock else model
    reduced.gravity.linear = np.array([0.0, 0.0, -fjctl.models.STANDARD_GRAVITY])
    return robot, reduced


def _configuration(model, q):
    """Pinocchio's configuration for joint angles q ((cos, sin) for unbounded joints)."""
    out = []
    for i in range(1, model.njoints):
        joint = model.joints[i]
        angle = q[i - 1]
        out += [np.cos(angle), np.sin(angle)] if joint.nq == 2 else [angle]
    return np.array(out)


def test_rigid_dynamics_equal_pinocchio(arm):
    # M (CRBA), C dq + G and G (RNEA), and the RNEA derivatives, at 100
    # seeded states, to 1e-10 relative (1e-8 for the derivatives).
    robot, model = arm
    data = model.createData()
    module, p = robot.module, robot.parameters
    rng = np.random.default_rng(20261225)
    worst = dict.fromkeys(("M", "G", "nle", "dtau_dq", "dtau_dv", "C_dq", "bias"), 0.0)
    unit = np.ones(3)
    for _ in range(STATES):
        q, dq, a = (rng.uniform(-np.pi, np.pi, robot.n), rng.uniform(-3, 3, robot.n),
                    rng.uniform(-5, 5, robot.n))
        qp = _configuration(model, q)
        M = pin.crba(model, data, qp)
        M = np.triu(M) + np.triu(M, 1).T
        worst["M"] = max(worst["M"], _rel(robot.M(q), M))
        worst["G"] = max(worst["G"], _rel(robot.G(q), pin.computeGeneralizedGravity(model, data,
                                                                                   qp)))
        nle = pin.nonLinearEffects(model, data, qp, dq)
        worst["nle"] = max(worst["nle"], _rel(robot.C(q, dq) @ dq + robot.G(q), nle))
        worst["C_dq"] = max(worst["C_dq"], _rel(
            robot.C(q, dq) @ dq, pin.computeCoriolisMatrix(model, data, qp, dq) @ dq))
        # the bias the dynamics use, from the coriolis_vector piece, not the matrix
        worst["bias"] = max(worst["bias"], _rel(module.bias(q, dq, p, unit), nle))
        pin.computeRNEADerivatives(model, data, qp, dq, a)
        dtau_dq = (module.d_mass_a_dq(q, a, p) + module.d_coriolis_dq(q, dq, p)
                   + module.d_gravity_dq(q, p))
        # (for an unbounded joint, Pinocchio differentiates along its angle too)
        worst["dtau_dq"] = max(worst["dtau_dq"], _rel(dtau_dq, data.dtau_dq))
        worst["dtau_dv"] = max(worst["dtau_dv"], _rel(module.d_coriolis_ddq(q, dq, p),
                                                      data.dtau_dv))
    assert hasattr(module, "coriolis_vector")
    assert max(worst["M"], worst["G"], worst["nle"], worst["C_dq"], worst["bias"]) < 1e-10, worst
    assert max(worst["dtau_dq"], worst["dtau_dv"]) < 1e-8, worst


def test_physical_properties(arm):
    # M symmetric positive definite; dM/dt - 2 C skew-symmetric for the C
    # given (1/2 the Jacobian of C dq by dq: Christoffel symbols); G = dV/dq.
    robot, _ = arm
    module, p = robot.module, robot.parameters
    rng = np.random.default_rng(7)
    n = robot.n
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, n), rng.uniform(-3, 3, n)
        M = robot.M(q)
        assert np.array_equal(M, M.T)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        # dM/dt = sum_k dM/dq_k dq_k; column j from d(M e_j)/dq dq
        dM = np.column_stack([module.d_mass_a_dq(q, np.eye(n)[j], p) @ dq for j in range(n)])
        N = dM - 2 * robot.C(q, dq)
        assert np.max(np.abs(N + N.T)) < 1e-10 * max(1.0, np.max(np.abs(dM)))
        h = 1e-6
        grad = np.array([(module.potential_energy(q + h * e, p)
                          - module.potential_energy(q - h * e, p)) / (2 * h) for e in np.eye(n)])
        assert np.allclose(grad, robot.G(q), rtol=1e-6, atol=1e-6)


def _planar_urdf(masses, lengths, coms, inertias):
    """A planar arm in URDF: links hang along -z, joint axes along -y (q from the downward
    vertical, as fjctl.models.planar_arm)."""
    parts = ['<robot name="planar">', '<link name="base"/>']
    parent, offset = "base", 0.0
    for i, (m, length, c, inertia) in enumerate(zip(masses, lengths, coms, inertias,
                                                     strict=True)):
        parts += [
            f'<joint name="j{i}" type="revolute"><parent link="{parent}"/>'
            f'<child link="l{i}"/><origin xyz="0 0 {-offset}" rpy="0 0 0"/>'
            '<axis xyz="0 -1 0"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>',
            f'<link name="l{i}"><inertial><origin xyz="0 0 {-c}" rpy="0 0 0"/>'
            f'<mass value="{m}"/><inertia ixx="{inertia}" ixy="0" ixz="0" iyy="{inertia}" '
            f'iyz="0" izz="1e-4"/></inertial></link>',
        ]
        parent, offset = f"l{i}", length
    return "\n".join(parts + ["</robot>"])


def test_planar_urdf_equals_planar_arm():
    masses, lengths, coms, inertias = [2.0, 1.5, 1.0], [0.8, 0.6, 0.4], [0.3, 0.25, 0.2], \
        [0.05, 0.03, 0.02]
    urdf = from_urdf(_planar_urdf(masses, lengths, coms, inertias), stiffness=1e4,
                     motor_inertia=0.1, name="planar_urdf")
    planar = fjctl.models.planar_arm(masses, lengths, coms, inertias)
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, dq = rng.uniform(-np.pi, np.pi, 3), rng.uniform(-3, 3, 3)
        assert _rel(urdf.M(q), planar.M(q)) < 1e-12
        assert _rel(urdf.C(q, dq) @ dq, planar.C(q, dq) @ dq) < 1e-12
        assert _rel(urdf.G(q), planar.G(q)) < 1e-12
        x = np.concatenate([q, dq, q + 0.01, dq])
        u = rng.normal(size=3)
        for state in ("conventional", "new"):
            xs = x if state == "conventional" else urdf.conventional_to_new(x)
            assert _rel(urdf.dynamics(xs, u, state), planar.dynamics(xs, u, state)) < 1e-10
            assert _rel(urdf.jacobian(xs, u, state), planar.jacobian(xs, u, state)) < 1e-10


def test_bad_urdfs():
    good = _planar_urdf([1.0, 1.0], [0.5, 0.5], [0.25, 0.25], [0.01, 0.01])
    with pytest.raises(URDFError, match="no joints named"):
        read_chain(good, joints=["j0", "nope"])
    with pytest.raises(URDFError, match="has no <inertial>"):
        read_chain(good.replace('<link name="l1"><inertial>', '<link name="l1"><x>')
                   .replace("</inertial></link>\n</robot>", "</x></link>\n</robot>"))
    with pytest.raises(URDFError, match="mass -1.0"):
        read_chain(good.replace('<mass value="1.0"/>', '<mass value="-1.0"/>', 1))
    branch = good.replace("</robot>", '<joint name="j2" type="revolute"><parent link="l0"/>'
                          '<child link="l2"/><axis xyz="0 1 0"/>'
                          '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
                          '<link name="l2"><inertial><mass value="1"/><inertia ixx="1" '
                          'ixy="0" ixz="0" iyy="1" iyz="0" izz="1"/></inertial></link></robot>')
    with pytest.raises(URDFError, match="branches off|one chain"):
        read_chain(branch)
    prismatic = good.replace('name="j1" type="revolute"', 'name="j1" type="prismatic"')
    with pytest.raises(URDFError, match="only revolute joints"):
        read_chain(prismatic)
    assert read_chain(prismatic, locked={"j1": 0.1}).n == 1
    with pytest.raises(URDFError, match="no URDF file"):
        read_chain("/no/such/file.urdf")
    with pytest.raises(URDFError, match="not well-formed"):
        read_chain("<robot name='x'><link></robot>")


def test_panda_fingers_must_be_locked():
    with pytest.raises(URDFError, match="mimic|only revolute"):
        read_chain(PANDA_URDF)
    chain = read_chain(PANDA_URDF, locked=ARMS["panda"][1])
    assert chain.n == 7


@pytest.mark.slow
def test_panda_loop_with_designed_gains_tracks():
    # The Panda with illustrative joint springs and motors (K = 5000 N m/rad,
    # J = 0.5 kg m^2 on every joint: a test of the helper and the loop, not
    # identified values), sampled at 1 kHz: the designed gains satisfy the
    # conditions they report, the sampling limit exceeds 1.2 ms, and the
    # sampled SMC+RBF loop tracks a joint-space sinusoid.
    from fjctl.gain_design import design_gains
    from fjctl.reference import sinusoid
    from fjctl.smc import smc_controller

    robot = from_urdf(PANDA_URDF, stiffness=5000.0, motor_inertia=0.5,
                      locked=ARMS["panda"][1])
    design = design_gains(robot, 1e-3, margin=0.2)
    assert design.report.all_hold
    assert min(design.relative_margins.values()) >= 0.2 * (1 - 1e-12)
    assert design.sampling_limit >= 1.2e-3
    reference = sinusoid(np.full(7, 0.1), omega=np.pi, phase=np.linspace(0.0, 1.0, 7))
    loop = fjctl.closed_loop(robot, smc_controller(robot, gains=design.gains, dt=1e-3),
                             plant=robot, reference=reference, dt=1e-3)
    resp = fjctl.simulate(loop, 10.0)
    labels = list(loop.output_labels)
    e = np.asarray(resp.outputs)[[labels.index(f"e[{i}]") for i in range(7)]]
    assert np.sqrt(np.mean(e[:, resp.time > 1.0] ** 2)) < 1e-3


def test_derive_command_for_a_urdf_arm(tmp_path, monkeypatch):
    # fjctl derive --urdf writes the arm's code into the cache; --check says
    # whether the cached code is fresh (exit 1 when it is not).
    import fjctl.cli

    monkeypatch.setenv("FJCTL_CACHE_DIR", str(tmp_path))
    urdf = tmp_path / "planar.urdf"
    urdf.write_text(_planar_urdf([1.0, 1.0], [0.5, 0.5], [0.25, 0.25], [0.01, 0.01]))
    assert fjctl.cli.main(["derive", "--urdf", str(urdf), "--check"]) == 1
    assert fjctl.cli.main(["derive", "--urdf", str(urdf)]) == 0
    assert fjctl.cli.main(["derive", "--urdf", str(urdf), "--check"]) == 0
    from fjctl.urdf import derived_path
    path = derived_path(read_chain(urdf))
    path.write_text(path.read_text().replace("# inputs-sha256: ", "# inputs-sha256: 0"))
    assert fjctl.cli.main(["derive", "--urdf", str(urdf), "--check"]) == 1
    assert fjctl.cli.main(["derive", "--urdf", str(urdf), "--locked", "j0"]) == 2
    assert fjctl.cli.main(["derive", "planar_2", "--urdf", str(urdf)]) == 2


def test_generated_c_builds_with_every_warning(tmp_path, monkeypatch):
    # The C printed from the RNEA programs, every piece and the composition
    # kernels called by the export wrappers (so an unused function fails too):
    # -Wall -Wextra -Wpedantic -Werror.
    from fjctl.ccore.build import build_library
    from fjctl.ccore.models import export_source, model_c_source

    monkeypatch.setenv("FJCTL_CACHE_DIR", str(tmp_path))
    robot = from_urdf(_planar_urdf([2.0, 1.5, 1.0], [0.8, 0.6, 0.4], [0.3, 0.25, 0.2],
                                   [0.05, 0.03, 0.02]), stiffness=1e4, motor_inertia=0.1,
                      name="planar_warnings")
    model = model_c_source(robot)
    wrappers, cdef = export_source(model)
    library = build_library(model.source + wrappers, cdef, name="urdf-warnings",
                            extra_flags=("-Wall", "-Wextra", "-Wpedantic", "-Werror"))
    assert hasattr(library.lib, f"export_{model.prefix}mass_matrix")


SANITIZED_URDF = """
import numpy as np
import fjctl
from fjctl.reference import sinusoid
from fjctl.urdf import from_urdf
from test_urdf import _planar_urdf

robot = from_urdf(_planar_urdf([2.0, 1.5, 1.0], [0.8, 0.6, 0.4], [0.3, 0.25, 0.2],
                               [0.05, 0.03, 0.02]), stiffness=1e4, motor_inertia=0.1,
                  name="planar_sanitized")
reference = sinusoid([0.3, 0.4, 0.5], frequency_hz=0.5, phase=0.0)
for dt in (0.0, 1e-4):
    loop = fjctl.closed_loop(robot, plant=robot.perturbed(1.2, 1.2, 1.2), reference=reference,
                             estimator=fjctl.ekf(robot, "new", "exact", dt=dt), dt=dt)
    resp = fjctl.simulate(loop, 0.005)
    assert resp.solver.get("backend") == "c", resp.solver
    if dt:
        plain = fjctl.simulate(loop, 0.005, fused=False)
        size = np.maximum(np.max(np.abs(plain.states), axis=1, keepdims=True), 1e-6)
        assert float(np.max(np.abs(resp.states - plain.states) / size)) <= 1e-9
print("ALL CLEAN")
"""


@pytest.mark.slow
def test_generated_c_runs_clean_under_sanitizers(tmp_path):
    # A URDF arm's loops (continuous and sampled, with the EKF's exact
    # Jacobian) compiled with AddressSanitizer and UBSan, in a fresh process.
    import os
    import subprocess
    import sys

    from test_c_sanitizers import _preload

    env = dict(os.environ)
    env.update(CC="gcc", FJCTL_CACHE_DIR=str(tmp_path / "cache"), LD_PRELOAD=_preload(),
               FJCTL_CFLAGS="-fsanitize=address,undefined -fno-sanitize-recover=all "
                            "-fno-omit-frame-pointer -g",
               ASAN_OPTIONS="detect_leaks=0:abort_on_error=1",
               UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1",
               PYTHONPATH=os.pathsep.join([str(Path(__file__).parent),
                                           env.get("PYTHONPATH", "")]), MPLBACKEND="Agg")
    result = subprocess.run([sys.executable, "-c", SANITIZED_URDF], env=env,
                            capture_output=True, text=True, timeout=1800, cwd=tmp_path)
    report = result.stdout[-3000:] + result.stderr[:6000]
    assert result.returncode == 0, report
    assert "ALL CLEAN" in result.stdout and "runtime error" not in result.stderr, report
