"""The compiled RK45 and BDF against SciPy's own, and their Jacobian machinery.

The ports repeat SciPy's algorithms statement for statement, so on the same
problem they must take the same steps (same evaluation, Jacobian and LU
counts) and give the same solution up to round-off; where round-off could
flip a step decision the comparison is against the integration error.
"""

from __future__ import annotations

import json
import os

import numba
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fjctl import integrators
from fjctl.integrators import (
    CompiledBDF,
    IntegrationLimits,
    IntegrationStopped,
    compiled_method,
    dense_pattern,
    grouped_fd_jacobian,
    sparsity_pattern,
)

# Evaluations in the compiled loops' form: (t, x, u, th) -> (dx, outputs).


@numba.njit
def _vdp(t, x, u, th):
    mu = th[0]
    return np.array([x[1], mu * (1 - x[0] ** 2) * x[1] - x[0]]), np.zeros(0)


@numba.njit
def _vdp_jac(t, x, u, th):
    mu = th[0]
    return np.array([[0.0, 1.0], [-2 * mu * x[0] * x[1] - 1, mu * (1 - x[0] ** 2)]])


@numba.njit
def _linear(t, x, u, th):
    # dx/dt = A x with A = [[-1, 2], [-2, -1]] plus a forcing sin(t) on x0
    return np.array([-x[0] + 2 * x[1] + np.sin(t), -2 * x[0] - x[1]]), np.zeros(0)


@numba.njit
def _blow_up(t, x, u, th):
    return x * x, np.zeros(0)  # x(t) = 1 / (1 - t) from x(0) = 1: infinite at t = 1


@numba.njit
def _blow_up_jac(t, x, u, th):
    return np.array([[2.0 * x[0]]])


@numba.njit
def _chain(t, x, u, th):
    # tridiagonal coupling: a reaction-diffusion chain
    n = x.shape[0]
    out = np.empty(n)
    for i in range(n):
        left = x[i - 1] if i > 0 else 0.0
        right = x[i + 1] if i < n - 1 else 0.0
        out[i] = th[0] * (left - 2 * x[i] + right) - x[i] ** 3
    return out, np.zeros(0)


_NO_INPUT = np.zeros(0)


def _scipy(fun, method, mu, t_span, y0, t_eval, jac=None, **kw):
    th = np.array([mu])
    if jac is not None:
        kw["jac"] = lambda t, x: jac(t, np.asarray(x, float), _NO_INPUT, th)
    return solve_ivp(lambda t, x: fun(t, np.asarray(x, float), _NO_INPUT, th)[0], t_span, y0,
                     method=method, t_eval=t_eval, **kw)


def _compiled(fun, method, mu, t_span, y0, t_eval, jac=None, **kw):
    cls = compiled_method(fun, method, [mu], jacobian=jac)
    return solve_ivp(lambda t, x: None, t_span, y0, method=cls, t_eval=t_eval, **kw)


@pytest.mark.parametrize("rtol", [1e-4, 1e-8])
def test_rk45_takes_scipys_steps(rtol):
    t_eval = np.linspace(0, 20, 401)
    ref = _scipy(_vdp, "RK45", 1.0, (0, 20), [2.0, 0.0], t_eval, rtol=rtol, atol=1e-9)
    got = _compiled(_vdp, "RK45", 1.0, (0, 20), [2.0, 0.0], t_eval, rtol=rtol, atol=1e-9)
    assert got.success and ref.success
    assert got.nfev == ref.nfev
    np.testing.assert_allclose(got.y, ref.y, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(got.t, ref.t)


def test_rk45_matches_the_analytic_solution_of_a_forced_linear_system():
    # x = exp(A t) x0 + convolution with the forcing; reference by the
    # matrix exponential, integrated with scipy.integrate.quad per point
    from scipy.integrate import quad
    from scipy.linalg import expm

    A = np.array([[-1.0, 2.0], [-2.0, -1.0]])
    x0 = np.array([1.0, -0.5])
    t_eval = np.linspace(0, 5, 11)
    got = _compiled(_linear, "RK45", 0.0, (0, 5), x0, t_eval, rtol=1e-10, atol=1e-12)

    def exact(t):
        forced = np.array([
            quad(lambda s, r=r: (expm(A * (t - s)) @ np.array([np.sin(s), 0.0]))[r], 0, t,
                 epsabs=1e-13)[0]
            for r in range(2)
        ])
        return expm(A * t) @ x0 + forced

    expected = np.column_stack([exact(t) for t in t_eval])
    np.testing.assert_allclose(got.y, expected, rtol=0, atol=1e-8)


@pytest.mark.parametrize("mu, t_end", [(1.0, 20.0), (1000.0, 3000.0)])
def test_bdf_takes_scipys_steps(mu, t_end):
    t_eval = np.linspace(0, t_end, 301)
    kw = dict(rtol=1e-6, atol=1e-8)
    ref = _scipy(_vdp, "BDF", mu, (0, t_end), [2.0, 0.0], t_eval, jac=_vdp_jac, **kw)
    got = _compiled(_vdp, "BDF", mu, (0, t_end), [2.0, 0.0], t_eval, jac=_vdp_jac, **kw)
    assert got.success and ref.success
    assert (got.nfev, got.njev, got.nlu) == (ref.nfev, ref.njev, ref.nlu)
    # LAPACK's getrf against SciPy's (the same routine through another
    # binding) and sums in another order: round-off, amplified on the stiff
    # van der Pol's fast transitions, but far below the tolerance
    np.testing.assert_allclose(got.y, ref.y, rtol=0, atol=20 * kw["rtol"])
    if mu == 1.0:
        np.testing.assert_allclose(got.y, ref.y, rtol=0, atol=1e-11)


def test_dense_output_is_scipys_interpolant_between_output_points():
    # output points fall inside the internal steps: the piecewise dense
    # output must be the interpolants SciPy returns for the same steps
    # (on a run where both make the same step decisions: the counts are
    # checked first, then the interpolants between the output points)
    t_eval = np.linspace(0, 20, 4001)
    for method, rtol in (("RK45", 1e-5), ("BDF", 1e-6)):
        kw = dict(rtol=rtol, atol=1e-8)
        jac = _vdp_jac if method == "BDF" else None
        ref = _scipy(_vdp, method, 1.0, (0, 20), [2.0, 0.0], t_eval, jac=jac, **kw)
        got = _compiled(_vdp, method, 1.0, (0, 20), [2.0, 0.0], t_eval, jac=jac, **kw)
        assert got.nfev == ref.nfev, method
        np.testing.assert_allclose(got.y, ref.y, rtol=0, atol=1e-11, err_msg=method)


def test_bdf_is_as_accurate_as_scipys_where_round_off_changes_its_steps():
    # at rtol 1e-5 one step decision of the stiff van der Pol flips on
    # round-off; both solutions then stay within the same distance of a
    # tight reference
    t_eval = np.linspace(0, 20, 401)
    kw = dict(rtol=1e-5, atol=1e-8)
    exact = _scipy(_vdp, "DOP853", 1.0, (0, 20), [2.0, 0.0], t_eval, rtol=1e-12, atol=1e-12)
    ref = _scipy(_vdp, "BDF", 1.0, (0, 20), [2.0, 0.0], t_eval, jac=_vdp_jac, **kw)
    got = _compiled(_vdp, "BDF", 1.0, (0, 20), [2.0, 0.0], t_eval, jac=_vdp_jac, **kw)
    err_ref = np.abs(ref.y - exact.y).max()
    err_got = np.abs(got.y - exact.y).max()
    assert err_got < 2 * err_ref
    assert abs(got.nfev - ref.nfev) <= 0.05 * ref.nfev


def test_bdf_with_finite_differences_is_as_accurate_as_scipys():
    # without an analytic Jacobian the compiled BDF differences the
    # evaluation (dense pattern by default), SciPy its own way (num_jac):
    # different Jacobians, so other step sequences, but the same accuracy
    t_eval = np.linspace(0, 20, 401)
    kw = dict(rtol=1e-6, atol=1e-8)
    exact = _scipy(_vdp, "DOP853", 1.0, (0, 20), [2.0, 0.0], t_eval, rtol=1e-12, atol=1e-12)
    ref = _scipy(_vdp, "BDF", 1.0, (0, 20), [2.0, 0.0], t_eval, **kw)
    got = _compiled(_vdp, "BDF", 1.0, (0, 20), [2.0, 0.0], t_eval, **kw)
    assert got.success and got.njev >= 1
    err_ref = np.abs(ref.y - exact.y).max()
    err_got = np.abs(got.y - exact.y).max()
    assert err_got < 2 * err_ref, (err_got, err_ref)


@pytest.mark.parametrize("method", ["RK45", "BDF"])
def test_failure_is_reported_like_scipys(method):
    # finite-time blow-up: both give up with a too-small step before t = 1
    kw = dict(rtol=1e-6, atol=1e-9)
    ref = solve_ivp(lambda t, x: x * x, (0, 2), [1.0], method=method, **kw)
    cls = compiled_method(_blow_up, method, jacobian=_blow_up_jac)
    got = solve_ivp(lambda t, x: None, (0, 2), [1.0], method=cls, **kw)
    assert not ref.success and not got.success
    assert got.status == -1
    assert "step size" in got.message
    # both stop at the singularity (RK45 a hair past it, on overflowing values)
    assert 0.99 < got.t[-1] < 1.001
    np.testing.assert_allclose(got.t[-1], ref.t[-1], rtol=1e-5)


def test_sparsity_pattern_groups_never_share_a_row():
    rng = np.random.default_rng(3)
    for density in (0.05, 0.2, 0.6):
        nonzero = rng.random((40, 40)) < density
        col_ptr, rows, group = sparsity_pattern(nonzero)
        assert col_ptr[-1] == nonzero.sum() == rows.size
        for g in range(group.max() + 1):
            members = np.flatnonzero(group == g)
            assert np.all(nonzero[:, members].sum(axis=1) <= 1)
        # the pattern itself, column by column
        for j in range(40):
            np.testing.assert_array_equal(rows[col_ptr[j]:col_ptr[j + 1]],
                                          np.flatnonzero(nonzero[:, j]))


def test_sparsity_pattern_of_a_tridiagonal_matrix_needs_three_groups():
    n = 12
    nonzero = np.eye(n, dtype=bool) | np.eye(n, k=1, dtype=bool) | np.eye(n, k=-1, dtype=bool)
    _, _, group = sparsity_pattern(nonzero)
    assert group.max() + 1 == 3


def test_sparsity_pattern_rejects_a_non_square_pattern():
    with pytest.raises(ValueError, match="nonzero must be a square"):
        sparsity_pattern(np.ones((3, 2), dtype=bool))


def test_grouped_jacobian_equals_the_analytic_one():
    n = 10
    rng = np.random.default_rng(5)
    x = rng.standard_normal(n)
    th = np.array([0.7])
    analytic = th[0] * (np.eye(n, k=1) + np.eye(n, k=-1) - 2 * np.eye(n)) - np.diag(3 * x**2)
    nonzero = analytic != 0
    sparse = grouped_fd_jacobian(_chain, 0.0, x, _NO_INPUT, th, *sparsity_pattern(nonzero))
    dense = grouped_fd_jacobian(_chain, 0.0, x, _NO_INPUT, th, *dense_pattern(n))
    np.testing.assert_allclose(sparse, analytic, rtol=0, atol=1e-6)
    np.testing.assert_allclose(sparse, dense, rtol=0, atol=1e-12)


# -- the forward-difference Jacobian, dense and grouped -----------------------------------

_SQRT_EPS = float(np.sqrt(np.finfo(float).eps))


def _step(x):
    """The step rule, written here independently: sqrt(eps) max(|x|, 1), made representable."""
    h = _SQRT_EPS * np.maximum(np.abs(x), 1.0)
    return (x + h) - x


@numba.njit
def _affine(t, x, u, th):
    # dx/dt = A x + b with A (n x n, row-major) then b in th
    n = x.shape[0]
    out = np.empty(n)
    for i in range(n):
        acc = th[n * n + i]
        for k in range(n):
            acc += th[i * n + k] * x[k]
        out[i] = acc
    return out, np.zeros(0)


@numba.njit
def _nonlinear(t, x, u, th):
    return np.array([
        np.sin(x[0]) * x[1],
        x[0] ** 2 * x[1] + np.exp(x[1] / 3.0),
        x[0] * x[2] - x[2] ** 3 / 3.0,
    ]), np.zeros(0)


@numba.njit
def _sparse_tanh(t, x, u, th):
    # f_i = tanh(sum_k A_ik x_k) - x_i^3 / 4: the pattern of A (plus the
    # diagonal) is the Jacobian's; a zero A_ik adds an exact zero, so f_i is
    # bitwise independent of x_k
    n = x.shape[0]
    out = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(n):
            acc += th[i * n + k] * x[k]
        out[i] = np.tanh(acc) - x[i] ** 3 / 4.0
    return out, np.zeros(0)


@numba.njit
def _compiled_path(t, x, u, th, col_ptr, rows, group):
    # the evaluation a dispatcher in this function's globals
    return (integrators.dense_fd_jacobian(_sparse_tanh, t, x, u, th),
            integrators.grouped_fd_jacobian(_sparse_tanh, t, x, u, th, col_ptr, rows, group))


_F, _V, _IV = numba.types.float64, numba.types.float64[::1], numba.types.int64[::1]


@numba.njit(numba.types.UniTuple(numba.types.float64[:, ::1], 2)(
    integrators.EVALUATION_TYPE, _F, _V, _V, _V, _IV, _IV, _IV))
def _compiled_path_with_pointer(fun, t, x, u, th, col_ptr, rows, group):
    # the evaluation a function value passed in, as the compiled BDF has it
    return (integrators.dense_fd_jacobian(fun, t, x, u, th),
            integrators.grouped_fd_jacobian(fun, t, x, u, th, col_ptr, rows, group))


def test_fd_jacobian_of_an_affine_system_is_its_matrix_to_round_off():
    # forward differences of an affine map have no truncation error: what
    # is left is the rounding of the two evaluations, each within
    # (n + 1) eps S_i (S_i = sum_k |A_ik x_k| + |b_i|), divided by the step
    # h_j >= sqrt(eps) max(|x_j|, 1) (to a relative sqrt(eps)), plus the
    # division's own rounding
    n = 6
    rng = np.random.default_rng(11)
    A = rng.standard_normal((n, n)) * 10.0 ** rng.integers(-2, 3, (n, n))
    b = rng.standard_normal(n)
    x = rng.standard_normal(n) * np.array([1e-3, 0.5, 1.0, 20.0, 300.0, -4e4])
    th = np.concatenate([A.ravel(), b])
    got = integrators.fd_jacobian(_affine, 0.0, x, theta=th)
    eps = np.finfo(float).eps
    S = np.abs(A) @ np.abs(x) + np.abs(b)
    bound = (2.1 * (n + 1) * eps * S[:, None] / (_SQRT_EPS * np.maximum(np.abs(x), 1.0))[None, :]
             + 2 * eps * np.abs(A))
    err = np.abs(got - A)
    assert np.all(err <= bound), np.max(err / bound)
    # the same for the grouped form with the dense pattern
    np.testing.assert_array_equal(
        integrators.fd_jacobian(_affine, 0.0, x, theta=th, pattern=dense_pattern(n)), got)


def test_the_step_is_rounded_so_that_an_identity_is_differenced_exactly():
    # f(x) = x: (fl(x_j + h) - x_j) / h is exactly 1 only if h is the step
    # actually taken, h = (x_j + h) - x_j; with the nominal step it is not
    x = np.array([0.1, -0.7, 3.3, 1e-9, 123.456, -9.87e5])
    n = x.size
    th = np.concatenate([np.eye(n).ravel(), np.zeros(n)])
    nominal = _SQRT_EPS * np.maximum(np.abs(x), 1.0)
    assert np.any(((x + nominal) - x) != nominal)  # the rounding matters at these x
    for pattern in (None, dense_pattern(n)):
        got = integrators.fd_jacobian(_affine, 0.0, x, theta=th, pattern=pattern)
        np.testing.assert_array_equal(got, np.eye(n))


def test_fd_jacobian_of_a_nonlinear_system_is_within_its_truncation_and_rounding_bound():
    # |J_fd - J| <= h_j / 2 max|d^2 f_i / dx_j^2| (Taylor, over [x_j, x_j + h_j])
    # + 2 r_i / h_j (r_i: rounding of one evaluation of f_i, 8 eps times the
    # magnitudes of its terms); the second derivatives barely change over a
    # step of 1e-8, hence the 1.01 and the absolute slack
    rng = np.random.default_rng(21)
    eps = np.finfo(float).eps
    for _ in range(5):
        x = rng.uniform(-3.0, 3.0, 3)
        x0, x1, x2 = x
        exact = np.array([
            [np.cos(x0) * x1, np.sin(x0), 0.0],
            [2 * x0 * x1, x0**2 + np.exp(x1 / 3) / 3, 0.0],
            [x2, 0.0, x0 - x2**2],
        ])
        second = np.abs(np.array([
            [-np.sin(x0) * x1, 0.0, 0.0],
            [2 * x1, np.exp(x1 / 3) / 9, 0.0],
            [0.0, 0.0, -2 * x2],
        ]))
        terms = np.array([abs(np.sin(x0) * x1), x0**2 * abs(x1) + np.exp(x1 / 3),
                          abs(x0 * x2) + abs(x2) ** 3 / 3])
        h = _step(x)
        bound = (h[None, :] / 2 * (1.01 * second + 1e-6)
                 + 2 * 8 * eps * terms[:, None] / h[None, :])
        for pattern in (None, dense_pattern(3), sparsity_pattern(exact != 0)):
            got = integrators.fd_jacobian(_nonlinear, 0.0, x, pattern=pattern)
            err = np.abs(got - exact)
            assert np.all(err <= bound), (pattern is None, np.max(err / bound))


def test_grouped_equals_dense_for_a_random_sparse_pattern():
    rng = np.random.default_rng(8)
    n = 30
    A = np.where(rng.random((n, n)) < 0.08, rng.standard_normal((n, n)), 0.0)
    nonzero = (A != 0) | np.eye(n, dtype=bool)
    pattern = sparsity_pattern(nonzero)
    assert pattern[2].max() + 1 < n // 2  # fewer evaluations: a real grouping
    th = A.ravel()
    for _ in range(3):
        x = rng.standard_normal(n)
        dense = integrators.fd_jacobian(_sparse_tanh, 0.0, x, theta=th)
        grouped = integrators.fd_jacobian(_sparse_tanh, 0.0, x, theta=th, pattern=pattern)
        # entries outside the pattern are exact zeros in the dense form, and
        # every entry is the same difference of the same two numbers
        assert not np.any(dense[~nonzero])
        np.testing.assert_array_equal(grouped, dense)


def test_python_and_compiled_calls_give_identical_jacobians():
    rng = np.random.default_rng(13)
    n = 12
    A = np.where(rng.random((n, n)) < 0.2, rng.standard_normal((n, n)), 0.0)
    pattern = sparsity_pattern((A != 0) | np.eye(n, dtype=bool))
    x, th = rng.standard_normal(n), A.ravel()
    in_compiled = _compiled_path(0.5, x, _NO_INPUT, th, *pattern)
    through_pointer = _compiled_path_with_pointer(_sparse_tanh, 0.5, x, _NO_INPUT, th, *pattern)
    from_python = (integrators.dense_fd_jacobian(_sparse_tanh, 0.5, x, _NO_INPUT, th),
                   integrators.grouped_fd_jacobian(_sparse_tanh, 0.5, x, _NO_INPUT, th, *pattern))
    checked = (integrators.fd_jacobian(_sparse_tanh, 0.5, list(x), theta=list(th)),
               integrators.fd_jacobian(_sparse_tanh, 0.5, x, theta=th, pattern=pattern))
    for a, b, c, d in zip(in_compiled, from_python, checked, through_pointer, strict=True):
        np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(a, c)
        np.testing.assert_array_equal(a, d)


@numba.njit
def _vdp_fd_jac(t, x, u, th):
    return integrators.dense_fd_jacobian(_vdp, t, x, u, th)


def test_bdf_differences_with_the_shared_jacobian():
    # BDF's own finite differences (grouped, dense pattern by default) and
    # the dense Jacobian bound as an "analytic" one must be the same
    # matrices, hence the same steps and the same solution, bit for bit
    kw = dict(rtol=1e-6, atol=1e-9)
    own = _compiled(_vdp, "BDF", 5.0, (0, 20), [2.0, 0.0], None, **kw)
    bound = _compiled(_vdp, "BDF", 5.0, (0, 20), [2.0, 0.0], None, jac=_vdp_fd_jac, **kw)
    assert own.success and own.njev >= 2
    assert (own.nfev, own.njev, own.nlu) == (bound.nfev, bound.njev, bound.nlu)
    np.testing.assert_array_equal(own.y, bound.y)


def test_fd_jacobian_checks_its_arguments():
    with pytest.raises(TypeError, match="evaluate must be a numba-compiled function"):
        integrators.fd_jacobian(lambda t, x, u, th: (x, u), 0.0, [1.0])
    with pytest.raises(ValueError, match="x must be a state vector"):
        integrators.fd_jacobian(_vdp, 0.0, np.ones((2, 1)), theta=[1.0])
    col_ptr, rows, group = dense_pattern(2)
    with pytest.raises(ValueError, match="pattern's rows must hold"):
        integrators.fd_jacobian(_vdp, 0.0, [1.0, 2.0], theta=[1.0],
                                pattern=(col_ptr, rows + 1, group))
    with pytest.raises(ValueError, match="pattern's col_ptr must be 3"):
        integrators.fd_jacobian(_vdp, 0.0, [1.0, 2.0], theta=[1.0], pattern=dense_pattern(3))
    with pytest.raises(ValueError, match="pattern's group must hold 2"):
        integrators.fd_jacobian(_vdp, 0.0, [1.0, 2.0], theta=[1.0],
                                pattern=(col_ptr, rows, group[:1]))
    with pytest.raises(ValueError, match="pattern's group must hold integers"):
        integrators.fd_jacobian(_vdp, 0.0, [1.0, 2.0], theta=[1.0],
                                pattern=(col_ptr, rows, group + 0.5))
    with pytest.raises(ValueError, match="pattern must be a tuple"):
        integrators.fd_jacobian(_vdp, 0.0, [1.0, 2.0], theta=[1.0], pattern=3)


def test_errors_name_what_is_wrong():
    with pytest.raises(ValueError, match="method must be one of"):
        compiled_method(_vdp, "LSODA")
    with pytest.raises(TypeError, match="evaluate must be a numba-compiled function"):
        compiled_method(lambda t, x, u, th: (x, u), "RK45")
    with pytest.raises(TypeError, match="jacobian must be a numba-compiled function"):
        compiled_method(_vdp, "BDF", jacobian=lambda t, x, u, th: None)
    with pytest.raises(TypeError, match="must be bound to a fused system"):
        CompiledBDF(lambda t, x: x, 0.0, [1.0], 1.0)
    cls = compiled_method(_vdp, "RK45", [1.0])
    with pytest.raises(ValueError, match="forward in time"):
        cls(None, 1.0, [2.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="max_step must be positive"):
        cls(None, 0.0, [2.0, 0.0], 1.0, max_step=-1.0)
    with pytest.raises(ValueError, match="first_step"):
        cls(None, 0.0, [2.0, 0.0], 1.0, first_step=1e-3)
    with pytest.raises(TypeError, match="unexpected solver options"):
        cls(None, 0.0, [2.0, 0.0], 1.0, dense=True)
    with pytest.raises(ValueError, match="atol must be non-negative"):
        cls(None, 0.0, [2.0, 0.0], 1.0, atol=-1.0)


def test_parameters_are_read_when_the_solver_starts():
    # a callable theta is read at construction (input_output_response
    # updates the fused system's parameters just before it integrates)
    current = {"mu": 1.0}
    cls = compiled_method(_vdp, "RK45", lambda: np.array([current["mu"]]))
    current["mu"] = 3.0
    got = solve_ivp(lambda t, x: None, (0, 5), [2.0, 0.0], method=cls, rtol=1e-8, atol=1e-10)
    ref = _scipy(_vdp, "RK45", 3.0, (0, 5), [2.0, 0.0], None, rtol=1e-8, atol=1e-10)
    np.testing.assert_allclose(got.y[:, -1], ref.y[:, -1], rtol=0, atol=1e-10)


@numba.njit
def _empty(t, x, u, th):
    return np.zeros(0), np.zeros(0)


@pytest.mark.parametrize("method", ["RK45", "BDF"])
def test_a_system_without_states_integrates_trivially(method):
    cls = compiled_method(_empty, method)
    got = solve_ivp(lambda t, x: None, (0, 1), np.zeros(0), method=cls, t_eval=[0.0, 0.5, 1.0])
    assert got.success and got.y.shape == (0, 3)


# -- limits: state bounds and budgets, checked in the compiled loops ----------------------


def _drive(solver):
    """Step a solver to its end; returns the accepted times."""
    times = [solver.t]
    while solver.status == "running":
        solver.step()
        times.append(solver.t)
    return np.array(times)


@pytest.mark.parametrize("method", ["RK45", "BDF"])
def test_a_state_bound_stops_at_the_first_accepted_step_beyond_it(method):
    # Van der Pol from (0.5, 0): x0 grows to the limit cycle's amplitude 2;
    # SciPy's accepted steps (the same steps) say where it first passes 1.5
    kw = dict(rtol=1e-6, atol=1e-9)
    ref = _scipy(_vdp, method, 1.0, (0, 20), [0.5, 0.0], None,
                 jac=_vdp_jac if method == "BDF" else None, **kw)
    first = int(np.argmax(np.abs(ref.y[0]) > 1.5))
    cls = compiled_method(_vdp, method, [1.0], jacobian=_vdp_jac if method == "BDF" else None)
    limits = IntegrationLimits(state_bound=np.array([1.5, np.inf]))
    solver = cls(None, 0.0, [0.5, 0.0], 20.0, limits=limits, **kw)
    with pytest.raises(IntegrationStopped) as info:
        _drive(solver)
    stop = info.value
    assert (stop.reason, stop.index, stop.bound) == ("bound", 0, 1.5)
    assert abs(stop.value) > 1.5
    # the same step to round-off (which shifts the step sizes by ~1e-8 here)
    np.testing.assert_allclose([stop.t, stop.value], [ref.t[first], ref.y[0, first]],
                               rtol=1e-6)


@pytest.mark.parametrize("method", ["RK45", "BDF"])
def test_the_evaluation_budget_counts_finite_difference_jacobians(method):
    cls = compiled_method(_vdp, method, [1.0])  # BDF: forward differences, dense
    free = cls(None, 0.0, [2.0, 0.0], 20.0, rtol=1e-6, atol=1e-9)
    _drive(free)
    # a dense 2 x 2 pattern is two groups: 1 + 2 evaluations per Jacobian
    per_jacobian = 3 if method == "BDF" else 0
    assert free.evaluations == free.nfev + per_jacobian * free.njev
    budget = free.evaluations // 2
    limited = cls(None, 0.0, [2.0, 0.0], 20.0, rtol=1e-6, atol=1e-9,
                  limits=IntegrationLimits(max_rhs_calls=budget))
    with pytest.raises(IntegrationStopped) as info:
        _drive(limited)
    stop = info.value
    assert stop.reason == "rhs_calls" and stop.limit == budget
    # stopped before the first step attempt past the budget: at most one
    # attempt's evaluations over (RK45: 6; BDF: a Jacobian and 2 x 4 Newton)
    assert budget <= stop.used <= budget + 12
    assert 0 < stop.t < 20.0


def test_returning_to_python_for_the_clock_changes_no_step(monkeypatch):
    cls = compiled_method(_vdp, "BDF", [1.0], jacobian=_vdp_jac)
    steady = cls(None, 0.0, [2.0, 0.0], 20.0, rtol=1e-6, atol=1e-9)
    steady_calls = _drive(steady).size - 1
    monkeypatch.setattr(integrators.solvers, "PAUSE_EVALUATIONS", 5)
    paused = cls(None, 0.0, [2.0, 0.0], 20.0, rtol=1e-6, atol=1e-9)
    paused_calls = _drive(paused).size - 1
    # each call now returns after a step or two instead of up to 256 steps
    assert paused_calls > 10 * steady_calls
    assert (paused.nfev, paused.njev, paused.nlu) == (steady.nfev, steady.njev, steady.nlu)
    np.testing.assert_array_equal(paused.y, steady.y)


def test_the_wall_time_budget_is_checked_between_compiled_calls():
    cls = compiled_method(_vdp, "RK45", [1.0])
    solver = cls(None, 0.0, [2.0, 0.0], 1e4, rtol=1e-10, atol=1e-12,
                 limits=IntegrationLimits(max_wall_time=1e-9))
    with pytest.raises(IntegrationStopped, match="wall_time budget exhausted") as info:
        _drive(solver)
    assert info.value.used > 1e-9 and info.value.t < 1e4


def test_limits_are_validated():
    with pytest.raises(ValueError, match="state_bound must be positive"):
        IntegrationLimits(state_bound=np.array([1.0, 0.0]))
    with pytest.raises(ValueError, match="max_rhs_calls must be a positive integer"):
        IntegrationLimits(max_rhs_calls=0)
    with pytest.raises(ValueError, match="max_wall_time must be positive"):
        IntegrationLimits(max_wall_time=-1.0)
    cls = compiled_method(_vdp, "RK45", [1.0])
    with pytest.raises(ValueError, match="state_bound must have 2 entries"):
        cls(None, 0.0, [2.0, 0.0], 1.0, limits=IntegrationLimits(state_bound=np.ones(3)))
    with pytest.raises(TypeError, match="limits must be IntegrationLimits"):
        cls(None, 0.0, [2.0, 0.0], 1.0, limits={"max_rhs_calls": 10})


# -- numba's disk cache: keyed by every module of the package -----------------------------

_CACHE_SCRIPT = """
import json, sys
import numba, numpy as np
import integrators

@numba.njit
def rotation(t, x, u, th):
    return np.array([th[0] * x[1], -th[0] * x[0]]), np.zeros(0)

jac = integrators.fd_jacobian(rotation, 0.0, [1.0, 2.0], theta=[3.0])
stats = [integrators.dense_fd_jacobian.stats, integrators.grouped_fd_jacobian.stats]
print(json.dumps({
    "enabled": integrators.disk_cache_enabled(),
    "hits": [sum(s.cache_hits.values()) for s in stats],
    "misses": [sum(s.cache_misses.values()) for s in stats],
    "jac": jac.tolist(),
}))
"""


@pytest.mark.slow
def test_an_edit_to_any_module_of_the_package_invalidates_its_disk_cache(tmp_path):
    # numba checks a cached function against its own file only; the
    # Jacobians live in jacobian.py, and an edit to linalg.py (which they do
    # not call) must still recompile them, as it must the BDF loop that
    # compiles linalg's functions into itself.  The package is copied, so
    # that its files can be edited; it imports only its own modules.
    import shutil
    import subprocess
    import sys

    package = tmp_path / "integrators"
    shutil.copytree(integrators.PACKAGE_DIR, package, ignore=shutil.ignore_patterns("__pycache__"))
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"), NUMBA_OPT="1",
               PYTHONPATH=str(tmp_path))

    def run() -> dict:
        done = subprocess.run([sys.executable, "-c", _CACHE_SCRIPT], env=env, cwd=tmp_path,
                              capture_output=True, text=True, check=False, timeout=300)
        assert done.returncode == 0, done.stderr
        return json.loads(done.stdout.strip().splitlines()[-1])

    first, second = run(), run()
    assert first["enabled"]
    assert first["misses"] == [1, 1] and first["hits"] == [0, 0]
    assert second["hits"] == [1, 1] and second["misses"] == [0, 0]
    with open(package / "linalg.py", "a") as f:
        f.write("\n# an edit\n")
    third = run()
    assert third["misses"] == [1, 1] and third["hits"] == [0, 0]
    np.testing.assert_array_equal(third["jac"], first["jac"])
    np.testing.assert_allclose(first["jac"], [[0.0, 3.0], [-3.0, 0.0]], rtol=0, atol=1e-7)
