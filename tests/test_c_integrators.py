"""The C integrators (fjctl/ccore/runtime) against SciPy's RK45 and BDF.

The C sources repeat SciPy's algorithms statement for statement, so two
comparisons are made on each problem, whose right-hand side is written
twice, in C and in numpy, with the same operations in the same order:

* against SciPy with its reductions taken in index order (fixture
  ``index_order_scipy``): SciPy's own step logic, with the few
  ``np.dot``/``np.sum``/LAPACK/``np.linalg.norm`` calls replaced by sums in
  index order and with powers of arrays taken element by element with the C
  library's ``pow`` (numpy may use a vectorised ``pow`` that rounds
  differently).  The arithmetic is then the C code's, operation by
  operation, and the step sequences must agree to the last bits;
* against stock SciPy, whose BLAS kernels sum in another order (with fused
  multiply-adds): the same step decisions (numbers of steps, evaluations,
  Jacobians and LU factorisations), with step times that differ by
  round-off amplified by the error estimates, a difference of nearly equal
  numbers; trajectories agree to round-off.

For BDF, SciPy is given a Jacobian computed with the C code's
forward-difference rule (fjctl's, :mod:`fjctl.integrators.jacobian`), so
that both differentiate alike.  Accuracy is checked against reference
solutions computed at ``rtol=1e-12``, and every stop status is exercised.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
import types
from typing import Any

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.integrate._ivp import bdf as scipy_bdf
from scipy.integrate._ivp import common as scipy_common
from scipy.integrate._ivp import rk as scipy_rk

from fjctl.ccore import CompilerError, build_library, find_compiler
from fjctl.ccore.integrate import CDEF, METHODS, STATUS, integrator_source, runtime_text, solve
from fjctl.ccore.run import sparsity_pattern

# ---------------------------------------------------------------------------
# Test problems, in C and in numpy (the same operations in the same order)

C_PROBLEMS = r"""
/* x0' = -x0 + 2 x1, x1' = -2 x0 - x1, x2' = -x2 / 2 */
void fjt_linear(void *ctx, double t, const double *x, double *dx)
{
    (void)ctx; (void)t;
    dx[0] = -x[0] + 2 * x[1];
    dx[1] = -2 * x[0] - x[1];
    dx[2] = -0.5 * x[2];
}

/* van der Pol, ctx -> mu */
void fjt_vdp(void *ctx, double t, const double *x, double *dx)
{
    double mu = *(const double *)ctx;
    (void)t;
    dx[0] = x[1];
    dx[1] = mu * (1 - x[0] * x[0]) * x[1] - x[0];
}

void fjt_vdp_jac(void *ctx, double t, const double *x, double *jac)
{
    double mu = *(const double *)ctx;
    (void)t;
    jac[0] = 0.0;
    jac[1] = 1.0;
    jac[2] = -2 * mu * x[0] * x[1] - 1;
    jac[3] = mu * (1 - x[0] * x[0]);
}

/* Robertson's chemical kinetics */
void fjt_robertson(void *ctx, double t, const double *y, double *dy)
{
    (void)ctx; (void)t;
    dy[0] = -0.04 * y[0] + 1e4 * y[1] * y[2];
    dy[1] = 0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] * y[1];
    dy[2] = 3e7 * y[1] * y[1];
}

/* harmonic oscillator, state (v, x): x = sin t from v(0) = 1, x(0) = 0 */
void fjt_oscillator(void *ctx, double t, const double *y, double *dy)
{
    (void)ctx; (void)t;
    dy[0] = -y[1];
    dy[1] = y[0];
}

/* decay, whose second derivative is NaN after t = *ctx */
void fjt_nan_after(void *ctx, double t, const double *y, double *dy)
{
    double t_nan = *(const double *)ctx;
    dy[0] = -y[0];
    dy[1] = t > t_nan ? NAN : -y[1];
}

/* x' = x^2: x = 1 / (1 - t) from x(0) = 1, infinite at t = 1 */
void fjt_blow_up(void *ctx, double t, const double *y, double *dy)
{
    (void)ctx; (void)t;
    dy[0] = y[0] * y[0];
}

/* a tridiagonal reaction-diffusion chain of FJT_CHAIN states, ctx -> k */
#define FJT_CHAIN 8
void fjt_chain(void *ctx, double t, const double *x, double *dx)
{
    double k = *(const double *)ctx;
    int i;
    (void)t;
    for (i = 0; i < FJT_CHAIN; i++) {
        double left = i > 0 ? x[i - 1] : 0.0, right = i < FJT_CHAIN - 1 ? x[i + 1] : 0.0;
        dx[i] = k * (left - 2 * x[i] + right) - x[i] * x[i] * x[i];
    }
}
"""

_C_FUNCTIONS = ("fjt_linear", "fjt_vdp", "fjt_vdp_jac", "fjt_robertson", "fjt_oscillator",
                "fjt_nan_after", "fjt_blow_up", "fjt_chain")
_CDEF = CDEF + "".join(
    f"void {name}(void *ctx, double t, const double *x, double *dx);\n" for name in _C_FUNCTIONS
)
CHAIN = 8


def np_linear(t, x):
    return np.array([-x[0] + 2 * x[1], -2 * x[0] - x[1], -0.5 * x[2]])


def linear_exact(t, x0):
    t = np.asarray(t, dtype=float)
    e, c, s = np.exp(-t), np.cos(2 * t), np.sin(2 * t)
    return np.array([e * (c * x0[0] + s * x0[1]), e * (-s * x0[0] + c * x0[1]),
                     np.exp(-0.5 * t) * x0[2]])


def np_vdp(mu):
    def f(t, x):
        return np.array([x[1], mu * (1 - x[0] * x[0]) * x[1] - x[0]])
    return f


def np_vdp_jac(mu):
    def jac(t, x):
        return np.array([[0.0, 1.0], [-2 * mu * x[0] * x[1] - 1, mu * (1 - x[0] * x[0])]])
    return jac


def np_robertson(t, y):
    return np.array([
        -0.04 * y[0] + 1e4 * y[1] * y[2],
        0.04 * y[0] - 1e4 * y[1] * y[2] - 3e7 * y[1] * y[1],
        3e7 * y[1] * y[1],
    ])


def np_oscillator(t, y):
    return np.array([-y[1], y[0]])


def np_chain(k):
    def f(t, x):
        n = x.size
        out = np.empty(n)
        for i in range(n):
            left = x[i - 1] if i > 0 else 0.0
            right = x[i + 1] if i < n - 1 else 0.0
            out[i] = k * (left - 2 * x[i] + right) - x[i] * x[i] * x[i]
        return out
    return f


def fd_jacobian(fun):
    """The C code's forward differences (fjctl's rule) of ``fun``, in numpy."""
    def jac(t, x):
        x = np.asarray(x, dtype=float)
        f0 = fun(t, x)
        out = np.empty((x.size, x.size))
        xp = x.copy()
        for j in range(x.size):
            h = 2.0**-26 * max(abs(x[j]), 1.0)  # sqrt(eps) max(|x_j|, 1)
            h = (x[j] + h) - x[j]
            xp[j] = x[j] + h
            out[:, j] = (fun(t, xp) - f0) / h
            xp[j] = x[j]
        return out
    return jac


# (name, C function, numpy function, t_span, y0, mu/k in ctx or None, rtol, atol)
PROBLEMS: dict[str, tuple[Any, ...]] = {
    "linear": ("fjt_linear", np_linear, (0.0, 5.0), [1.0, -0.5, 2.0], None, 1e-8, 1e-10),
    "vdp1": ("fjt_vdp", np_vdp(1.0), (0.0, 20.0), [2.0, 0.0], 1.0, 1e-6, 1e-8),
    "vdp1000": ("fjt_vdp", np_vdp(1000.0), (0.0, 3000.0), [2.0, 0.0], 1000.0, 1e-6, 1e-8),
    "robertson": ("fjt_robertson", np_robertson, (0.0, 1e4), [1.0, 0.0, 0.0], None, 1e-6,
                  1e-10),
    "oscillator": ("fjt_oscillator", np_oscillator, (0.0, 10.0), [1.0, 0.0], None, 1e-7, 1e-9),
}
#: RK45's problems
NON_STIFF = ["linear", "vdp1", "oscillator"]
#: BDF's problems: the stiff ones, and the linear system with its exact solution
STIFF = ["linear", "vdp1", "vdp1000", "robertson"]


@pytest.fixture(scope="module")
def library():
    if find_compiler() is None:
        pytest.skip("no C compiler")
    return build_library(integrator_source() + C_PROBLEMS, _CDEF, name="test-c-integrators")


def _ctx(library, value):
    return None if value is None else library.ffi.new("double *", value)


def _c_solve(library, method, problem, t_eval=(), **kw):
    cname, _, span, y0, param, rtol, atol = PROBLEMS[problem]
    ctx = _ctx(library, param)
    options = dict(rtol=rtol, atol=atol, record_steps=200_000)
    options.update(kw)
    return solve(library, method, getattr(library.lib, cname), span, y0, t_eval, ctx=ctx,
                 **options)


def _scipy_solve(method, problem, t_eval=None, jac=None, **kw):
    _, fun, span, y0, _, rtol, atol = PROBLEMS[problem]
    options: dict[str, Any] = dict(rtol=rtol, atol=atol)
    if method == "BDF":
        options["jac"] = fd_jacobian(fun) if jac is None else jac
    options.update(kw)
    return solve_ivp(fun, span, y0, method=method, t_eval=t_eval, **options)


def _t_eval(problem, count=201):
    span = PROBLEMS[problem][2]
    return np.linspace(span[0], span[1], count)


# ---------------------------------------------------------------------------
# SciPy with its reductions in index order


def _index_dot(mt, v):
    """``mt @ v`` for ``mt`` of shape (n, s): the s products added in index order."""
    out = np.zeros(mt.shape[0])
    for j in range(mt.shape[1]):
        out = out + mt[:, j] * v[j]
    return out


def _index_matmul(a, b):
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if b.ndim == 1:
        return _index_dot(a, b)
    return np.stack([_index_dot(a, b[:, j]) for j in range(b.shape[1])], axis=1)


def _index_norm(x):
    acc = 0.0
    for v in np.ravel(x):
        acc += float(v) * float(v)
    return np.sqrt(acc) / x.size**0.5


def _index_sum(a, axis=None):
    assert axis == 0
    out = np.zeros(a.shape[1:])
    for row in a:
        out = out + row
    return out


def _rk_step(fun, t, y, f, h, A, B, C, K):
    K[0] = f
    for s, (a, c) in enumerate(zip(A[1:], C[1:], strict=True), start=1):
        K[s] = fun(t + c * h, y + _index_dot(K[:s].T, a[:s]) * h)
    y_new = y + h * _index_dot(K[:-1].T, B)
    f_new = fun(t + h, y_new)
    K[-1] = f_new
    return y_new, f_new


def _rk_error(self, K, h):
    return _index_dot(K.T, self.E) * h


def _rk_dense(self):
    q = np.stack([_index_dot(self.K.T, self.P[:, j]) for j in range(self.P.shape[1])], axis=1)
    return scipy_rk.RkDenseOutput(self.t_old, self.t, self.y_old, q)


def _rk_dense_call(self, t):
    x = (t - self.t_old) / self.h
    p = np.cumprod(np.tile(x, (self.order + 1, 1)), axis=0)
    return self.h * _index_matmul(self.Q, p) + self.y_old[:, None]


def _lu_factor(a, overwrite_a=False):
    """LU with partial pivoting, as the C code: rows scaled by the pivot's reciprocal."""
    a = np.array(a, dtype=float)
    n = a.shape[0]
    piv = np.zeros(n, dtype=int)
    for c in range(n):
        p = c + int(np.argmax(np.abs(a[c:, c])))
        piv[c] = p
        if p != c:
            a[[c, p]] = a[[p, c]]
        if a[c, c] == 0.0:
            continue
        a[c + 1:, c] *= 1.0 / a[c, c]
        for r in range(c + 1, n):
            if a[r, c] != 0.0:
                a[r, c + 1:] -= a[r, c] * a[c, c + 1:]
    return a, piv


def _lu_solve(lu_piv, b, overwrite_b=False):
    lu, piv = lu_piv
    b = np.array(b, dtype=float)
    n = b.size
    for c in range(n):
        b[[c, piv[c]]] = b[[piv[c], c]]
    for i in range(1, n):
        acc = b[i]
        for j in range(i):
            acc -= lu[i, j] * b[j]
        b[i] = acc
    for i in range(n - 1, -1, -1):
        acc = b[i]
        for j in range(i + 1, n):
            acc -= lu[i, j] * b[j]
        b[i] = acc / lu[i, i]
    return b


def _change_d(D, order, factor):
    ru = _index_matmul(scipy_bdf.compute_R(order, factor), scipy_bdf.compute_R(order, 1))
    D[:order + 1] = _index_matmul(ru.T, D[:order + 1])


class _IndexOrderNumpy(types.ModuleType):
    """numpy, as scipy's bdf module sees it, with index-order ``dot`` and ``sum``.

    ``arange`` returns Python integers, so that the powers of the arrays
    built from it (the order-selection factors) are Python's, the C
    library's ``pow``.
    """

    dot = staticmethod(_index_matmul)
    sum = staticmethod(_index_sum)

    @staticmethod
    def arange(*args):
        return np.arange(*args).astype(object)

    def __getattr__(self, name):
        return getattr(np, name)


@pytest.fixture
def index_order_scipy(monkeypatch):
    """SciPy's RK45 and BDF with their reductions in index order (module docstring)."""
    monkeypatch.setattr(scipy_common, "norm", _index_norm)
    monkeypatch.setattr(scipy_rk, "norm", _index_norm)
    monkeypatch.setattr(scipy_rk, "rk_step", _rk_step)
    monkeypatch.setattr(scipy_rk.RK45, "_estimate_error", _rk_error)
    monkeypatch.setattr(scipy_rk.RK45, "_dense_output_impl", _rk_dense)
    monkeypatch.setattr(scipy_rk.RkDenseOutput, "_call_impl", _rk_dense_call)
    monkeypatch.setattr(scipy_bdf, "np", _IndexOrderNumpy("numpy"))
    monkeypatch.setattr(scipy_bdf, "norm", _index_norm)
    monkeypatch.setattr(scipy_bdf, "lu_factor", _lu_factor)
    monkeypatch.setattr(scipy_bdf, "lu_solve", _lu_solve)
    monkeypatch.setattr(scipy_bdf, "change_D", _change_d)


# ---------------------------------------------------------------------------
# Compilation


def _compile(source, tmp_path, name, flags):
    compiler = find_compiler()
    if compiler is None:
        pytest.skip("no C compiler")
    path = tmp_path / f"{name}.c"
    path.write_text(source)
    compiler.build(path, tmp_path / f"{name}.so", tuple(flags))
    return tmp_path / f"{name}.so"


@pytest.mark.parametrize("methods", [("RK45",), ("BDF",), ("RK45", "BDF")])
def test_sources_compile_without_warnings(tmp_path, methods):
    flags = ("-Wall", "-Wextra", "-Wpedantic", "-Werror", "-Wshadow", "-Wmissing-prototypes",
             "-Wstrict-prototypes", "-Wdouble-promotion", "-Wundef")
    lib = _compile(integrator_source(*methods), tmp_path, "runtime", flags)
    nm = shutil.which("nm")
    if nm is None:
        return
    listed = subprocess.run([nm, "-g", "--defined-only", str(lib)], capture_output=True,
                            text=True, check=True).stdout.split()
    exported = {w for w in listed if w.startswith("fj")}
    expected = {"fj_rk45_solve", "fj_rk45_work_size"} if "RK45" in methods else set()
    if "BDF" in methods:
        expected |= {"fj_bdf_solve", "fj_bdf_work_size", "fj_fd_jacobian",
                     "fj_fd_jacobian_work_size"}
    # the public surface only: every helper is static
    assert exported == expected


def test_source_is_the_header_once_then_each_integrator():
    both = integrator_source()
    assert both.count("#define FJ_IVP_H") == 1
    assert '#include "fj_ivp.h"' not in both
    assert runtime_text("rk45.c").split('#include "fj_ivp.h"\n', 1)[1] in both
    assert integrator_source("BDF", "BDF") == integrator_source("BDF")
    assert set(METHODS) == {"RK45", "BDF"}
    with pytest.raises(ValueError, match="no C integrator"):
        integrator_source("Radau")


def _declarations(text):
    """C declarations of ``text``: comments and directives dropped, whitespace collapsed."""
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.DOTALL)
    text = re.sub(r"^#.*$", " ", text, flags=re.MULTILINE)
    return {" ".join(part.split()) for part in text.split(";") if part.strip()}


def test_cdef_declares_what_the_header_declares():
    header = runtime_text("fj_ivp.h")
    cdef = _declarations(CDEF)
    public = header[header.index("/* The public functions"):header.index("#define FJ_EPS")]
    prototypes = _declarations(public)
    assert len(prototypes) == 6 and prototypes <= cdef
    for name in ("fj_ivp_options", "fj_ivp_stats"):
        struct = re.search(rf"typedef struct {name} \{{.*?\}} {name};", header, re.DOTALL)
        assert struct is not None
        assert _declarations(struct.group(0)) <= cdef, name
    for name in ("fj_rhs_fn", "fj_jac_fn"):
        typedef = re.search(rf"typedef void \(\*{name}\)[^;]*;", header)
        assert typedef is not None and _declarations(typedef.group(0)) <= cdef
    codes = dict(re.findall(r"#define (FJ_IVP_[A-Z_]+) (\d+)", header))
    assert {int(v): k for k, v in codes.items()} == {
        code: "FJ_IVP_" + text.upper() for code, text in STATUS.items()}
    assert all(f"#define {k} {v}" in CDEF for k, v in codes.items())


def test_the_runtime_uses_only_the_allowed_headers():
    for name in ("fj_ivp.h", "rk45.c", "bdf.c"):
        includes = [line.split()[1] for line in runtime_text(name).splitlines()
                    if line.startswith("#include")]
        assert set(includes) <= {"<math.h>", "<stddef.h>", "<string.h>", '"fj_ivp.h"'}, name


# ---------------------------------------------------------------------------
# RK45


@pytest.mark.parametrize("problem", NON_STIFF)
@pytest.mark.parametrize("rtol", [1e-3, None, 1e-10])
def test_rk45_takes_scipys_steps_to_the_last_bit(library, index_order_scipy, problem, rtol):
    kw = {} if rtol is None else {"rtol": rtol}
    t_eval = _t_eval(problem)
    ref_steps = _scipy_solve("RK45", problem, **kw)
    ref = _scipy_solve("RK45", problem, t_eval=t_eval, **kw)
    got = _c_solve(library, "RK45", problem, t_eval, **kw)
    assert got.status == "success" and ref.success
    assert got.stats["n_steps"] == ref_steps.t.size - 1
    assert got.stats["n_rhs"] == ref.nfev
    np.testing.assert_allclose(got.step_times, ref_steps.t[1:], rtol=1e-12, atol=0)
    np.testing.assert_allclose(got.y, ref.y, rtol=1e-12, atol=1e-300)
    assert got.n_eval == t_eval.size and got.t == PROBLEMS[problem][2][1]


@pytest.mark.parametrize("problem", NON_STIFF)
@pytest.mark.parametrize("rtol", [1e-3, None, 1e-10])
def test_rk45_takes_stock_scipys_steps(library, problem, rtol):
    kw = {} if rtol is None else {"rtol": rtol}
    t_eval = _t_eval(problem)
    ref_steps = _scipy_solve("RK45", problem, **kw)
    ref = _scipy_solve("RK45", problem, t_eval=t_eval, **kw)
    got = _c_solve(library, "RK45", problem, t_eval, **kw)
    assert got.stats["n_steps"] == ref_steps.t.size - 1
    assert got.stats["n_rhs"] == ref.nfev
    # a last-bit difference in a stage moves the error estimate (a sum of
    # nearly cancelling terms) by many ulps, and the next step size with
    # it: step times agree to round-off so amplified, and the states at
    # t_eval, which lie inside steps of slightly other lengths, to a small
    # fraction of the tolerance
    np.testing.assert_allclose(got.step_times, ref_steps.t[1:], rtol=1e-6, atol=0)
    rtol = PROBLEMS[problem][5] if rtol is None else rtol
    atol = PROBLEMS[problem][6]
    assert np.all(np.abs(got.y - ref.y) <= 1e-2 * (atol + rtol * np.abs(ref.y)))


def test_rk45_is_as_accurate_as_scipy_on_the_linear_system(library):
    t_eval = _t_eval("linear")
    exact = linear_exact(t_eval, PROBLEMS["linear"][3])
    got = _c_solve(library, "RK45", "linear", t_eval)
    ref = _scipy_solve("RK45", "linear", t_eval=t_eval)
    err_got, err_ref = np.abs(got.y - exact).max(), np.abs(ref.y - exact).max()
    assert err_got <= 1.01 * err_ref
    assert err_got < 100 * PROBLEMS["linear"][5]


def test_rk45_is_as_accurate_as_scipy_on_van_der_pol(library):
    t_eval = _t_eval("vdp1")
    exact = _scipy_solve("DOP853", "vdp1", t_eval=t_eval, rtol=1e-12, atol=1e-12)
    got = _c_solve(library, "RK45", "vdp1", t_eval)
    ref = _scipy_solve("RK45", "vdp1", t_eval=t_eval)
    err_got, err_ref = np.abs(got.y - exact.y).max(), np.abs(ref.y - exact.y).max()
    assert err_got <= 1.01 * err_ref


def test_rk45_max_step_is_respected_as_scipys(library, index_order_scipy):
    ref = _scipy_solve("RK45", "oscillator", max_step=0.05)
    got = _c_solve(library, "RK45", "oscillator", max_step=0.05)
    assert got.stats["n_steps"] == ref.t.size - 1
    np.testing.assert_allclose(got.step_times, ref.t[1:], rtol=1e-12, atol=0)
    assert np.diff(np.r_[0.0, got.step_times]).max() <= 0.05 * (1 + 1e-12)


# ---------------------------------------------------------------------------
# BDF


@pytest.mark.parametrize("problem", STIFF)
def test_bdf_takes_scipys_steps_to_the_last_bit(library, index_order_scipy, problem):
    t_eval = _t_eval(problem)
    ref_steps = _scipy_solve("BDF", problem)
    ref = _scipy_solve("BDF", problem, t_eval=t_eval)
    got = _c_solve(library, "BDF", problem, t_eval)
    assert got.status == "success" and ref.success
    assert got.stats["n_steps"] == ref_steps.t.size - 1
    assert (got.stats["n_rhs"], got.stats["n_jac"], got.stats["n_lu"]) == (
        ref.nfev, ref.njev, ref.nlu)
    np.testing.assert_allclose(got.step_times, ref_steps.t[1:], rtol=1e-12, atol=0)
    np.testing.assert_allclose(got.y, ref.y, rtol=1e-12, atol=1e-300)
    # each forward-difference Jacobian costs 1 + n calls
    assert got.stats["n_jac_rhs"] == got.stats["n_jac"] * (1 + len(PROBLEMS[problem][3]))


@pytest.mark.parametrize("problem", STIFF)
def test_bdf_takes_stock_scipys_steps(library, problem):
    t_eval = _t_eval(problem)
    ref_steps = _scipy_solve("BDF", problem)
    ref = _scipy_solve("BDF", problem, t_eval=t_eval)
    got = _c_solve(library, "BDF", problem, t_eval)
    # LAPACK's LU and BLAS's sums round otherwise, but every step decision
    # is the same: counts equal, step times and states apart by round-off
    # (amplified on the stiff fast transitions, far below the tolerance)
    assert got.stats["n_steps"] == ref_steps.t.size - 1
    assert (got.stats["n_rhs"], got.stats["n_jac"], got.stats["n_lu"]) == (
        ref.nfev, ref.njev, ref.nlu)
    np.testing.assert_allclose(got.step_times, ref_steps.t[1:], rtol=1e-4, atol=0)
    rtol, atol = PROBLEMS[problem][5:7]
    assert np.all(np.abs(got.y - ref.y) <= 0.1 * (atol + rtol * np.abs(ref.y)))


def test_bdf_with_the_analytic_jacobian_takes_scipys_steps(library, index_order_scipy):
    t_eval = _t_eval("vdp1000")
    ref = _scipy_solve("BDF", "vdp1000", t_eval=t_eval, jac=np_vdp_jac(1000.0))
    got = _c_solve(library, "BDF", "vdp1000", t_eval, jac=library.lib.fjt_vdp_jac)
    assert (got.stats["n_rhs"], got.stats["n_jac"], got.stats["n_lu"]) == (
        ref.nfev, ref.njev, ref.nlu)
    assert got.stats["n_jac_rhs"] == 0
    np.testing.assert_allclose(got.y, ref.y, rtol=1e-12, atol=1e-300)


def _reference(problem, t_eval):
    _, fun, span, y0, param, _, _ = PROBLEMS[problem]
    if problem == "linear":
        return linear_exact(t_eval, y0)
    jac = np_vdp_jac(param) if problem.startswith("vdp") else None
    ref = solve_ivp(fun, span, y0, method="LSODA", t_eval=t_eval, jac=jac, rtol=1e-12,
                    atol=1e-14 if problem == "robertson" else 1e-12)
    assert ref.success
    return ref.y


@pytest.mark.parametrize("problem", STIFF)
def test_bdf_is_as_accurate_as_scipy(library, problem):
    t_eval = _t_eval(problem, 101)
    exact = _reference(problem, t_eval)
    got = _c_solve(library, "BDF", problem, t_eval)
    ref = _scipy_solve("BDF", problem, t_eval=t_eval)
    _, fun, span, y0, _, rtol, atol = PROBLEMS[problem]
    # SciPy with its own Jacobian (num_jac's adaptive steps): other step
    # sequences, the same accuracy
    own = solve_ivp(fun, span, y0, method="BDF", t_eval=t_eval, rtol=rtol, atol=atol)
    assert got.status == "success" and ref.success and own.success
    err_got = np.abs(got.y - exact).max()
    err_ref, err_own = np.abs(ref.y - exact).max(), np.abs(own.y - exact).max()
    assert err_got <= 1.01 * err_ref + 1e-12
    assert err_got <= 1.5 * err_own + 1e-12
    assert err_got < 1e3 * rtol * np.abs(exact).max()


def test_bdf_solves_robertson_to_its_conservation_law(library):
    t_eval = np.geomspace(1e-3, 1e4, 50)
    got = _c_solve(library, "BDF", "robertson", t_eval)
    assert got.status == "success"
    np.testing.assert_allclose(got.y.sum(axis=0), 1.0, rtol=0, atol=1e-8)


def test_grouped_differences_take_the_dense_ones_steps(library):
    # tridiagonal: three groups instead of eight columns, the same entries
    nonzero = np.eye(CHAIN, dtype=bool) | np.eye(CHAIN, k=1, dtype=bool) | np.eye(
        CHAIN, k=-1, dtype=bool)
    pattern = sparsity_pattern(nonzero)
    assert pattern[2].max() + 1 == 3
    ctx = library.ffi.new("double *", 400.0)
    y0 = np.linspace(1.0, -1.0, CHAIN)
    kw = dict(ctx=ctx, rtol=1e-6, atol=1e-9, record_steps=10_000)
    t_eval = np.linspace(0, 2, 21)
    dense = solve(library, "BDF", library.lib.fjt_chain, (0, 2), y0, t_eval, **kw)
    grouped = solve(library, "BDF", library.lib.fjt_chain, (0, 2), y0, t_eval, pattern=pattern,
                    **kw)
    assert dense.status == grouped.status == "success"
    np.testing.assert_array_equal(grouped.y, dense.y)
    np.testing.assert_array_equal(grouped.step_times, dense.step_times)
    assert grouped.stats["n_jac"] == dense.stats["n_jac"]
    assert grouped.stats["n_jac_rhs"] == 4 * grouped.stats["n_jac"]
    assert dense.stats["n_jac_rhs"] == (1 + CHAIN) * dense.stats["n_jac"]
    ref = solve_ivp(np_chain(400.0), (0, 2), y0, method="BDF", t_eval=t_eval, rtol=1e-6,
                    atol=1e-9, jac=fd_jacobian(np_chain(400.0)))
    assert (dense.stats["n_rhs"], dense.stats["n_lu"]) == (ref.nfev, ref.nlu)


def test_fd_jacobian_is_the_numpy_rule_to_the_last_bit(library):
    ffi, lib = library.ffi, library.lib
    ctx = ffi.new("double *", 3.0)
    for x in ([2.0, -0.3], [1e-9, 7.5e5], [0.0, 0.0]):
        xa = np.array(x)
        jac = np.empty((2, 2))
        work = np.empty(lib.fj_fd_jacobian_work_size(2))
        calls = lib.fj_fd_jacobian(
            lib.fjt_vdp, ctx, 2, 0.0, ffi.cast("double *", ffi.from_buffer(xa)), ffi.NULL,
            ffi.NULL, ffi.NULL, ffi.cast("double *", ffi.from_buffer(jac)),
            ffi.cast("double *", ffi.from_buffer(work)))
        assert calls == 3
        np.testing.assert_array_equal(jac, fd_jacobian(np_vdp(3.0))(0.0, xa))
        if abs(xa).max() < 10:  # truncation error ~ h |f''| small
            np.testing.assert_allclose(jac, np_vdp_jac(3.0)(0.0, xa), rtol=0, atol=1e-6)


# ---------------------------------------------------------------------------
# Stops

METHOD_NAMES = list(METHODS)


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_a_state_crossing_its_bound_stops_within_one_step(library, method):
    t_eval = np.linspace(0, 10, 1001)
    bound = [np.inf, 0.8]
    got = _c_solve(library, method, "oscillator", t_eval, bound=bound)
    crossing = math.asin(0.8)  # x = sin t
    assert got.status == "out_of_bounds"
    assert got.index == 1
    assert got.t_last < crossing <= got.t
    assert got.t == got.step_times[-1] and got.t_last == got.step_times[-2]
    assert abs(got.value) > 0.8 >= abs(got.last_value)
    np.testing.assert_allclose(got.value, math.sin(got.t), rtol=1e-5)
    # the points written are those up to the last state inside the bound
    assert got.n_eval == np.searchsorted(t_eval, got.t_last, side="right")
    np.testing.assert_allclose(got.y[1, :got.n_eval], np.sin(t_eval[:got.n_eval]), atol=1e-5)
    assert np.all(np.isnan(got.y[:, got.n_eval:]))


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_a_state_outside_its_bound_at_the_start_stops_at_once(library, method):
    got = _c_solve(library, method, "oscillator", [0.0, 1.0], bound=[0.5, np.inf])
    assert (got.status, got.index, got.t, got.stats["n_rhs"]) == ("out_of_bounds", 0, 0.0, 0)


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_a_nan_right_hand_side_reports_a_non_finite_state(library, method):
    ffi, lib = library.ffi, library.lib
    t_nan = ffi.new("double *", 1.0)
    got = solve(library, method, lib.fjt_nan_after, (0, 3), [1.0, 2.0], np.linspace(0, 3, 7),
                ctx=t_nan, rtol=1e-6, atol=1e-9)
    assert got.status == "non_finite"
    assert got.index == 1
    assert got.t == got.t_last <= 1.0
    if method == "RK45":
        # SciPy rejects the steps past t = 1 until the step is too small
        assert 1.0 - 1e-9 < got.t
    else:
        # SciPy's BDF refreshes the Jacobian past t = 1, where it is NaN, and
        # keeps it while it halves the step: it stops before t = 1
        assert 0.5 < got.t
    np.testing.assert_allclose(got.last_value, 2.0 * math.exp(-got.t), rtol=1e-5)
    assert got.n_eval == np.searchsorted(np.linspace(0, 3, 7), got.t, side="right")


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_a_non_finite_start_is_reported(library, method):
    ffi, lib = library.ffi, library.lib
    t_nan = ffi.new("double *", -1.0)
    got = solve(library, method, lib.fjt_nan_after, (0, 3), [1.0, 2.0], [], ctx=t_nan)
    assert (got.status, got.index, got.last_value, got.t) == ("non_finite", 1, 2.0, 0.0)


@pytest.mark.parametrize("method", METHOD_NAMES)
@pytest.mark.parametrize("budget", [1, 2, 100, 503])
def test_the_rhs_budget_stops_at_the_budget(library, method, budget):
    t_eval = _t_eval("vdp1", 2001)
    got = _c_solve(library, method, "vdp1", t_eval, max_rhs=budget)
    spent = got.stats["n_rhs"] + got.stats["n_jac_rhs"]
    assert got.status == "budget"
    assert spent <= budget
    # RK45 spends six calls per attempt; BDF checks before each call and
    # each Jacobian (1 + n calls)
    assert spent > budget - (6 if method == "RK45" else 3)
    assert got.t == got.t_last == (got.step_times[-1] if got.stats["n_steps"] else 0.0)
    assert got.n_eval == np.searchsorted(t_eval, got.t, side="right") if got.stats[
        "n_steps"] else got.n_eval == 0


def test_the_budget_counts_the_jacobians_calls(library):
    free = _c_solve(library, "BDF", "vdp1000")
    jac_calls = free.stats["n_jac_rhs"]
    assert jac_calls > 0
    budget = free.stats["n_rhs"] + jac_calls - 1
    got = _c_solve(library, "BDF", "vdp1000", max_rhs=budget)
    assert got.status == "budget"
    assert got.stats["n_rhs"] + got.stats["n_jac_rhs"] <= budget
    with_jac = _c_solve(library, "BDF", "vdp1000", max_rhs=budget,
                        jac=library.lib.fjt_vdp_jac)
    assert with_jac.status == "success"  # an analytic Jacobian costs no RHS calls


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_a_finite_time_blow_up_ends_with_a_too_small_step_as_scipys(library, method):
    kw = dict(rtol=1e-6, atol=1e-9)
    ref = solve_ivp(lambda t, x: x * x, (0, 2), [1.0], method=method, **kw)
    got = solve(library, method, library.lib.fjt_blow_up, (0, 2), [1.0], [], **kw)
    assert not ref.success and ref.status == -1
    assert got.status == "step_too_small"
    assert 0.99 < got.t < 1.001
    np.testing.assert_allclose(got.t, ref.t[-1], rtol=1e-5)


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_bad_arguments_are_refused(library, method):
    base = dict(rtol=1e-6, atol=1e-9)
    lib = library.lib
    cases = [
        ((0, 1), [0.0, 1.0], [0.5, 0.2], base),           # t_eval decreasing
        ((0, 1), [0.0, 1.0], [1.5], base),                # t_eval outside
        ((1, 0), [0.0, 1.0], [], base),                   # backwards
        ((0, 1), [0.0, 1.0], [], dict(base, atol=-1.0)),  # negative atol
        ((0, 1), [0.0, 1.0], [], dict(base, max_step=0.0)),
        ((0, np.inf), [0.0, 1.0], [], base),
    ]
    for span, y0, t_eval, kw in cases:
        got = solve(library, method, lib.fjt_oscillator, span, y0, t_eval, **kw)
        assert got.status == "bad_input", (span, t_eval, kw)
        assert got.stats["n_rhs"] == 0


@pytest.mark.parametrize("method", METHOD_NAMES)
def test_corner_cases_are_scipys(library, method):
    lib = library.lib
    same = solve(library, method, lib.fjt_oscillator, (1.0, 1.0), [0.3, 0.4], [1.0, 1.0])
    assert same.status == "success" and same.stats["n_rhs"] == 0
    np.testing.assert_array_equal(same.y, [[0.3, 0.3], [0.4, 0.4]])
    empty = solve(library, method, lib.fjt_oscillator, (0.0, 1.0), [], [0.0, 1.0])
    assert empty.status == "success" and empty.n_eval == 2 and empty.y.shape == (0, 2)


# ---------------------------------------------------------------------------
# Sanitizers

C_MAIN = r"""
#include <stdio.h>

static int check(const char *what, int status, int expected, const fj_ivp_stats *st)
{
    if (status != expected) {
        printf("%s: status %d, expected %d (t = %g)\n", what, status, expected, st->t);
        return 1;
    }
    return 0;
}

int main(void)
{
    static double work[4096], y_eval[3 * 101];
    double t_eval[101], atol[FJT_CHAIN], bound[2] = {INFINITY, 0.8};
    double mu1 = 1.0, mu1000 = 1000.0, t_nan = 1.0, k = 400.0;
    double y_lin[3] = {1.0, -0.5, 2.0}, y_vdp[2] = {2.0, 0.0}, y_rob[3] = {1.0, 0.0, 0.0};
    double y_osc[2] = {1.0, 0.0}, y_nan[2] = {1.0, 2.0}, y_blow[1] = {1.0}, y_chain[FJT_CHAIN];
    int col_ptr[FJT_CHAIN + 1], rows[3 * FJT_CHAIN], group[FJT_CHAIN];
    int i, m, p = 0, failures = 0, method;
    fj_ivp_options opt;
    fj_ivp_stats st;
    for (i = 0; i < FJT_CHAIN; i++) {
        atol[i] = 1e-9;
        y_chain[i] = 1.0 - 2.0 * i / (FJT_CHAIN - 1);
        col_ptr[i] = p;
        for (m = i - 1; m <= i + 1; m++)
            if (m >= 0 && m < FJT_CHAIN)
                rows[p++] = m;
        group[i] = i % 3;
    }
    col_ptr[FJT_CHAIN] = p;
    for (method = 0; method < 2; method++) {
        int (*run)(fj_rhs_fn, void *, int, double, const double *, double, int, const double *,
                   double *, const fj_ivp_options *, double *, fj_ivp_stats *) =
            method == 0 ? fj_rk45_solve : fj_bdf_solve;
        memset(&opt, 0, sizeof opt);
        opt.rtol = 1e-6;
        opt.atol = atol;
        opt.max_step = INFINITY;
        for (i = 0; i < 101; i++)
            t_eval[i] = 0.05 * i;
        failures += check("linear", run(fjt_linear, NULL, 3, 0.0, y_lin, 5.0, 101, t_eval,
                                        y_eval, &opt, work, &st), FJ_IVP_SUCCESS, &st);
        failures += check("vdp", run(fjt_vdp, &mu1, 2, 0.0, y_vdp, 5.0, 101, t_eval, y_eval,
                                     &opt, work, &st), FJ_IVP_SUCCESS, &st);
        opt.bound = bound;
        failures += check("bound", run(fjt_oscillator, NULL, 2, 0.0, y_osc, 5.0, 101, t_eval,
                                       y_eval, &opt, work, &st), FJ_IVP_OUT_OF_BOUNDS, &st);
        opt.bound = NULL;
        failures += check("nan", run(fjt_nan_after, &t_nan, 2, 0.0, y_nan, 3.0, 0, NULL, NULL,
                                     &opt, work, &st), FJ_IVP_NON_FINITE, &st);
        failures += check("blow-up", run(fjt_blow_up, NULL, 1, 0.0, y_blow, 2.0, 0, NULL, NULL,
                                         &opt, work, &st), FJ_IVP_STEP_TOO_SMALL, &st);
        opt.max_rhs = 100;
        failures += check("budget", run(fjt_vdp, &mu1, 2, 0.0, y_vdp, 5.0, 101, t_eval, y_eval,
                                        &opt, work, &st), FJ_IVP_BUDGET, &st);
        opt.max_rhs = 0;
        failures += check("bad", run(fjt_vdp, &mu1, 2, 1.0, y_vdp, 0.0, 0, NULL, NULL, &opt,
                                     work, &st), FJ_IVP_BAD_INPUT, &st);
    }
    for (i = 0; i < 101; i++)
        t_eval[i] = 30.0 * i;
    failures += check("vdp1000", fj_bdf_solve(fjt_vdp, &mu1000, 2, 0.0, y_vdp, 3000.0, 101,
                                              t_eval, y_eval, &opt, work, &st),
                      FJ_IVP_SUCCESS, &st);
    for (i = 0; i < 101; i++)
        t_eval[i] = 100.0 * i;
    failures += check("robertson", fj_bdf_solve(fjt_robertson, NULL, 3, 0.0, y_rob, 1e4, 101,
                                                t_eval, y_eval, &opt, work, &st),
                      FJ_IVP_SUCCESS, &st);
    opt.jac = fjt_vdp_jac;
    failures += check("analytic", fj_bdf_solve(fjt_vdp, &mu1000, 2, 0.0, y_vdp, 3000.0, 0,
                                               NULL, NULL, &opt, work, &st),
                      FJ_IVP_SUCCESS, &st);
    opt.jac = NULL;
    opt.col_ptr = col_ptr;
    opt.rows = rows;
    opt.group = group;
    failures += check("grouped", fj_bdf_solve(fjt_chain, &k, FJT_CHAIN, 0.0, y_chain, 2.0, 0,
                                              NULL, NULL, &opt, work, &st),
                      FJ_IVP_SUCCESS, &st);
    if (fj_rk45_work_size(3) > 4096 || fj_bdf_work_size(FJT_CHAIN) > 4096)
        failures += 1;
    printf("%d failures\n", failures);
    return failures != 0;
}
"""


@pytest.mark.slow
def test_sanitizers_find_nothing(tmp_path):
    gcc = shutil.which("gcc")
    if gcc is None:
        pytest.skip("no gcc")
    source = tmp_path / "sanitized.c"
    source.write_text(integrator_source() + C_PROBLEMS + C_MAIN)
    exe = tmp_path / "sanitized"
    cmd = [gcc, "-std=c99", "-O1", "-g", "-ffp-contract=off", "-fno-omit-frame-pointer",
           "-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-Wall", "-Wextra",
           "-Wpedantic", "-Werror", "-o", str(exe), str(source), "-lm"]
    built = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if built.returncode != 0 and "sanitize" in built.stderr and "cannot find" in built.stderr:
        pytest.skip(f"gcc has no sanitizer runtime: {built.stderr.strip()[:200]}")
    assert built.returncode == 0, built.stderr
    env = dict(os.environ, ASAN_OPTIONS="detect_leaks=1:abort_on_error=0",
               UBSAN_OPTIONS="print_stacktrace=1")
    done = subprocess.run([str(exe)], capture_output=True, text=True, env=env, timeout=300,
                          check=False)
    report = done.stdout + done.stderr
    assert done.returncode == 0, report
    assert "0 failures" in done.stdout
    assert "runtime error" not in report and "AddressSanitizer" not in report, report


def test_compiler_errors_surface_as_compiler_errors(tmp_path):
    with pytest.raises(CompilerError):
        _compile(integrator_source() + "\nint broken(void) { return undeclared_name; }\n",
                 tmp_path, "broken", ())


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
