"""Symbolic derivations: structure of M, C, G, the paper's printed model, and Section 2."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose
from scipy.optimize import least_squares

from fjctl.symbolic import (
    BUILTIN_ARMS,
    custom_arm,
    fast_subsystem_rhs,
    flexible_joint_model,
    planar_arm_symbolic,
    potential_from_gravity,
    slow_subsystem_acceleration,
)

R = sp.Rational


@functools.cache
def builtin_arm(name: str):
    # Deriving an arm costs up to ~1 s; SymbolicArm is immutable, so share it.
    return BUILTIN_ARMS[name]()


def is_zero_rational(expr: sp.Expr) -> bool:
    """Exact zero test for a rational function: bring it over one denominator and
    expand the numerator.  A proof, and far cheaper than ``simplify`` on the
    nested fractions that symbolic ``M^-1`` produces."""
    numerator, _ = sp.fraction(sp.together(expr))
    return sp.expand(numerator) == 0


# -- passivity: dM/dt - 2 C is skew-symmetric ------------------------------------------


@pytest.mark.parametrize("name", ["paper_two_link", "planar_2", "planar_3"])
def test_dM_dt_minus_2C_is_skew_symmetric(name):
    arm = builtin_arm(name)
    dM_dt = sum(
        (arm.M.diff(qi) * dqi for qi, dqi in zip(arm.q, arm.dq, strict=True)),
        sp.zeros(arm.n, arm.n),
    )
    N = dM_dt - 2 * arm.C
    assert (N + N.T).applyfunc(lambda e: sp.simplify(sp.expand(e))) == sp.zeros(arm.n, arm.n)
    # and it is not trivially so: N itself is non-zero for a moving arm
    assert N != sp.zeros(arm.n, arm.n)


# -- the paper's printed model (Section 7) -------------------------------------------------


def printed_paper_model(q1, q2, dq1, dq2):
    """M, C, G of Section 7 typed from the paper (its q1, q2 are q0, q1 in fjctl)."""
    c2, s2 = sp.cos(q2), sp.sin(q2)
    M = sp.Matrix(
        [
            [R("9.77") + R("2.02") * c2, R("1.26") + R("1.01") * c2],
            [R("1.26") + R("1.01") * c2, R("1.12")],
        ]
    )
    C = sp.Matrix(
        [[-R("1.01") * dq2 * s2, -R("1.01") * (dq2 + dq1) * s2], [R("1.01") * dq1 * s2, 0]]
    )
    G = sp.Matrix(
        [
            R("79.38") * sp.sin(q1) + R("11.074") * sp.sin(q1 + q2),
            R("11.074") * sp.sin(q2 + q1),
        ]
    )
    return M, C, G


def test_paper_model_equals_printed_formulas_term_by_term():
    arm = builtin_arm("paper_two_link")
    (q1, q2), (dq1, dq2) = arm.q, arm.dq
    M, C, G = printed_paper_model(q1, q2, dq1, dq2)
    for label, got, printed in (("M", arm.M, M), ("C", arm.C, C), ("G", arm.G, G)):
        assert got.shape == printed.shape, label
        for idx in range(len(printed)):
            assert sp.simplify(got[idx] - printed[idx]) == 0, f"{label}[{idx}]"
    assert arm.parameters == ()
    # The potential is exact: G = dV/dq and V(0) = 0 (hanging rest position).
    assert arm.V is not None
    assert all(sp.simplify(sp.diff(arm.V, qi) - Gi) == 0 for qi, Gi in zip(arm.q, G, strict=True))
    assert arm.V.subs({q1: 0, q2: 0}) == 0


# -- can physical link parameters reproduce the printed coefficients? -------------------------

PAPER_COEFFICIENTS = {
    "M00_const": R("9.77"),
    "M00_cos": R("2.02"),
    "M01_const": R("1.26"),
    "M01_cos": R("1.01"),
    "M11": R("1.12"),
    "G0_sin_q0": R("79.38"),
    "G_sin_q01": R("11.074"),
}
#: The printed G coefficients are 8.1 g and 1.13 g for g = 9.8 m/s^2: the
#: gravity the paper's authors evidently used.
PAPER_GRAVITY = R("9.8")


def planar_two_link_coefficients():
    """The 7 coefficients of the Lagrangian planar 2-link model, as sympy expressions."""
    arm = planar_arm_symbolic(2)
    q0, q1 = arm.q
    M, G = arm.M.applyfunc(sp.expand), arm.G.applyfunc(sp.expand)
    cos1, s0, s01 = sp.cos(q1), sp.sin(q0), sp.sin(q0 + q1)
    coeffs = {
        "M00_const": M[0, 0].subs(cos1, 0),
        "M00_cos": M[0, 0].coeff(cos1),
        "M01_const": M[0, 1].subs(cos1, 0),
        "M01_cos": M[0, 1].coeff(cos1),
        "M11": M[1, 1],
        "G0_sin_q0": G[0].coeff(s0),
        "G_sin_q01": G[0].coeff(s01),
    }
    # The seven numbers describe the model completely (nothing was missed):
    assert sp.expand(M[0, 0] - coeffs["M00_const"] - coeffs["M00_cos"] * cos1) == 0
    assert sp.expand(M[0, 1] - coeffs["M01_const"] - coeffs["M01_cos"] * cos1) == 0
    assert sp.expand(G[0] - coeffs["G0_sin_q0"] * s0 - coeffs["G_sin_q01"] * s01) == 0
    assert sp.expand(G[1] - coeffs["G_sin_q01"] * s01) == 0
    assert M[1, 1].free_symbols.isdisjoint(arm.q)
    return arm, coeffs


def test_no_planar_two_link_arm_reproduces_the_printed_coefficients(record_property):
    """Whether physical link parameters reproduce the paper's printed M, C, G.

    For a planar revolute 2-link arm (masses m_i, lengths l_i, centres of mass
    lc_i, inertias I_i), Lagrange's equations give

        M00 = I0 + m0 lc0^2 + m1 l0^2 + b + 2 h cos q1,   M01 = b + h cos q1,
        M11 = b,   G0 = g (m0 lc0 + m1 l0) sin q0 + g m1 lc1 sin(q0 + q1),
        G1 = g m1 lc1 sin(q0 + q1),   with b = I1 + m1 lc1^2, h = m1 l0 lc1.

    So M01 - M11 = h cos q1 *identically*: the constant part of M01 equals M11
    for every such arm.  The paper prints 1.26 and 1.12.  Every other printed
    relation is consistent (2.02 = 2 x 1.01, the 1.01 of C equals h, and the
    11.074 of G0 equals that of G1), and the remaining coefficients can be
    matched exactly by positive parameters with lc_i <= l_i, keeping either
    1.12 or 1.26 -- but never both.  Hence no planar revolute 2-link arm has
    the printed M.  In a least-squares fit of the 7 coefficients the best that
    can be done is to split the difference, b = 1.19, leaving residuals of
    +-0.07 in M01_const and M11: a residual norm of 0.07 sqrt(2) = 0.0990 that
    no choice of parameters can beat (and g does not help: it enters G only).
    """
    arm, coeffs = planar_two_link_coefficients()
    m0, m1, l0, l1, lc0, lc1, I0, I1, g = arm.parameters
    q1 = arm.q[1]

    # The structural identities of the Lagrangian model.
    assert sp.expand(arm.M[0, 1] - arm.M[1, 1] - l0 * lc1 * m1 * sp.cos(q1)) == 0
    assert sp.expand(coeffs["M01_const"] - coeffs["M11"]) == 0
    assert sp.expand(coeffs["M00_cos"] - 2 * coeffs["M01_cos"]) == 0
    assert sp.expand(arm.C[1, 0] - coeffs["M01_cos"] * arm.dq[0] * sp.sin(q1)) == 0
    # ... of which the paper violates exactly one:
    paper = PAPER_COEFFICIENTS
    assert paper["M00_cos"] == 2 * paper["M01_cos"]
    assert paper["M01_const"] - paper["M11"] == R("0.14")

    # Each subset that drops one of the two clashing coefficients is consistent:
    # solve for the lengths and inertias with chosen masses and check the
    # solution is physical.
    for dropped, kept in (("M01_const", "M11"), ("M11", "M01_const")):
        chosen = {g: PAPER_GRAVITY, m0: 8, m1: 2}
        eqs = [
            sp.Eq(coeffs[key].subs(chosen), paper[key])
            for key in paper
            if key not in (dropped, "M00_cos")  # M00_cos = 2 M01_cos identically
        ]
        (solution,) = sp.solve(eqs, [l0, lc0, lc1, I0, I1], dict=True)
        params = {**chosen, **solution, l1: 2 * solution[lc1]}
        assert all(v > 0 for v in params.values()), params
        assert params[lc0] <= params[l0] and params[lc1] <= params[l1]
        fitted = {key: sp.nsimplify(expr.subs(params)) for key, expr in coeffs.items()}
        assert all(fitted[key] == paper[key] for key in paper if key != dropped)
        assert abs(fitted[dropped] - paper[dropped]) == R("0.14")
        assert fitted[kept] == paper[kept]

    # Least squares over all physical parameters (lc_i = f_i l_i, 0 <= f_i <= 1).
    keys = list(paper)
    target = np.array([float(paper[k]) for k in keys])
    f0, f1 = sp.symbols("f0 f1", positive=True)
    unknowns = (m0, m1, l0, l1, f0, f1, I0, I1)
    exprs = [coeffs[k].subs({lc0: f0 * l0, lc1: f1 * l1, g: PAPER_GRAVITY}) for k in keys]
    model = sp.lambdify([unknowns], exprs, modules="numpy")

    def residual(theta):
        return np.asarray(model(theta), dtype=float) - target

    lower = np.full(8, 1e-6)
    upper = np.array([np.inf] * 4 + [1.0, 1.0] + [np.inf] * 2)
    rng = np.random.default_rng(74)
    best = None
    for _ in range(8):
        start = rng.uniform(0.2, 2.0, 8)
        start[4:6] = rng.uniform(0.2, 0.9, 2)
        fit = least_squares(
            residual,
            start,
            bounds=(lower, upper),
            xtol=1e-15,
            ftol=1e-15,
            gtol=1e-15,
            max_nfev=20000,
        )
        if best is None or fit.cost < best.cost:
            best = fit
    r = residual(best.x)
    norm = float(np.linalg.norm(r))
    listed = ", ".join(f"{k} {v:+.6f}" for k, v in zip(keys, r, strict=True))
    print(
        f"\nbest physical fit of the 7 printed coefficients: residual norm {norm:.6f}, "
        f"max |residual| {np.max(np.abs(r)):.6f} ({listed})"
    )
    record_property("paper_coefficients_lsq_residual_norm", norm)
    bound = 0.07 * np.sqrt(2.0)
    # The bound is a theorem (see the docstring); the fit cannot beat it ...
    assert norm >= bound - 1e-9
    assert np.max(np.abs(r)) >= 0.07 - 1e-9
    # ... and attains it: the other five coefficients are matched exactly.
    assert norm <= bound + 1e-6
    assert_allclose(r[keys.index("M01_const")], -0.07, atol=1e-6)
    assert_allclose(r[keys.index("M11")], 0.07, atol=1e-6)


# -- the singular-perturbation decomposition of Section 2 ------------------------------------


@functools.cache
def generic_two_link_arm():
    """A 2-link arm whose M (symmetric), C and G entries are independent symbols.

    The identities of Section 2 are algebraic in M, C dq + G and J, so proving
    them for this arm proves them for every 2-link arm, the paper's included
    (it is a specialisation of these symbols)."""
    q, dq = sp.symbols("q0:2", real=True), sp.symbols("dq0:2", real=True)
    m00, m01, m11 = sp.symbols("m00 m01 m11", real=True)
    c = sp.symbols("c00 c01 c10 c11", real=True)
    gv = sp.symbols("g0 g1", real=True)
    return custom_arm(
        [[m00, m01], [m01, m11]],
        list(gv),
        q,
        dq,
        [[c[0], c[1]], [c[2], c[3]]],
        name="generic",
        parameters=(m00, m01, m11, *c, *gv),
    )


@pytest.mark.parametrize("inertia", ["J = j I", "J = diag(j0, j1)"])
def test_slow_subsystem_identity(inertia):
    """(10) with h_s of (11) equals the slow subsystem (12), exactly.

    With b = C dq + G, b + h_s = (M^-1 + J^-1)^-1 J^-1 (b - u_s), and
    M^-1 (M^-1 + J^-1)^-1 J^-1 = (J (M^-1 + J^-1) M)^-1 = (M + J)^-1, so
    (10)-(11) give ddq = (M + J)^-1 (u_s - b), which is (12) -- for *any*
    invertible J, not only the J = j I of the paper's K = k I setting."""
    stiffness = "scalar" if inertia == "J = j I" else "diagonal"
    model = flexible_joint_model(generic_two_link_arm(), stiffness)
    from_10_11, from_12 = slow_subsystem_acceleration(model)
    difference = from_10_11 - from_12
    if inertia == "J = j I":
        j = sp.Symbol("j", positive=True)
        difference = difference.subs({model.j[0]: j, model.j[1]: j})
        assert difference.free_symbols.isdisjoint(model.j)
    else:
        assert set(model.j) <= difference.free_symbols
    assert all(is_zero_rational(e) for e in difference)


@pytest.mark.parametrize("stiffness", ["scalar", "diagonal"])
def test_fast_subsystem_identity(stiffness):
    """(5) at Z = h_s + eta, u = u_s + u_f, minus (14), is exactly (15)."""
    model = flexible_joint_model(generic_two_link_arm(), stiffness)
    exact, fast = fast_subsystem_rhs(model)
    assert all(is_zero_rational(e) for e in exact - fast)


def test_slow_subsystem_identity_on_the_paper_model():
    """The same identity evaluated on the paper's own M, C, G at seeded states,
    with distinct motor inertias (float evaluation of the exact expressions)."""
    arm = builtin_arm("paper_two_link")
    model = flexible_joint_model(arm, "diagonal")
    from_10_11, from_12 = slow_subsystem_acceleration(model)
    u_s = sp.symbols("u_s0:2", real=True)
    args = [list(arm.q), list(arm.dq), list(u_s), list(model.j)]
    f_a = sp.lambdify(args, from_10_11, modules="numpy")
    f_b = sp.lambdify(args, from_12, modules="numpy")
    rng = np.random.default_rng(12)
    for _ in range(20):
        q, dq = rng.uniform(-np.pi, np.pi, 2), rng.uniform(-3, 3, 2)
        us, j = rng.uniform(-50, 50, 2), rng.uniform(0.05, 0.5, 2)
        a, b = np.ravel(f_a(q, dq, us, j)), np.ravel(f_b(q, dq, us, j))
        # (12) independently: (M + J) ddq = u_s - C dq - G with the printed model
        M, C, G = (
            np.array(m.subs(dict(zip(arm.q + arm.dq, [*q, *dq], strict=True))), dtype=float)
            for m in printed_paper_model(*arm.q, *arm.dq)
        )
        expected = np.linalg.solve(M + np.diag(j), us - C @ dq - G.ravel())
        assert_allclose(a, expected, rtol=1e-10, atol=1e-12)
        assert_allclose(b, expected, rtol=1e-10, atol=1e-12)


# -- state maps, energy, and input validation -----------------------------------------------


def test_state_maps_are_inverse():
    model = flexible_joint_model(builtin_arm("planar_2"))
    x_new = model.new_from_conventional()
    sub = dict(zip(model.x_new(), x_new, strict=True))
    back = model.conventional_from_new().subs(sub, simultaneous=True)
    assert (back - model.x_conventional()).applyfunc(sp.simplify) == sp.zeros(8, 1)


def test_total_energy_is_kinetic_plus_spring_plus_potential():
    arm = planar_arm_symbolic(1)
    model = flexible_joint_model(arm)
    (q,), (dq,) = arm.q, arm.dq
    (th,), (dth,) = model.theta, model.dtheta
    m0, _l0, lc0, I0, g = arm.parameters
    (k,), (j,) = model.k, model.j
    expected = (
        (m0 * lc0**2 + I0) * dq**2 / 2
        + j * dth**2 / 2
        + k * (q - th) ** 2 / 2
        - m0 * g * lc0 * sp.cos(q)
    )
    assert sp.simplify(model.total_energy() - expected) == 0


def test_planar_two_link_matches_textbook_lagrangian():
    """Spong's textbook 2-link M, C, G (q0 from the downward vertical)."""
    arm = builtin_arm("planar_2")
    m0, m1, l0, _l1, lc0, lc1, I0, I1, g = arm.parameters
    (q0, q1), (dq0, dq1) = arm.q, arm.dq
    c1, s1 = sp.cos(q1), sp.sin(q1)
    h = m1 * l0 * lc1
    M = sp.Matrix(
        [
            [
                m0 * lc0**2 + m1 * (l0**2 + lc1**2 + 2 * l0 * lc1 * c1) + I0 + I1,
                m1 * (lc1**2 + l0 * lc1 * c1) + I1,
            ],
            [m1 * (lc1**2 + l0 * lc1 * c1) + I1, m1 * lc1**2 + I1],
        ]
    )
    C = sp.Matrix([[-h * s1 * dq1, -h * s1 * (dq0 + dq1)], [h * s1 * dq0, 0]])
    G = sp.Matrix(
        [
            (m0 * lc0 + m1 * l0) * g * sp.sin(q0) + m1 * lc1 * g * sp.sin(q0 + q1),
            m1 * lc1 * g * sp.sin(q0 + q1),
        ]
    )
    for got, expected in ((arm.M, M), (arm.C, C), (arm.G, G)):
        assert (got - expected).applyfunc(lambda e: sp.simplify(sp.expand_trig(e))) == sp.zeros(
            *expected.shape
        )


def test_potential_from_gravity():
    q = sp.symbols("q0:2", real=True)
    a, b = sp.symbols("a b", positive=True)
    V = potential_from_gravity(sp.Matrix([a * sp.sin(q[0]), b * q[1]]), q)
    assert sp.simplify(V - (a * (1 - sp.cos(q[0])) + b * q[1] ** 2 / 2)) == 0
    # a curl (non-symmetric Jacobian) is not a gradient
    assert potential_from_gravity(sp.Matrix([q[1], -q[0]]), q) is None


def test_energy_requires_a_potential():
    q, dq = sp.symbols("q0:2", real=True), sp.symbols("dq0:2", real=True)
    arm = custom_arm(sp.eye(2), [q[1], -q[0]], q, dq, name="curl")
    assert arm.V is None
    with pytest.raises(ValueError, match="not a gradient"):
        flexible_joint_model(arm).total_energy()


# user-named coordinates (custom_arm renames them to q0.., dq0..)
X, DX = sp.symbols("x0:2", real=True), sp.symbols("dx0:2", real=True)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"M": [[1, 2], [3, 1]]}, "M must be symmetric"),
        ({"M": [[1, 0, 0], [0, 1, 0], [0, 0, 1]]}, r"M must have shape \(2, 2\)"),
        ({"G": [0, 0, 0]}, "G must have length 2"),
        ({"M": [[sp.Symbol("w"), 0], [0, 1]]}, "M has free symbols not in q, dq or parameters: w"),
        ({"M": [[DX[0] ** 2 + 1, 0], [0, 1]]}, "M and G must not depend on dq"),
        ({"C": [[0, 0, 0]]}, r"C must have shape \(2, 2\)"),
        ({"name": "not an identifier"}, "name must be a Python identifier"),
    ],
)
def test_custom_arm_validation(kwargs, match):
    args = {"M": [[2, 0], [0, 1]], "G": [sp.sin(X[0]), 0], "q": X, "dq": DX, **kwargs}
    with pytest.raises(ValueError, match=match):
        custom_arm(**args)


@pytest.mark.parametrize("n", [0, -1, 2.0, True])
def test_planar_arm_symbolic_rejects_bad_n(n):
    with pytest.raises(ValueError, match="n must be an integer >= 1"):
        planar_arm_symbolic(n)


def test_flexible_joint_model_rejects_bad_stiffness():
    with pytest.raises(ValueError, match="stiffness must be 'diagonal' or 'scalar'"):
        flexible_joint_model(builtin_arm("planar_2"), "full")
