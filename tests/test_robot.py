"""The numeric robot: M, C, G properties, dynamics (39)/(46), Jacobians (40)/(47),
the slow manifold (11), energy conservation and the two state choices."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import solve_ivp

from fjctl import models
from fjctl.symbolic import BUILTIN_ARMS, flexible_joint_model

# Robots under test.  K and J differ between joints wherever the model allows,
# so that a kernel which mixes up k[r] and k[c] (or j) cannot pass.
ROBOTS = {
    "paper_two_link": lambda: models.paper_two_link(K=[1.0e4, 0.8e4], J=[0.1, 0.13]),
    "planar_2": lambda: models.planar_arm(
        [2.0, 1.2],
        [0.6, 0.45],
        [0.3, 0.2],
        [0.06, 0.02],
        stiffness=[1.0e4, 7.0e3],
        motor_inertia=[0.08, 0.05],
    ),
    "planar_3": lambda: models.planar_arm([3.0, 2.0, 1.0], [0.5, 0.4, 0.3]),
    "three_link_arm": lambda: models.three_link_arm().with_joints(K=[1.0e4, 9.0e3, 8.0e3]),
}
JACOBIAN_MODELS = ["paper_two_link", "planar_2", "planar_3", "three_link_arm"]
N_STATES = 25


def make_robot(name):
    return ROBOTS[name]()


def random_state(robot, rng):
    """A conventional state (38) with a realistic joint deflection.

    |q - theta| <= 1e-2 rad, i.e. elastic torques Z up to ~100 N m at K = 1e4.
    """
    n = robot.n
    q = rng.uniform(-np.pi, np.pi, n)
    dq = rng.uniform(-2.0, 2.0, n)
    theta = q - rng.uniform(-1e-2, 1e-2, n)
    dtheta = dq - rng.uniform(-0.1, 0.1, n)
    return np.concatenate([q, dq, theta, dtheta]), rng.uniform(-20.0, 20.0, n)


def conventional_to_new_matrix(robot):
    """T with x_new = T x_conventional: Z = K (q - theta), dZ = K (dq - dtheta) (3)."""
    n = robot.n
    K = np.diag(robot.K)
    T = np.eye(4 * n)  # theta and dtheta are kept as they are
    T[:n, :n], T[:n, 2 * n : 3 * n] = K, -K
    T[n : 2 * n, n : 2 * n], T[n : 2 * n, 3 * n :] = K, -K
    return T


def central_difference_jacobian(f, x, steps):
    """Column i: (f(x + h_i e_i) - f(x - h_i e_i)) / (2 h_i)."""
    cols = []
    for i, h in enumerate(steps):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((f(x + e) - f(x - e)) / (2 * h))
    return np.column_stack(cols)


def column_relative_error(approx, exact):
    """max over columns of ||approx_c - exact_c|| / ||exact_c|| (no column is zero:
    each has an identity or J^-1 entry)."""
    norms = np.linalg.norm(exact, axis=0)
    assert np.all(norms > 0)
    return float(np.max(np.linalg.norm(approx - exact, axis=0) / norms))


# -- M, C, G -----------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper_two_link", "planar_2", "planar_3", "three_link_arm"])
def test_mass_matrix_is_symmetric_positive_definite(name):
    robot = make_robot(name)
    rng = np.random.default_rng(3)
    for _ in range(50):
        M = robot.M(rng.uniform(-np.pi, np.pi, robot.n))
        assert_array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("name", ["paper_two_link", "planar_2", "planar_3", "three_link_arm"])
def test_dM_dt_minus_2C_is_skew_symmetric_numerically(name):
    """dM/dt by central differences of M along dq.

    Step 1e-6: truncation ~1e-12 and round-off ~eps ||M|| / h ~ 1e-10 ||M||,
    so the bound is 1e-7 of the natural scale ||M|| ||dq|| of dM/dt and C dq.
    """
    robot = make_robot(name)
    rng = np.random.default_rng(4)
    h = 1e-6
    for _ in range(N_STATES):
        q, dq = rng.uniform(-np.pi, np.pi, robot.n), rng.uniform(-2.0, 2.0, robot.n)
        dM_dt = (robot.M(q + h * dq) - robot.M(q - h * dq)) / (2 * h)
        N = dM_dt - 2 * robot.C(q, dq)
        scale = np.linalg.norm(robot.M(q)) * max(1.0, np.linalg.norm(dq))
        assert np.linalg.norm(N + N.T) <= 1e-7 * scale
        assert np.linalg.norm(N) > 1e-3 * np.linalg.norm(dM_dt)  # not vacuous


def test_potential_is_the_antiderivative_of_gravity():
    rng = np.random.default_rng(5)
    for name in ("paper_two_link", "planar_3"):
        robot = make_robot(name)
        for _ in range(10):
            q = rng.uniform(-np.pi, np.pi, robot.n)
            grad = central_difference_jacobian(
                lambda z, r=robot: np.atleast_1d(r.potential_energy(z)), q, [1e-6] * robot.n
            ).ravel()
            assert_allclose(grad, robot.G(q), rtol=1e-7, atol=1e-7)


# -- dynamics and Jacobians ----------------------------------------------------------------


@pytest.mark.parametrize("name", JACOBIAN_MODELS)
def test_dynamics_in_the_two_state_choices_agree(name):
    """(46) is (39) in the new coordinates: f_new(T x) = T f_conv(x), pointwise."""
    robot = make_robot(name)
    T = conventional_to_new_matrix(robot)
    rng = np.random.default_rng(6)
    for _ in range(N_STATES):
        x, u = random_state(robot, rng)
        # K q - K theta vs K (q - theta): equal up to round-off of K q (~1e-12)
        assert_allclose(robot.conventional_to_new(x), T @ x, rtol=1e-12, atol=1e-10)
        assert_allclose(robot.new_to_conventional(T @ x), x, rtol=1e-12, atol=1e-14)
        f_conv = robot.dynamics(x, u)
        # link acceleration: M ddq + C dq + G + K (q - theta) = 0, (1)
        n = robot.n
        q, dq, th = x[:n], x[n : 2 * n], x[2 * n : 3 * n]
        residual = robot.M(q) @ f_conv[n : 2 * n] + robot.C(q, dq) @ dq + robot.G(q)
        residual += robot.K * (q - th)
        assert np.linalg.norm(residual) <= 1e-10 * np.linalg.norm(robot.K * (q - th))
        # motor: J ddtheta - Z = u, (2)
        assert_allclose(robot.J * f_conv[3 * n :] - robot.K * (q - th), u, rtol=1e-12, atol=1e-9)
        f_new = robot.dynamics(T @ x, u, "new")
        assert_allclose(f_new, T @ f_conv, rtol=1e-9, atol=1e-9 * np.abs(T @ f_conv).max())


@pytest.mark.parametrize("name", JACOBIAN_MODELS)
@pytest.mark.parametrize("state", ["conventional", "new"])
def test_exact_jacobian_matches_central_differences(name, state):
    """Exact Jacobians vs central differences of robot.dynamics.

    Steps are h = 1e-4 in q, dq, theta, dtheta; in the new state a change of Z
    by delta moves q by delta / K, so Z and dZ get steps 1e-4 K (the same
    physical perturbation).  The error of a central difference is truncation
    ~h^2 (~1e-8 relative here) plus round-off ~eps |f| / h; |f| reaches ~1e6
    (the ddZ rows) while some columns have norm ~1, which is why h is not
    smaller (at h = 1e-6 round-off alone reaches ~2e-5).  Measured worst
    column errors are ~2e-7; the bound is 1e-6 per column, relative to the
    column's norm.  A wrong term (e.g. (47)'s omissions) is O(0.1-1).
    """
    robot = make_robot(name)
    n = robot.n
    T = conventional_to_new_matrix(robot)
    ones = np.ones(n)
    if state == "conventional":
        steps = 1e-4 * np.ones(4 * n)
    else:
        steps = 1e-4 * np.concatenate([robot.K, robot.K, ones, ones])
    rng = np.random.default_rng(7)
    worst = 0.0
    for _ in range(N_STATES):
        x, u = random_state(robot, rng)
        if state == "new":
            x = T @ x
        exact = robot.jacobian(x, u, state, "exact")
        approx = central_difference_jacobian(lambda z, u=u: robot.dynamics(z, u, state), x, steps)
        worst = max(worst, column_relative_error(approx, exact))
    assert worst <= 1e-6, worst


@pytest.mark.parametrize("name", JACOBIAN_MODELS)
def test_new_exact_jacobian_is_the_similarity_transform_of_the_conventional(name):
    """x_new = T x_conv is linear, so F_new(T x) = T F_conv(x) T^-1."""
    robot = make_robot(name)
    T = conventional_to_new_matrix(robot)
    T_inv = np.linalg.inv(T)
    rng = np.random.default_rng(8)
    for _ in range(N_STATES):
        x, u = random_state(robot, rng)
        F_new = robot.jacobian(T @ x, u, "new", "exact")
        transformed = T @ robot.jacobian(x, u, "conventional", "exact") @ T_inv
        assert np.linalg.norm(transformed - F_new) <= 1e-10 * np.linalg.norm(F_new)
        # (40) as the paper means it is the exact derivative (see robot.jacobian)
        assert_array_equal(
            robot.jacobian(x, u, "conventional", "paper"),
            robot.jacobian(x, u, "conventional", "exact"),
        )


@functools.cache
def symbolic_jacobians():
    """Fully symbolic (40), exact new-state and (47) Jacobians of the paper model."""
    model = flexible_joint_model(BUILTIN_ARMS["paper_two_link"](), "diagonal")
    conv = [list(model.x_conventional()), list(model.u), list(model.k), list(model.j)]
    new = [list(model.x_new()), list(model.u), list(model.k), list(model.j)]
    return {
        "conventional": sp.lambdify(conv, model.jacobian_conventional(), modules="numpy"),
        "new-exact": sp.lambdify(new, model.jacobian_new_exact(), modules="numpy"),
        "new-paper": sp.lambdify(new, model.jacobian_new_paper(), modules="numpy"),
    }


@pytest.mark.parametrize(
    ("state", "form"), [("conventional", "exact"), ("new", "exact"), ("new", "paper")]
)
def test_jacobians_match_fully_symbolic_derivation(state, form):
    """Generated pieces + implicit differentiation vs differentiating (39)/(46)
    symbolically (with M^-1 expanded), paper model, to 1e-9 relative."""
    robot = make_robot("paper_two_link")
    reference = symbolic_jacobians()["conventional" if state == "conventional" else f"new-{form}"]
    T = conventional_to_new_matrix(robot)
    rng = np.random.default_rng(9)
    for _ in range(N_STATES):
        x, u = random_state(robot, rng)
        if state == "new":
            x = T @ x
        got = robot.jacobian(x, u, state, form)
        expected = np.array(reference(x, u, robot.K, robot.J), dtype=float)
        assert_allclose(got, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())


def desired_trajectory(t):
    """q_d of (74) and its first two derivatives."""
    w, phase = 5 * np.pi, np.array([np.pi / 6, np.pi / 7])
    return np.sin(w * t + phase) / w, np.cos(w * t + phase), -w * np.sin(w * t + phase)


def state_on_trajectory(robot, t):
    """New state (45) of the flexible robot following (74) exactly.

    Z is the elastic torque that (1) requires, Z = -(M ddq_d + C dq_d + G);
    theta = q_d - Z/K, and dZ by a central difference in time.
    """

    def elastic(s):
        q, dq, ddq = desired_trajectory(s)
        return -(robot.M(q) @ ddq + robot.C(q, dq) @ dq + robot.G(q))

    q, dq, _ = desired_trajectory(t)
    Z = elastic(t)
    dZ = (elastic(t + 1e-6) - elastic(t - 1e-6)) / 2e-6
    return np.concatenate([Z, dZ, q - Z / robot.K, dq - dZ / robot.K])


def test_paper_jacobian_47_and_its_distance_from_the_exact_one(record_property):
    """(47) as printed, and how far it is from the exact new-state Jacobian.

    (47) holds M^-1, C and G constant although q = theta + Z/K and
    dq = dtheta + dZ/K; it therefore drops K d(ddq)/dq (the theta-column
    block, dominated by K M^-1 dG/dq) and the (smaller) Z and dZ corrections.
    Measured at 25 seeded states on the paper's trajectory (74) with K = 1e4,
    J = 0.1, the relative Frobenius distance ||F47 - F_exact|| / ||F_exact||
    is reported (print / junit property), not bounded: it is a property of the
    paper's approximation, not a defect of the code.
    """
    robot = models.paper_two_link()
    reference = symbolic_jacobians()["new-paper"]
    rng = np.random.default_rng(74)
    distances = []
    for t in np.sort(rng.uniform(0.0, 2.0, N_STATES)):
        x = state_on_trajectory(robot, t)
        u = rng.uniform(-20.0, 20.0, 2)
        F47 = robot.jacobian(x, u, "new", "paper")
        F_exact = robot.jacobian(x, u, "new", "exact")
        # (47) does not depend on u (f is affine in u), nor does the exact one
        assert_array_equal(F47, robot.jacobian(x, np.zeros(2), "new", "paper"))
        # (47) typed from the paper: [[0, I, 0, 0], [-K (M^-1 + J^-1), 0, 0, 0],
        #                             [0, 0, 0, I], [J^-1, 0, 0, 0]], M at q = theta + Z/K
        Minv = np.linalg.inv(robot.M(x[4:6] + x[:2] / robot.K))
        printed = np.zeros((8, 8))
        printed[0:2, 2:4] = printed[4:6, 6:8] = np.eye(2)
        printed[2:4, 0:2] = -np.diag(robot.K) @ (Minv + np.diag(1 / robot.J))
        printed[6:8, 0:2] = np.diag(1 / robot.J)
        assert_allclose(F47, printed, rtol=1e-12, atol=1e-12 * np.abs(printed).max())
        assert_allclose(
            F47,
            np.array(reference(x, u, robot.K, robot.J), dtype=float),
            rtol=1e-12,
            atol=1e-12 * np.abs(printed).max(),
        )
        distances.append(np.linalg.norm(F47 - F_exact) / np.linalg.norm(F_exact))
    d = np.array(distances)
    print(
        f"\n(47) vs exact new-state Jacobian on trajectory (74), relative Frobenius distance: "
        f"min {d.min():.4f}, median {np.median(d):.4f}, max {d.max():.4f}"
    )
    record_property("jacobian_47_relative_distance_min", float(d.min()))
    record_property("jacobian_47_relative_distance_median", float(np.median(d)))
    record_property("jacobian_47_relative_distance_max", float(d.max()))
    assert np.all(np.isfinite(d)) and np.all(d > 0)


# -- slow manifold (11) ----------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper_two_link", "planar_2", "three_link_arm"])
@pytest.mark.parametrize("perturbed", [False, True], ids=["nominal", "perturbed"])
def test_slow_manifold_is_formula_11(name, perturbed):
    robot = make_robot(name)
    if perturbed:
        robot = robot.perturbed(1.2, 1.1, 0.9)
    rng = np.random.default_rng(11)
    for _ in range(N_STATES):
        q, dq = rng.uniform(-np.pi, np.pi, robot.n), rng.uniform(-2.0, 2.0, robot.n)
        u_s = rng.uniform(-30.0, 30.0, robot.n)
        M_inv, J_inv = np.linalg.inv(robot.M(q)), np.diag(1.0 / robot.J)
        b = robot.C(q, dq) @ dq + robot.G(q)
        expected = -np.linalg.inv(M_inv + J_inv) @ (M_inv @ b + J_inv @ u_s)
        h_s = robot.slow_manifold(q, dq, u_s)
        assert_allclose(h_s, expected, rtol=1e-10, atol=1e-10 * np.abs(expected).max())
        # and on it the link acceleration (10) is the slow subsystem (12)
        ddq_10 = -M_inv @ (b + h_s)
        ddq_12 = np.linalg.solve(robot.M(q) + np.diag(robot.J), u_s - b)
        assert_allclose(ddq_10, ddq_12, rtol=1e-9, atol=1e-9 * np.abs(ddq_12).max())


# -- long integrations: energy and the two state choices -------------------------------------


def integrate(robot, x0, t_end, state="conventional", t_eval=None, tol=1e-10):
    n = robot.n
    u = np.zeros(n)
    if state == "conventional":
        atol = tol
    else:
        # same absolute accuracy in q, dq as the conventional run (Z = K (q - theta))
        atol = tol * np.concatenate([robot.K, robot.K, np.ones(2 * n)])
    sol = solve_ivp(
        lambda t, x: robot.dynamics(x, u, state),
        (0.0, t_end),
        x0,
        method="DOP853",
        rtol=tol,
        atol=atol,
        t_eval=t_eval,
    )
    assert sol.success, sol.message
    return sol


def relative_energy_drift(robot, x0, t_end):
    """max |E(t) - E(0)| / (E(0) - V(0)) over the solver's steps.

    Normalised by the energy above the hanging rest state (the minimum of the
    total energy), so the measure does not depend on where V is zero.
    """
    sol = integrate(robot, x0, t_end)
    energy = np.array([robot.total_energy(x) for x in sol.y.T])
    scale = energy[0] - robot.potential_energy(np.zeros(robot.n))
    assert scale > 1.0
    return float(np.max(np.abs(energy - energy[0])) / scale)


def swinging_state(robot, seed):
    rng = np.random.default_rng(seed)
    n = robot.n
    q, dq = rng.uniform(-1.0, 1.0, n), rng.uniform(-1.0, 1.0, n)
    return np.concatenate(
        [q, dq, q - rng.uniform(-1e-3, 1e-3, n), dq - rng.uniform(-1e-2, 1e-2, n)]
    )


@pytest.mark.parametrize(
    ("name", "t_end"),
    [
        ("paper_two_link", 2.0),
        # ~135 periods of its fastest elastic mode (1.7e3 rad/s); 2 s is in the slow set
        ("three_link_arm", 0.5),
        pytest.param("three_link_arm", 2.0, marks=pytest.mark.slow),
    ],
)
def test_energy_is_conserved_without_input(name, t_end, record_property):
    """With u = 0 the total energy (links, motors, springs, gravity) is conserved.

    DOP853 at rtol = atol = 1e-10 keeps the local error per step near 1e-10, and
    its global error grows at most roughly linearly over the ~1e3-1e4 steps; the
    measured drift is ~1e-10.  The bound 1e-7 keeps a wide margin and still
    catches any non-conservative term (the control test below measures 1.7e-2).
    """
    robot = models.paper_two_link() if name == "paper_two_link" else models.three_link_arm()
    drift = relative_energy_drift(robot, swinging_state(robot, 8), t_end)
    print(f"\n{name}: relative energy drift over {t_end} s: {drift:.2e}")
    record_property("relative_energy_drift", drift)
    assert drift < 1e-7


def test_energy_drift_detects_a_non_passive_model():
    """Control for the test above: scaling C but not M breaks dM/dt - 2C skew
    symmetry, so the same measure must see energy appear or vanish."""
    robot = models.paper_two_link().perturbed(coriolis=1.2)
    assert relative_energy_drift(robot, swinging_state(robot, 8), 0.5) > 1e-5


@pytest.mark.parametrize(("name", "t_end"), [("paper_two_link", 1.0), ("three_link_arm", 0.2)])
def test_conventional_and_new_state_give_the_same_trajectory(name, t_end):
    """Integrate (39) and (46) from mapped initial states and map back.

    At rtol = atol = 1e-11 (atol scaled by K for Z, dZ) each run is within
    ~1e-8 of a reference integrated at 1e-13 (the conventional run is the less
    accurate of the two); at 1e-10 the three-link runs already differ by
    ~1.6e-7 -- integrator error, not a model difference.  Bound: 1e-7 of the
    largest state component.
    """
    robot = models.paper_two_link() if name == "paper_two_link" else models.three_link_arm()
    x0 = swinging_state(robot, 9)
    t_eval = np.linspace(0.0, t_end, 201)
    conventional = integrate(robot, x0, t_end, "conventional", t_eval, tol=1e-11).y.T
    new = integrate(robot, robot.conventional_to_new(x0), t_end, "new", t_eval, tol=1e-11).y.T
    mapped_back = np.array([robot.new_to_conventional(x) for x in new])
    error = np.max(np.abs(mapped_back - conventional)) / np.max(np.abs(conventional))
    assert error < 1e-7, error
    # compare the elastic torques too, where the new state is the natural one
    Z_conv = np.array([robot.conventional_to_new(x)[: robot.n] for x in conventional])
    assert np.max(np.abs(Z_conv - new[:, : robot.n])) < 1e-6 * np.max(np.abs(new[:, : robot.n]))


# -- argument checking -----------------------------------------------------------------------


Z2, Z8 = np.zeros(2), np.zeros(8)
STATE_ERROR = "state must be 'conventional' or 'new'"


@pytest.mark.parametrize(
    ("method", "args", "match"),
    [
        ("dynamics", (np.zeros(7), Z2), r"x must have shape \(8,\)"),
        ("dynamics", (np.zeros((2, 4)), Z2), r"x must have shape \(8,\)"),
        ("dynamics", (Z8, np.zeros(3)), r"u must have shape \(2,\)"),
        ("dynamics", (np.full(8, np.nan), Z2), "x must be finite"),
        ("dynamics", (Z8, [np.inf, 0.0]), "u must be finite"),
        ("jacobian", (np.zeros(9), Z2), r"x must have shape \(8,\)"),
        ("jacobian", (Z8, np.zeros(1)), r"u must have shape \(2,\)"),
        ("dynamics", (Z8, Z2, "link"), STATE_ERROR),
        ("jacobian", (Z8, Z2, "New"), STATE_ERROR),
        ("jacobian", (Z8, Z2, "new", "approx"), "form must be 'exact' or 'paper'"),
        ("slow_manifold", (Z2, Z2, np.zeros(3)), r"u_s must have shape \(2,\)"),
        ("M", (np.zeros(3),), r"q must have shape \(2,\)"),
        ("C", (Z2, np.zeros(1)), r"dq must have shape \(2,\)"),
        ("total_energy", (np.zeros(4),), r"x must have shape \(8,\)"),
        ("perturbed", (1.2, 0.0, 1.2), "coriolis must be positive"),
        ("with_joints", ([1e4, -1.0],), "K must be positive"),
        ("with_joints", (None, [0.1, 0.1, 0.1]), "J must be a scalar or have length 2"),
    ],
)
def test_bad_arguments_are_rejected(method, args, match):
    robot = models.paper_two_link()
    with pytest.raises(ValueError, match=match):
        getattr(robot, method)(*args)
