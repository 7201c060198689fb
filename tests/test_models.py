"""The model builders: the paper's arm, planar arms, custom robots, validation, caching."""

from __future__ import annotations

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose, assert_array_equal

import fjctl.symbolic
from fjctl import models
from fjctl.symbolic import planar_arm_symbolic

RTOL = 1e-12


# -- the paper's arm (Section 7) -------------------------------------------------------------


def printed_M(q):
    c2 = np.cos(q[1])
    return np.array([[9.77 + 2.02 * c2, 1.26 + 1.01 * c2], [1.26 + 1.01 * c2, 1.12]])


def printed_C(q, dq):
    s2 = np.sin(q[1])
    return np.array([[-1.01 * dq[1] * s2, -1.01 * (dq[1] + dq[0]) * s2], [1.01 * dq[0] * s2, 0.0]])


def printed_G(q):
    return np.array(
        [79.38 * np.sin(q[0]) + 11.074 * np.sin(q[0] + q[1]), 11.074 * np.sin(q[1] + q[0])]
    )


def test_paper_two_link_is_the_printed_model():
    """M, C, G, K, J of Section 7, typed here independently with numpy."""
    robot = models.paper_two_link()
    assert robot.n == 2
    assert_array_equal(robot.K, [1.0e4, 1.0e4])
    assert_array_equal(robot.J, [0.1, 0.1])
    assert_allclose(robot.M([0.0, 0.0]), [[11.79, 2.27], [2.27, 1.12]], rtol=RTOL)
    rng = np.random.default_rng(7)
    for _ in range(50):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5.0, 5.0, 2)
        assert_allclose(robot.M(q), printed_M(q), rtol=RTOL, atol=RTOL)
        assert_allclose(robot.C(q, dq), printed_C(q, dq), rtol=RTOL, atol=RTOL)
        assert_allclose(robot.G(q), printed_G(q), rtol=RTOL, atol=RTOL)
        # V = 79.38 (1 - cos q1) + 11.074 (1 - cos(q1 + q2)), zero when hanging
        V = 79.38 * (1 - np.cos(q[0])) + 11.074 * (1 - np.cos(q[0] + q[1]))
        assert_allclose(robot.potential_energy(q), V, rtol=RTOL, atol=1e-12)


def test_perturbed_scales_M_C_G_exactly():
    nominal = models.paper_two_link()
    plant = nominal.perturbed(1.2, 1.2, 1.2)
    assert_array_equal(plant.scale, [1.2, 1.2, 1.2])
    assert_array_equal(nominal.scale, [1.0, 1.0, 1.0])  # the nominal robot is untouched
    rng = np.random.default_rng(8)
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-5.0, 5.0, 2)
        assert_array_equal(plant.M(q), 1.2 * nominal.M(q))
        assert_array_equal(plant.C(q, dq), 1.2 * nominal.C(q, dq))
        assert_array_equal(plant.G(q), 1.2 * nominal.G(q))
        assert_allclose(plant.potential_energy(q), 1.2 * nominal.potential_energy(q), rtol=1e-15)
        # 1.2 (M ddq + C dq + G) + Z = 0: the heavier arm sees the spring torque / 1.2
        theta = q - rng.uniform(-1e-2, 1e-2, 2)
        x = np.concatenate([q, dq, theta, dq])
        ddq = plant.dynamics(x, np.zeros(2))[2:4]
        expected = -np.linalg.solve(
            printed_M(q), printed_C(q, dq) @ dq + printed_G(q) + 1e4 * (q - theta) / 1.2
        )
        assert_allclose(ddq, expected, rtol=1e-10, atol=1e-9)
        # motors and springs are not scaled
        assert_array_equal(plant.dynamics(x, np.ones(2))[6:], nominal.dynamics(x, np.ones(2))[6:])
    twice = plant.perturbed(1.2, 1.0, 0.5)
    assert_allclose(twice.scale, [1.44, 1.2, 0.6], rtol=1e-15)


# -- planar arms ----------------------------------------------------------------------------


def textbook_two_link(params, q, dq):
    """Spong's 2-link M, C, G; q0 from the downward vertical, angles relative."""
    m0, m1, l0, _l1, lc0, lc1, I0, I1, g = params
    c1, s1 = np.cos(q[1]), np.sin(q[1])
    h = m1 * l0 * lc1
    d11 = m1 * lc1**2 + I1
    M = np.array(
        [
            [m0 * lc0**2 + m1 * (l0**2 + lc1**2 + 2 * l0 * lc1 * c1) + I0 + I1, d11 + h * c1],
            [d11 + h * c1, d11],
        ]
    )
    C = np.array([[-h * s1 * dq[1], -h * s1 * (dq[0] + dq[1])], [h * s1 * dq[0], 0.0]])
    G = np.array(
        [
            (m0 * lc0 + m1 * l0) * g * np.sin(q[0]) + m1 * lc1 * g * np.sin(q[0] + q[1]),
            m1 * lc1 * g * np.sin(q[0] + q[1]),
        ]
    )
    return M, C, G


def test_planar_two_link_matches_textbook_formulas():
    """Also pins the order in which planar_arm packs (m, l, lc, I, g)."""
    rng = np.random.default_rng(21)
    for _ in range(10):
        m, length = rng.uniform(0.5, 5.0, 2), rng.uniform(0.2, 1.0, 2)
        lc, inertia = rng.uniform(0.1, 0.9, 2) * length, rng.uniform(0.01, 0.3, 2)
        g = rng.uniform(1.0, 10.0)
        robot = models.planar_arm(m, length, lc, inertia, gravity=g)
        params = (*m, *length, *lc, *inertia, g)
        for _ in range(5):
            q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3.0, 3.0, 2)
            M, C, G = textbook_two_link(params, q, dq)
            assert_allclose(robot.M(q), M, rtol=RTOL, atol=RTOL)
            assert_allclose(robot.C(q, dq), C, rtol=RTOL, atol=RTOL)
            assert_allclose(robot.G(q), G, rtol=RTOL, atol=RTOL)


def test_planar_defaults_are_slender_rods():
    masses, lengths = np.array([2.0, 1.0]), np.array([0.6, 0.4])
    robot = models.planar_arm(masses, lengths)
    assert_allclose(
        robot.parameters,
        [*masses, *lengths, *(lengths / 2), *(masses * lengths**2 / 12), 9.80665],
        rtol=1e-15,
    )
    assert_array_equal(robot.K, [1.0e4, 1.0e4])
    assert_array_equal(robot.J, [0.1, 0.1])
    # zero gravity is allowed (a horizontal arm)
    flat = models.planar_arm(masses, lengths, gravity=0.0)
    assert_array_equal(flat.G([0.3, -1.2]), [0.0, 0.0])


def straight_chain_inertia(m, length, lc, inertia):
    """M[0, 0] of a planar chain at q = 0: sum of I_k + m_k d_k^2, with d_k the
    distance of link k's centre of mass from joint 0 (parallel-axis theorem)."""
    d = np.concatenate([[0.0], np.cumsum(length)[:-1]]) + lc
    return float(np.sum(inertia + m * d**2)), d


def test_three_link_arm_is_the_documented_aluminium_arm():
    robot = models.three_link_arm()
    rho, length, a = 2700.0, np.array([0.45, 0.35, 0.25]), np.array([0.05, 0.04, 0.03])
    m = rho * a**2 * length
    assert_allclose(m, [3.0375, 1.512, 0.6075], rtol=1e-12)  # "3.04, 1.51, 0.61 kg"
    inertia = m * (length**2 + a**2) / 12
    assert_allclose(robot.parameters, [*m, *length, *(length / 2), *inertia, 9.80665], rtol=1e-12)
    assert_array_equal(robot.K, [1.0e4] * 3)
    assert_allclose(robot.J, [0.075, 0.05, 0.025], rtol=1e-12)
    M00, d = straight_chain_inertia(m, length, length / 2, inertia)
    M = robot.M(np.zeros(3))
    assert_allclose(M[0, 0], M00, rtol=RTOL)
    assert_allclose(M[2, 2], inertia[2] + m[2] * (length[2] / 2) ** 2, rtol=RTOL)
    # horizontal arm: each link's weight acts at its centre-of-mass distance
    assert_allclose(robot.G([np.pi / 2, 0.0, 0.0])[0], 9.80665 * np.sum(m * d), rtol=RTOL)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"masses": [1.0, -1.0]}, "masses must be positive"),
        ({"masses": [1.0, 0.0]}, "masses must be positive"),
        ({"masses": [1.0, np.nan]}, "masses must be positive and finite"),
        ({"masses": [1.0, np.inf]}, "masses must be positive and finite"),
        ({"masses": []}, "masses must be a 1-D array of length n >= 1"),
        ({"masses": [[1.0, 2.0], [3.0, 4.0]]}, "masses must be a 1-D array"),
        ({"lengths": [0.5, 0.0]}, "lengths must be positive"),
        ({"lengths": [0.5, np.inf]}, "lengths must be positive and finite"),
        ({"lengths": [0.5, 0.4, 0.3]}, "lengths must be a scalar or have length 2"),
        ({"com_distances": [0.3, 0.5]}, "com_distances must lie on the links"),
        ({"com_distances": [-0.1, 0.2]}, "com_distances must lie on the links"),
        ({"com_distances": [0.2]}, "com_distances must be finite with length 2"),
        ({"com_distances": [0.2, np.nan]}, "com_distances must be finite"),
        ({"inertias": [0.1, 0.0]}, "inertias must be positive"),
        ({"inertias": [0.1, -0.2]}, "inertias must be positive"),
        ({"inertias": [0.1, np.nan]}, "inertias must be positive and finite"),
        ({"inertias": [0.1, 0.1, 0.1]}, "inertias must be a scalar or have length 2"),
        ({"gravity": -9.81}, "gravity must be non-negative"),
        ({"gravity": np.nan}, "gravity must be non-negative and finite"),
        ({"gravity": np.inf}, "gravity must be non-negative and finite"),
        # the robot's stiffness and motor inertia are K and J of (2)-(3)
        ({"stiffness": [1.0e4, 0.0]}, "stiffness must be positive"),
        ({"stiffness": np.nan}, "stiffness must be positive and finite"),
        ({"stiffness": [1.0e4] * 3}, "stiffness must be a scalar or have length 2"),
        ({"motor_inertia": -0.1}, "motor_inertia must be positive"),
        ({"motor_inertia": [0.1, np.inf]}, "motor_inertia must be positive and finite"),
    ],
)
def test_planar_arm_validation(kwargs, match):
    args = {"masses": [2.0, 1.0], "lengths": [0.5, 0.4], **kwargs}
    with pytest.raises(ValueError, match=match):
        models.planar_arm(**args)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"K": 0.0}, "K must be positive"),
        ({"K": [1.0e4]}, "K must be a scalar or have length 2"),
        ({"J": [0.1, -0.1]}, "J must be positive"),
        ({"J": np.nan}, "J must be positive and finite"),
    ],
)
def test_paper_two_link_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        models.paper_two_link(**kwargs)


def test_planar_arm_with_one_link_is_a_pendulum(cache_dir):
    """n = 1 is derived at run time: M = m lc^2 + I, G = m g lc sin q."""
    m, length, lc, inertia, g = 1.7, 0.8, 0.35, 0.05, 9.81
    robot = models.planar_arm([m], [length], [lc], [inertia], gravity=g)
    assert robot.n == 1
    assert len(list(cache_dir.glob("planar_1_*.py"))) == 1
    # M and C are n x n matrices also when n = 1 (G is a length-n vector)
    assert robot.M([0.3]).shape == (1, 1)
    assert robot.C([0.3], [1.0]).shape == (1, 1)
    assert robot.G([0.3]).shape == (1,)
    rng = np.random.default_rng(1)
    for q in rng.uniform(-np.pi, np.pi, 10):
        assert_allclose(robot.M([q]), [[m * lc**2 + inertia]], rtol=RTOL)
        assert_array_equal(robot.C([q], [2.0]), [[0.0]])
        assert_allclose(robot.G([q]), [m * g * lc * np.sin(q)], rtol=RTOL, atol=1e-14)
        x = np.array([q, 0.5, q - 1e-3, 0.4])
        ddq = -(m * g * lc * np.sin(q) + 1.0e4 * 1e-3) / (m * lc**2 + inertia)
        assert_allclose(robot.dynamics(x, [0.0])[1], ddq, rtol=1e-12)


def test_planar_arm_with_four_links_is_derived_and_cached(cache_dir, monkeypatch):
    rng = np.random.default_rng(4)
    m, length = rng.uniform(0.5, 3.0, 4), rng.uniform(0.2, 0.6, 4)
    lc, inertia = rng.uniform(0.2, 0.8, 4) * length, rng.uniform(0.01, 0.1, 4)
    robot = models.planar_arm(m, length, lc, inertia, gravity=9.81)
    (path,) = cache_dir.glob("planar_4_*.py")
    mtime = path.stat().st_mtime_ns

    arm = planar_arm_symbolic(4)
    p = [*m, *length, *lc, *inertia, 9.81]
    args = [list(arm.q), list(arm.dq), list(arm.parameters)]
    M = sp.lambdify(args, arm.M, modules="numpy")
    C = sp.lambdify(args, arm.C, modules="numpy")
    G = sp.lambdify(args, arm.G, modules="numpy")
    for _ in range(10):
        q, dq = rng.uniform(-np.pi, np.pi, 4), rng.uniform(-2.0, 2.0, 4)
        assert_allclose(robot.M(q), np.array(M(q, dq, p), dtype=float), rtol=RTOL)
        C_ref = np.array(C(q, dq, p), dtype=float)
        assert_allclose(robot.C(q, dq), C_ref, rtol=RTOL, atol=RTOL * np.abs(C_ref).max())
        G_ref = np.array(G(q, dq, p), dtype=float).ravel()
        assert_allclose(robot.G(q), G_ref, rtol=RTOL, atol=RTOL * np.abs(G_ref).max())
    M00, _ = straight_chain_inertia(m, length, lc, inertia)
    assert_allclose(robot.M(np.zeros(4))[0, 0], M00, rtol=RTOL)

    # A second robot of the same shape (other parameters) reuses the cached code.
    monkeypatch.setattr(fjctl.symbolic, "write_module", _forbidden_write)
    again = models.planar_arm(m[::-1], length[::-1])
    assert again.module is robot.module
    assert path.stat().st_mtime_ns == mtime
    # the cache holds the module and its C twin, nothing else (but Python's
    # bytecode cache of the module, where bytecode is written)
    assert sorted(f.name for f in cache_dir.iterdir() if f.name != "__pycache__") == [
        path.with_suffix(".c").name, path.name]


def _forbidden_write(*args, **kwargs):
    raise AssertionError("cached model was regenerated")


# -- custom robots ---------------------------------------------------------------------------


def pendulum_robot(name="pendulum", **values):
    m, length, g, q, dq = sp.symbols("m l g q dq", real=True)
    params = {m: 2.0, length: 0.5, g: 9.81}
    params.update({sym: values[str(sym)] for sym in params if str(sym) in values})
    return models.custom_robot(
        [[m * length**2]],
        [m * g * length * sp.sin(q)],
        [q],
        [dq],
        K=500.0,
        J=0.02,
        parameters=params,
        name=name,
    )


def test_custom_robot_pendulum_has_the_analytic_dynamics(cache_dir):
    robot = pendulum_robot("pendulum_dynamics")
    m, length, g, K, J = 2.0, 0.5, 9.81, 500.0, 0.02
    rng = np.random.default_rng(10)
    for _ in range(20):
        q, dq, th, dth, u = rng.uniform(-3.0, 3.0, 5)
        x = np.array([q, dq, th, dth])
        expected = [
            dq,
            -(g / length) * np.sin(q) - K * (q - th) / (m * length**2),
            dth,
            (u + K * (q - th)) / J,
        ]
        assert_allclose(robot.dynamics(x, [u]), expected, rtol=RTOL, atol=1e-12)
        d_ddq_dq = -(g / length) * np.cos(q) - K / (m * length**2)
        F = [
            [0, 1, 0, 0],
            [d_ddq_dq, 0, K / (m * length**2), 0],
            [0, 0, 0, 1],
            [K / J, 0, -K / J, 0],
        ]
        assert_allclose(robot.jacobian(x, [u]), F, rtol=RTOL, atol=1e-12)
        energy = (m * length**2 * dq**2 + J * dth**2 + K * (q - th) ** 2) / 2
        energy += m * g * length * (1 - np.cos(q))
        assert_allclose(robot.total_energy(x), energy, rtol=RTOL)


def test_custom_robot_is_cached(cache_dir, monkeypatch):
    # n = 1 here: only construction and caching are exercised (see the
    # n = 1 dynamics tests above for the shape of the generated pieces)
    first = pendulum_robot("pendulum_cached")
    (path,) = cache_dir.glob("pendulum_cached_*.py")
    mtime = path.stat().st_mtime_ns
    # Same symbolic model (other parameter values): no code generation.
    with monkeypatch.context() as mp:
        mp.setattr(fjctl.symbolic, "write_module", _forbidden_write)
        second = pendulum_robot("pendulum_cached", m=3.0)
    assert second.module is first.module
    assert_array_equal(second.parameters, [3.0, 0.5, 9.81])
    assert path.stat().st_mtime_ns == mtime
    # the module and its C twin, nothing else (but Python's bytecode cache)
    assert sorted(p.name for p in cache_dir.iterdir() if p.name != "__pycache__") == [
        path.with_suffix(".c").name, path.name]
    # A changed model is a new file, keyed by its inputs hash.
    m, length, g, q, dq = sp.symbols("m l g q dq", real=True)
    models.custom_robot(
        [[m * length**2 + 1]],
        [m * g * length * sp.sin(q)],
        [q],
        [dq],
        K=500.0,
        J=0.02,
        parameters={m: 2.0, length: 0.5, g: 9.81},
        name="pendulum_cached",
    )
    assert len(list(cache_dir.glob("pendulum_cached_*.py"))) == 2


def test_custom_robot_without_potential(cache_dir):
    q, dq = sp.symbols("q0:2", real=True), sp.symbols("dq0:2", real=True)
    robot = models.custom_robot(sp.eye(2), [q[1], -q[0]], q, dq, K=100.0, J=0.1, name="curl")
    with pytest.raises(NotImplementedError, match="G is not a gradient"):
        robot.potential_energy([0.0, 0.0])
    with pytest.raises(NotImplementedError, match="G is not a gradient"):
        robot.total_energy(np.zeros(8))
    assert_allclose(robot.G([0.3, 0.7]), [0.7, -0.3], rtol=RTOL)


def test_custom_robot_from_the_printed_matrices_reproduces_the_paper_model(cache_dir):
    """User M, G with symbolic coefficients and C left to the Christoffel symbols:
    the paper's printed C is exactly the Christoffel C of its printed M, so
    this custom robot has the dynamics and Jacobians of paper_two_link()."""
    q, dq = sp.symbols("q1 q2", real=True), sp.symbols("dq1 dq2", real=True)
    a, b, c, d, e, g1, g2 = sp.symbols("a b c d e g1 g2", positive=True)
    M = [[a + b * sp.cos(q[1]), c + d * sp.cos(q[1])], [c + d * sp.cos(q[1]), e]]
    G = [g1 * sp.sin(q[0]) + g2 * sp.sin(q[0] + q[1]), g2 * sp.sin(q[0] + q[1])]
    values = {a: 9.77, b: 2.02, c: 1.26, d: 1.01, e: 1.12, g1: 79.38, g2: 11.074}
    robot = models.custom_robot(
        M, G, q, dq, K=1.0e4, J=0.1, parameters=values, name="printed_paper"
    )
    paper = models.paper_two_link()
    rng = np.random.default_rng(22)
    for _ in range(20):
        x = np.concatenate([rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3.0, 3.0, 2)])
        x = np.concatenate([x, x[:2] - rng.uniform(-1e-2, 1e-2, 2), x[2:]])
        u = rng.uniform(-20.0, 20.0, 2)
        assert_allclose(robot.C(x[:2], x[2:4]), paper.C(x[:2], x[2:4]), rtol=RTOL, atol=1e-12)
        assert_allclose(robot.dynamics(x, u), paper.dynamics(x, u), rtol=1e-10, atol=1e-9)
        for state in ("conventional", "new"):
            xs = x if state == "conventional" else paper.conventional_to_new(x)
            F, F_ref = robot.jacobian(xs, u, state), paper.jacobian(xs, u, state)
            assert_allclose(F, F_ref, rtol=1e-10, atol=1e-10 * np.abs(F_ref).max())
        assert_allclose(robot.total_energy(x), paper.total_energy(x), rtol=1e-12)


@pytest.mark.parametrize("bad", ["p", "np", "q0", "lambda", "m.1"])
def test_custom_robot_parameter_names_cannot_corrupt_generated_code(bad, cache_dir):
    """A parameter symbol is a user's choice of name.  Whatever it is, the robot
    must either be rejected with a ValueError naming it, or compute the right
    numbers.  ("p", "np" shadow names of the generated code; "q0" is the
    generated code's name for the first coordinate, so it would be silently
    overwritten; "lambda" and "m.1" are not Python identifiers.)"""
    x, dx = sp.symbols("x0:2", real=True), sp.symbols("dx0:2", real=True)
    a, k = sp.Symbol(bad, positive=True), sp.Symbol("k", positive=True)
    try:
        robot = models.custom_robot(
            [[a + 1, 0], [0, k]],
            [a * sp.sin(x[0]), 0],
            x,
            dx,
            K=1.0e3,
            J=0.1,
            parameters={a: 2.0, k: 3.0},
            name=f"names_{abs(hash(bad))}",
        )
    except ValueError as err:
        assert bad in str(err)
        return
    q = np.array([0.7, 0.1])
    assert_allclose(robot.M(q), [[3.0, 0.0], [0.0, 3.0]], rtol=RTOL)
    assert_allclose(robot.G(q), [2.0 * np.sin(0.7), 0.0], rtol=RTOL)
