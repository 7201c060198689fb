"""The sampled (zero-order-hold) plant and the period integrator behind it.

References are independent of the code under test: SciPy's DOP853 at
rtol 1e-12 on the continuous plant's kernel (split at pulse edges, so the
reference itself integrates smooth pieces), the matrix-exponential ZOH of
python-control for a linear flexible-joint robot whose A, B are written
here from M, K, J, and closed-form solutions for the integrator alone.
"""

from __future__ import annotations

import pickle

import control as ct
import numpy as np
import pytest
import sympy as sp
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

import fjctl
import fjctl.models
import fjctl.signals
from fjctl.digital import zoh
from fjctl.digital.plant import (
    DEFAULT_ATOL,
    DEFAULT_RTOL,
    diagnose_period,
    intersample_labels,
    intersample_series,
    sampled_plant,
)

#: A non-trivial state of the paper's arm (link and motor angles apart, moving)
#: and a torque well inside the paper's range.
X0 = np.array([0.3, -0.2, 1.0, -0.5, 0.29, -0.21, 1.2, -0.4])
U0 = np.array([20.0, -10.0, 1.0, 0.5, -0.3, 0.2])


@pytest.fixture(scope="module")
def robot():
    return fjctl.models.paper_two_link()


@pytest.fixture(scope="module")
def rhs_c(robot):
    """The continuous plant's kernel, dx/dt(t, x, u)."""
    block = fjctl.plant(robot).block
    theta = block.pack({})
    return lambda t, x, u: block.update(t, x, u, theta)


def pulse_value(t, link, motor, window):
    on = window[0] <= t < window[1]
    return np.concatenate([np.full(2, link if on else 0.0), np.full(2, motor if on else 0.0)])


def reference(rhs_c, t0, x0, u, Ts, window=None, link=0.0, motor=0.0, t_eval=None):
    """DOP853 (rtol 1e-12, atol 1e-14) with u held, split at the pulse edges."""
    edges = [t0, t0 + Ts]
    if window is not None:
        edges[1:1] = [e for e in window if t0 < e < t0 + Ts]
    x, ts, xs = np.asarray(x0, float), [], []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        mid = 0.5 * (a + b)
        uu = u.copy()
        if window is not None:
            uu[2:] += pulse_value(mid, link, motor, window)
        te = None if t_eval is None else [t for t in t_eval if a < t <= b]
        sol = solve_ivp(lambda t, y, uu=uu: rhs_c(t, y, uu), (a, b), x, method="DOP853",
                        rtol=1e-12, atol=1e-14, t_eval=te)
        assert sol.success
        x = sol.y[:, -1] if te is None else solve_ivp(
            lambda t, y, uu=uu: rhs_c(t, y, uu), (a, b), x, method="DOP853", rtol=1e-12,
            atol=1e-14).y[:, -1]
        if te:
            ts += list(sol.t)
            xs += list(sol.y.T)
    return x if t_eval is None else (np.array(ts), np.array(xs))


# -- the ZOH step against a tight continuous integration ---------------------------------


@pytest.mark.parametrize("Ts", [1e-4, 1e-3])
def test_zoh_step_equals_tight_continuous_integration(robot, rhs_c, Ts):
    plant = fjctl.plant(robot, dt=Ts)
    assert plant.dt == Ts and plant.isdtime(strict=True)
    t0 = 0.37
    x1 = plant.block.update(t0, X0, U0, plant.block.pack({}))
    ref = reference(rhs_c, t0, X0, U0, Ts)
    assert np.max(np.abs(ref - X0)) > 1e-3  # the period moves the state
    assert_allclose(x1, ref, rtol=0, atol=1e-9)


@pytest.mark.parametrize("edge", ["on", "off"])
def test_pulse_edge_inside_the_period(robot, rhs_c, edge):
    """The disturbance acts from its edge, not from a sample: a rising (or
    falling) edge at 0.37 of the period is integrated to 1e-9, and the
    renamed amplitudes are parameters of the plant."""
    Ts, t0 = 1e-3, 2.0
    window = (t0 + 0.37 * Ts, 5.0) if edge == "on" else (0.0, t0 + 0.37 * Ts)
    dist = fjctl.signals.disturbance_pulse(2, link=15.0, motor=5.0, t_on=window[0],
                                           t_off=window[1])
    plant = fjctl.plant(robot, dt=Ts, disturbance=dist)
    assert plant.params["plant.disturbance_link"].tolist() == [15.0, 15.0]
    for link, motor in ((15.0, 5.0), (-40.0, 12.0)):
        theta = plant.block.pack({"plant.disturbance_link": link,
                                  "plant.disturbance_motor": motor})
        x1 = plant.block.update(t0, X0, U0, theta)
        ref = reference(rhs_c, t0, X0, U0, Ts, window, link, motor)
        assert_allclose(x1, ref, rtol=0, atol=1e-9)
    # The edge is a breakpoint: steps end on it with the left limit and
    # restart from the right one, so it costs next to no extra steps.
    steps_edge = diagnose_period(plant, t0, X0, U0)[2]
    steps_none = diagnose_period(fjctl.plant(robot, dt=Ts), t0, X0, U0)[2]
    assert steps_edge <= steps_none + 4, (steps_edge, steps_none)
    # The held-at-the-sample reading differs by far more than the tolerance.
    at_sample = reference(rhs_c, t0, X0, U0 + np.r_[0, 0, pulse_value(t0, 15.0, 5.0, window)],
                          Ts)
    assert np.max(np.abs(plant.block.update(t0, X0, U0, plant.block.pack({})) - at_sample)) \
        > 1e-5


@pytest.mark.parametrize("Ts, k", [(1.5e-4, 10000), (3e-4, 5000)])
def test_an_edge_on_a_sample_that_rounds_short_of_it(robot, rhs_c, Ts, k):
    """``k Ts`` rounds to just below an onset placed on that sample (1.5 s at
    Ts = 0.15 ms is 1.4999999999999998): the edge lies a sliver inside the
    period starting there.  The period is the one with the pulse on from its
    start, not a failed step across the sliver."""
    t_k, t_on = k * Ts, 1.5
    assert 0 < t_on - t_k < 1e-15  # the case: the sample falls short of the edge
    dist = fjctl.signals.disturbance_pulse(2, link=15.0, motor=5.0, t_on=t_on, t_off=5.0)
    plant = fjctl.plant(robot, dt=Ts, disturbance=dist)
    x1 = plant.block.update(t_k, X0, U0, plant.block.pack({}))
    assert np.all(np.isfinite(x1)), diagnose_period(plant, t_k, X0, U0)
    ref = reference(rhs_c, t_k, X0, U0, Ts, (t_k, 5.0), 15.0, 5.0)
    assert_allclose(x1, ref, rtol=0, atol=1e-9)


def _step_output(t, x, u, theta):
    # d_link = a for t >= t_step, d_motor = 0 (a user's signal kernel)
    a, t_step = theta[0], theta[1][0]
    out = np.zeros(4)
    if t >= t_step:
        out[0], out[1] = a[0], a[1]
    return out


def _step_block(breakpoints):
    from fjctl.blocks import KernelBlock, KernelSystem, indexed

    info = {} if breakpoints is None else {"breakpoints": breakpoints}
    return KernelSystem(KernelBlock(
        name="step", states=[], inputs=[], outputs=indexed("d_link", 2) + indexed("d_motor", 2),
        output=_step_output, params={"a": [30.0, -20.0], "t_step": [1.0006]},
        feedthrough=False, info=info))


def test_a_signal_block_declares_its_breakpoints(robot, rhs_c):
    """A user's static block names the parameter holding its jump times."""
    Ts, t0 = 1e-3, 1.0
    plant = fjctl.plant(robot, dt=Ts, disturbance=_step_block(("t_step",)))
    assert "plant.disturbance_t_step" in plant.params
    x1 = plant.block.update(t0, X0, U0, plant.block.pack({}))
    u_after = U0 + np.r_[0, 0, 30.0, -20.0, 0, 0]
    mid = reference(rhs_c, t0, X0, U0, 0.6 * Ts)
    ref = reference(rhs_c, t0 + 0.6 * Ts, mid, u_after, 0.4 * Ts)
    assert_allclose(x1, ref, rtol=0, atol=1e-9)
    with pytest.raises(ValueError, match="breakpoints"):
        fjctl.plant(robot, dt=Ts, disturbance=_step_block(("t_jump",)))


# -- a linear plant against control.sample_system -----------------------------------------


@pytest.fixture(scope="module")
def linear_robot():
    q, dq = sp.symbols("q0:2", real=True), sp.symbols("dq0:2", real=True)
    M = sp.Matrix([[2.0, 0.5], [0.5, 1.0]])
    return fjctl.models.custom_robot(M, [0, 0], q, dq, sp.zeros(2, 2), K=[400.0, 250.0],
                                     J=[0.1, 0.05], name="linear_fj")


def test_linear_plant_equals_control_sample_system(linear_robot):
    """Constant M, no C or G: (1)-(3) are linear, and the sampled block's
    one-period map is exp(A Ts) x + int exp(A s) ds B u."""
    M = np.array([[2.0, 0.5], [0.5, 1.0]])
    K, J = np.diag([400.0, 250.0]), np.diag([0.1, 0.05])
    Mi, Z, I2 = np.linalg.inv(M), np.zeros((2, 2)), np.eye(2)
    # x = [q, dq, theta, dtheta]; u = [u, d_link, d_motor]
    A = np.block([[Z, I2, Z, Z], [-Mi @ K, Z, Mi @ K, Z], [Z, Z, Z, I2],
                  [np.linalg.solve(J, K), Z, -np.linalg.solve(J, K), Z]])
    B = np.block([[Z, Z, Z], [Z, Mi, Z], [Z, Z, Z],
                  [np.linalg.inv(J), Z, np.linalg.inv(J)]])
    Ts = 2e-3
    sys_d = ct.sample_system(ct.ss(A, B, np.eye(8), 0), Ts, method="zoh")
    plant = fjctl.plant(linear_robot, dt=Ts)
    theta = plant.block.pack({})
    rng = np.random.default_rng(7)
    for _ in range(3):
        x, u = rng.normal(size=8), rng.normal(scale=5.0, size=6)
        expected = sys_d.A @ x + sys_d.B @ u
        assert_allclose(plant.block.update(0.1, x, u, theta), expected, rtol=0, atol=1e-9)


# -- the integrator alone ------------------------------------------------------------------


def _forced_oscillator(t, x, u, theta):
    return np.array([x[1], -x[0] + u[0]])


def test_integrator_error_falls_with_the_tolerance():
    """x'' = -x + u, x(0) = 1, x'(0) = 0: x(t) = u + (1 - u) cos t."""
    step = zoh.period_integrator(_forced_oscillator)
    u, T = np.array([0.5]), 3.0
    exact = np.array([0.5 + 0.5 * np.cos(T), -0.5 * np.sin(T)])
    errors = []
    for tol in (1e-4, 1e-6, 1e-8, 1e-10, 1e-12):
        x = step(0.0, np.array([1.0, 0.0]), u, (), T, tol, tol)
        errors.append(np.max(np.abs(x - exact)))
        assert errors[-1] < 100 * tol
    assert all(b < 0.2 * a for a, b in zip(errors, errors[1:], strict=False))


def test_integrator_single_step_is_fifth_order():
    """One Dormand-Prince step of x' = x: local error ~ h^6 (a fifth-order method)."""
    solve = zoh.period_solver(lambda t, x, u, theta: x.copy())
    hs = np.array([0.02, 0.04, 0.08])
    errs = []
    for h in hs:
        X, status, steps = solve(0.0, np.array([1.0]), np.zeros(0), (), h, 1.0, 1.0, 1)
        assert status == zoh.OK and steps == 1
        errs.append(abs(X[0, 0] - np.exp(h)))
    slopes = np.diff(np.log(errs)) / np.diff(np.log(hs))
    assert np.all((slopes > 5.7) & (slopes < 6.3)), slopes


def test_integrator_forcing_and_intersample_instants():
    """x' = u + f(t), f = cos t added to u[0]: x(t) = x0 + u t + sin t, at
    every intersample instant."""
    samples = zoh.period_samples(lambda t, x, u, theta: u[:1].copy(),
                                 forcing=lambda t, theta: np.array([np.cos(t)]))
    X = samples(1.0, np.array([2.0]), np.array([0.25]), (), 2.0, 1e-11, 1e-13, 4)
    t = 1.0 + 2.0 * np.arange(1, 5) / 4
    assert_allclose(X[:, 0], 2.0 + 0.25 * (t - 1.0) + np.sin(t) - np.sin(1.0), rtol=0,
                    atol=1e-10)


def test_integrator_failure_returns_nan_with_a_reason():
    solve = zoh.period_solver(lambda t, x, u, theta: x * x)  # x = 1/(1 - t): blows up at 1
    X, status, _ = solve(0.0, np.array([1.0]), np.zeros(0), (), 2.0, 1e-8, 1e-10, 2)
    assert np.all(np.isnan(X)) and status in (zoh.NONFINITE, zoh.STEP_UNDERFLOW)
    # A model undefined beyond x = 2 (reached at t = 1/2): every step into
    # that region is retried smaller, and the period fails as non-finite.
    undefined = zoh.period_solver(
        lambda t, x, u, theta: x * x if x[0] < 2.0 else np.array([np.nan]))
    X, status, _ = undefined(0.0, np.array([1.0]), np.zeros(0), (), 2.0, 1e-8, 1e-10, 1)
    assert np.all(np.isnan(X)) and status == zoh.NONFINITE
    assert "non-finite" in zoh.failure_reason(status)
    stiff = zoh.period_solver(lambda t, x, u, theta: -1e8 * x, max_steps=50)
    X, status, steps = stiff(0.0, np.array([1.0]), np.zeros(0), (), 1.0, 1e-8, 1e-10, 1)
    assert np.all(np.isnan(X)) and status == zoh.MAX_STEPS and steps == 50
    assert "max_steps" in zoh.failure_reason(status)
    step = zoh.period_integrator(lambda t, x, u, theta: x * x)
    assert np.all(np.isnan(step(0.0, np.array([1.0]), np.zeros(0), (), 2.0, 1e-8, 1e-10)))
    X, status, _ = solve(0.0, np.array([1.0]), np.zeros(0), (), 1.0, 0.0, 1e-10, 1)
    assert status == zoh.BAD_ARGUMENT and np.all(np.isnan(X))
    with pytest.raises(ValueError, match="status"):
        zoh.failure_reason(99)


def test_sampled_plant_failure_is_nan_and_diagnosed(robot):
    plant = fjctl.plant(robot, dt=1e-3, max_steps=20)
    stiff = {"plant.K": 1e9}  # an elastic period far below what 20 steps resolve
    x1 = plant.block.update(0.0, X0, U0, plant.block.pack(stiff))
    assert x1.shape == (8,) and np.all(np.isnan(x1))
    status, reason, steps = diagnose_period(plant, 0.0, X0, U0, stiff)
    assert status == zoh.MAX_STEPS and steps == 20 and "max_steps" in reason
    assert diagnose_period(plant, 0.0, X0, U0)[0] == zoh.OK


# -- intersample states ------------------------------------------------------------------------


def test_intersample_states_match_the_continuous_solution(robot, rhs_c):
    Ts, m, t0 = 1e-3, 4, 0.2
    plant = fjctl.plant(robot, dt=Ts, intersample=m)
    assert plant.state_labels[8:] == intersample_labels(2, m)
    assert plant.state_labels[8:10] == ["q_1of4[0]", "q_1of4[1]"]
    assert plant.nstates == 8 * m and plant.noutputs == 8 * m
    x = np.concatenate([X0, np.full(8 * (m - 1), 123.0)])  # old intersample states: unused
    x1 = plant.block.update(t0, x, U0, plant.block.pack({}))
    t_eval = t0 + Ts * np.arange(1, m + 1) / m
    _, ref = reference(rhs_c, t0, X0, U0, Ts, t_eval=t_eval)
    assert_allclose(x1[:8], ref[-1], rtol=0, atol=1e-9)
    for j in range(1, m):
        assert_allclose(x1[8 * j: 8 * (j + 1)], ref[j - 1], rtol=0, atol=1e-9)


def test_input_output_response_and_intersample_series(robot, rhs_c):
    """python-control simulates the sampled plant alone; its response equals
    stepping block.update by hand, and intersample_series lays the
    intersample states on the dense time grid of the continuous solution."""
    Ts, m, N = 1e-3, 3, 6
    plant = fjctl.plant(robot, dt=Ts, intersample=m, x0=X0)
    T = Ts * np.arange(N)
    U = np.tile(U0[:, None], (1, N))
    U[0] += 5.0 * np.arange(N)  # a different torque in every period
    resp = ct.input_output_response(plant, T, U, plant.x0)
    theta = plant.block.pack({})
    x = plant.x0
    for k in range(N):
        assert_allclose(resp.states[:, k], x, rtol=1e-14, atol=0)
        x = plant.block.update(T[k], x, U[:, k], theta)
    t_dense, x_dense, labels = intersample_series(resp, plant)
    assert labels == plant.state_labels[:8]
    assert_allclose(t_dense, Ts * np.arange(m * (N - 1) + 1) / m, rtol=0, atol=1e-15)
    xk = X0
    for k in range(N - 1):
        inst = T[k] + Ts * np.arange(1, m + 1) / m
        _, ref = reference(rhs_c, T[k], xk, U[:, k], Ts, t_eval=inst)
        assert_allclose(x_dense[:, m * k + 1: m * (k + 1) + 1], ref.T, rtol=0, atol=1e-8)
        xk = ref[-1]
    regridded = ct.TimeResponseData(resp.time * 2.0, resp.outputs, resp.states, resp.inputs,
                                    output_labels=resp.output_labels,
                                    state_labels=resp.state_labels,
                                    input_labels=resp.input_labels)
    with pytest.raises(ValueError, match="sampling grid"):
        intersample_series(regridded, plant)
    with pytest.raises(TypeError, match="sampled_plant"):
        intersample_series(resp, fjctl.plant(robot))


def test_intersample_series_in_an_interconnect(robot):
    """In a python-control diagram the plant's states carry its name as a prefix."""
    Ts = 1e-3
    plant = fjctl.plant(robot, dt=Ts, intersample=2, x0=X0)
    torque = ct.nlsys(None, lambda t, x, u, params: U0, inputs=0, outputs=6, dt=Ts,
                      name="torque")
    loop = ct.interconnect([plant, torque], connections=[[f"plant.{s}", f"torque.y[{i}]"]
                                                        for i, s in enumerate(plant.input_labels)],
                           outlist=[f"plant.{y}" for y in plant.output_labels])
    resp = ct.input_output_response(loop, Ts * np.arange(3), 0, plant.x0)
    t, x, _ = intersample_series(resp, plant)
    assert t.shape == (5,) and x.shape == (8, 5)
    theta = plant.block.pack({})
    x1 = plant.block.update(0.0, plant.x0, U0, theta)
    assert_allclose(x[:, 1], x1[8:], rtol=1e-14)
    assert_allclose(x[:, 2], x1[:8], rtol=1e-14)


# -- parameters, pickling ---------------------------------------


def test_parameters_and_pickle_round_trip(robot):
    dist = fjctl.signals.disturbance_pulse(2, t_on=0.5, t_off=0.6)
    plant = fjctl.plant(robot, dt=1e-3, disturbance=dist, intersample=2, name="arm",
                        rtol=1e-9)
    assert plant.params["arm.rtol"] == 1e-9 and plant.params["arm.atol"] == DEFAULT_ATOL
    assert plant.params["arm.Ts"] == 1e-3
    assert plant.params["arm.disturbance_window"].tolist() == [0.5, 0.6]
    plant.params["arm.disturbance_link"] = np.array([3.0, -4.0])
    copy = pickle.loads(pickle.dumps(plant))
    assert copy.name == "arm" and copy.dt == 1e-3
    assert copy.state_labels == plant.state_labels
    for key, value in plant.params.items():
        assert_allclose(copy.params[key], value, rtol=0, atol=0)
    theta = plant.block.pack(plant.params)
    x = np.tile(X0, 2)
    assert_allclose(copy.block.update(0.55, x, U0, copy.block.pack(copy.params)),
                    plant.block.update(0.55, x, U0, theta), rtol=0, atol=0)
    tight = fjctl.plant(robot, dt=1e-3, tolerance=1e-8)
    assert tight.params["plant.rtol"] == 1e-8 and tight.params["plant.atol"] == 1e-10
    default = fjctl.plant(robot, dt=1e-3)
    assert default.params["plant.rtol"] == DEFAULT_RTOL


# -- bad input -------------------------------------------------------------------------------


@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"dt": -1e-3}, ValueError, "dt"),
    ({"dt": float("nan")}, ValueError, "dt"),
    ({"dt": float("inf")}, ValueError, "dt"),
    ({"dt": "0.001"}, ValueError, "dt"),
    ({"dt": 1e-3, "tolerance": 0.0}, ValueError, "tolerance"),
    ({"dt": 1e-3, "rtol": -1e-9}, ValueError, "rtol"),
    ({"dt": 1e-3, "atol": 0.0}, ValueError, "atol"),
    ({"dt": 1e-3, "tolerance": 1e-8, "rtol": 1e-8}, ValueError, "tolerance or rtol"),
    ({"dt": 1e-3, "intersample": 0}, ValueError, "intersample"),
    ({"dt": 1e-3, "intersample": 2.5}, TypeError, "intersample"),
    ({"dt": 1e-3, "max_steps": 0}, ValueError, "max_steps"),
    ({"dt": 1e-3, "x0": np.zeros(3)}, ValueError, "x0"),
    ({"rtol": 1e-8}, ValueError, "rtol.*sampled plant"),
    ({"dt": 1e-3, "disturbance": "pulse"}, TypeError, "disturbance"),
    ({"dt": 1e-3, "disturbance": "noise"}, ValueError, "disturbance must have the outputs"),
    ({"dt": 1e-3, "disturbance": "plant"}, ValueError, "static block"),
    ({"dt": 1e-3, "disturbance": "pulse3"}, ValueError, "disturbance must have the outputs"),
])
def test_bad_input_raises(robot, kwargs, error, match):
    kwargs = dict(kwargs)
    special = {
        "pulse": "a pulse",
        "noise": fjctl.signals.measurement_noise(2, duration=1.0),
        "plant": fjctl.plant(robot),
        "pulse3": fjctl.signals.disturbance_pulse(3),
    }
    if "disturbance" in kwargs:
        kwargs["disturbance"] = special[kwargs["disturbance"]]
    with pytest.raises(error, match=match):
        fjctl.plant(robot, **kwargs)


def test_bad_parameter_overrides_raise(robot):
    plant = fjctl.plant(robot, dt=1e-3)
    with pytest.raises(ValueError, match=r"plant\.Ts.*sampling period"):
        plant.block.pack({"plant.Ts": 2e-3})
    with pytest.raises(ValueError, match=r"plant\.rtol.*positive"):
        plant.block.pack({"plant.rtol": 0.0})
    with pytest.raises(ValueError, match="dt"):
        sampled_plant(robot, 0.0)
    with pytest.raises(TypeError, match="rhs"):
        zoh.period_integrator("f")
    with pytest.raises(ValueError, match="max_steps"):
        zoh.period_solver(_forced_oscillator, max_steps=0)
