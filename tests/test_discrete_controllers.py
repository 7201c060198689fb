"""Discrete-time controllers (fjctl.digital.controllers): the laws sampled, the states stepped.

The references are independent of the discrete kernels: the continuous
blocks' state equations integrated with SciPy's ``solve_ivp`` at tight
tolerances, the momentum observer written from its definition with
``robot.M``, ``robot.C`` and ``robot.G``, encoder readings by ``np.round``.
Most tests evaluate the interpreted kernels over a few samples;
the compiled kernels are compared against them evaluation by evaluation.
"""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from scipy.integrate import solve_ivp

import fjctl
from fjctl.baselines import smc_do_controller, spc_ffc_controller
from fjctl.smc import initial_state, smc_controller

ROBOT = fjctl.models.paper_two_link()
N = ROBOT.n

FACTORIES = {
    "smc_rbf": lambda **kw: smc_controller(ROBOT, **kw),
    "smc": lambda **kw: smc_controller(ROBOT, rbf=False, **kw),
    "smc_do": lambda **kw: smc_do_controller(ROBOT, **kw),
    "smc_do_dZ": lambda **kw: smc_do_controller(ROBOT, deta="dZ", **kw),
    "spc_ffc": lambda **kw: spc_ffc_controller(ROBOT, **kw),
}


def signals(t: float) -> np.ndarray:
    """Smooth controller inputs qd, dqd, ddqd, q, dq, theta, dtheta at time ``t``.

    A 2 Hz desired motion, a link lagging it, motor positions with a small
    elastic offset: the order of the signals of a tracking run.
    """
    w = 2.0 * np.pi * 2.0
    a = np.array([0.4, -0.3])
    qd, dqd, ddqd = a * np.sin(w * t), a * w * np.cos(w * t), -a * w**2 * np.sin(w * t)
    q = 0.9 * a * np.sin(w * t - 0.1) + 0.02
    dq = 0.9 * a * w * np.cos(w * t - 0.1)
    th = q + 0.003 * np.cos(3.0 * w * t) + 0.001
    dth = dq - 0.009 * w * np.sin(3.0 * w * t)
    return np.concatenate((qd, dqd, ddqd, q, dq, th, dth))


def start(cont) -> np.ndarray:
    """The continuous block's natural start at the inputs of t = 0."""
    init = cont.block.info.get("initializer")
    return np.asarray(init(signals(0.0)), dtype=float) if init else cont.block.x0.copy()


def discrete_run(sys, x0: np.ndarray, ts: float, steps: int):
    """States and outputs of a discrete block over ``steps`` samples (outputs at each)."""
    blk = sys.block
    theta = blk.pack({})
    x, xs, ys = np.array(x0, dtype=float), [], []
    for k in range(steps):
        u = signals(k * ts)
        xs.append(x)
        ys.append(blk.output(k * ts, x, u, theta))
        x = blk.update(k * ts, x, u, theta) if blk.states else x
    xs.append(x)
    return np.array(xs), np.array(ys)


def continuous_state(cont, x0: np.ndarray, t_end: float, *, held: int = 0) -> np.ndarray:
    """The continuous block's state at ``t_end`` (solve_ivp, rtol 1e-12).

    Driven by :func:`signals`, or with ``held`` periods by the signals held
    at the start of each (integrated period by period).
    """
    blk = cont.block
    theta = blk.pack({})
    x = np.array(x0, dtype=float)
    edges = np.linspace(0.0, t_end, max(held, 1) + 1)
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        u_a = signals(a)

        def rate(t, z, a=a, u_a=u_a):
            return blk.update(t, z, u_a if held else signals(t), theta)

        sol = solve_ivp(rate, (a, b), x,
                        method="DOP853", rtol=1e-12, atol=1e-12 * (1.0 + np.abs(x)))
        assert sol.success
        x = sol.y[:, -1]
    return x


# -- the law itself is not approximated ---------------------------------------------------


@pytest.mark.parametrize("kind", list(FACTORIES))
def test_output_at_a_sample_equals_the_continuous_output(kind):
    cont, disc = FACTORIES[kind](), FACTORIES[kind](dt=1e-3)
    assert disc.dt == 1e-3 and disc.isdtime(strict=True)
    assert disc.input_labels == cont.input_labels and disc.output_labels == cont.output_labels
    assert disc.state_labels == cont.state_labels
    assert disc.params[f"{disc.name}.Ts"] == pytest.approx([1e-3])
    rng = np.random.default_rng(1)
    th_c, th_d = cont.block.pack({}), disc.block.pack({})
    for _ in range(3):
        x = start(cont) + 0.1 * rng.standard_normal(cont.nstates)
        u = signals(rng.uniform(0, 0.5)) + 0.01 * rng.standard_normal(cont.ninputs)
        assert_array_equal(disc.block.output(0.0, x, u, th_d), cont.block.output(0.0, x, u, th_c))


@pytest.mark.parametrize("kind", ["smc_rbf", "smc_do"])
def test_each_state_group_is_stepped_as_declared(kind):
    """Weights: x + Ts dx; filter and observer: x + (1 - e^-lambda Ts)/lambda dx."""
    ts = 2.0e-3
    cont, disc = FACTORIES[kind](), FACTORIES[kind](dt=ts)
    rng = np.random.default_rng(2)
    x = start(cont) + 0.1 * rng.standard_normal(cont.nstates)
    u = signals(0.1)
    dx = cont.block.update(0.0, x, u, cont.block.pack({}))
    x_next = disc.block.update(0.0, x, u, disc.block.pack({}))
    labels = cont.state_labels
    for i, lab in enumerate(labels):
        base = lab.split("[")[0]
        if base in ("W_s", "W_f"):
            lam = 0.0
        elif base == "hs_filt":
            lam = 1.0 / 1.0e-3
        else:
            assert base == "sigma"
            lam = 50.0
        gain = ts if lam == 0.0 else (1.0 - np.exp(-lam * ts)) / lam
        assert_allclose(x_next[i], x[i] + gain * dx[i], rtol=1e-13, atol=1e-15, err_msg=lab)


# -- convergence to the continuous controller ---------------------------------------------


@pytest.mark.parametrize("kind", ["smc_rbf", "smc_do_dZ"])
def test_state_converges_to_the_continuous_one_at_first_order(kind):
    """Sampled smooth inputs and forward-Euler weights: the error after 20 ms is O(Ts).

    SMC+DO runs in the ``"dZ"`` mode here: in the filtered mode, driven by
    prescribed signals without a plant, its observer and filter form an
    unstable loop of their own (sigma -> d_hat -> u_s -> h_s -> K_d
    dh_s/dt -> torque -> sigma), which no discretisation can follow over
    20 ms; the filter's step is tested with SMC+RBF and below.
    """
    t_end = 0.02
    cont = FACTORIES[kind]()
    x0 = start(cont)
    reference = continuous_state(cont, x0, t_end)
    scale = 1.0 + np.abs(reference)
    errors = []
    for steps in (40, 80, 160):
        disc = FACTORIES[kind](dt=t_end / steps)
        xs, _ = discrete_run(disc, x0, t_end / steps, steps)
        errors.append(np.max(np.abs(xs[-1] - reference) / scale))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[-1] < 1e-2, errors
    assert np.all((orders > 0.85) & (orders < 1.15)), (errors, orders)


def test_filter_is_exact_for_piecewise_constant_input():
    """The dh_s/dt filter's ZOH step equals the continuous filter under held inputs.

    Plain SMC has the filter as its only state: with the inputs held over
    each period, the continuous block's state at every sample equals the
    discrete one to the integration tolerance, at a period (5 ms) beyond
    forward Euler's stability limit 2 tau = 2 ms.
    """
    ts, steps = 5.0e-3, 6
    cont, disc = FACTORIES["smc"](), FACTORIES["smc"](dt=ts)

    x0 = start(cont) + np.array([0.3, -0.2])
    xs, _ = discrete_run(disc, x0, ts, steps)
    reference = continuous_state(cont, x0, steps * ts, held=steps)
    assert_allclose(xs[-1], reference, rtol=1e-10, atol=1e-12)
    # a forward-Euler filter at this period would have moved far off
    dx = cont.block.update(0.0, x0, signals(0.0), cont.block.pack({}))
    euler = x0 + ts * dx
    assert np.max(np.abs(euler - xs[1])) > 0.1 * np.max(np.abs(xs[1] - x0))


def test_observer_step_solves_the_observer_with_the_held_torque():
    """SMC+DO: sigma_{k+1} is the observer's ODE solved with u_k, q_k, dq_k held.

    ``dsigma/dt = u + C^T dq - G + K_o ((M + J) dq - sigma)`` written with the
    robot's own M, C, G, solved by solve_ivp over one 4 ms period.
    """
    ts, k_o = 4.0e-3, 50.0
    disc = smc_do_controller(ROBOT, dt=ts, observer_gain=k_o, deta="dZ")
    u = signals(0.13)
    q, dq = u[3 * N : 4 * N], u[4 * N : 5 * N]
    sigma = np.array([0.05, -0.02])
    theta = disc.block.pack({})
    torque = disc.block.output(0.0, sigma, u, theta)[:N]
    momentum = (ROBOT.M(q) + np.diag(ROBOT.J)) @ dq
    drive = torque + ROBOT.C(q, dq).T @ dq - ROBOT.G(q)
    sol = solve_ivp(lambda t, s: drive + k_o * (momentum - s), (0.0, ts), sigma,
                    method="DOP853", rtol=1e-13, atol=1e-14)
    assert_allclose(disc.block.update(0.0, sigma, u, theta), sol.y[:, -1], rtol=1e-11)


# -- options ------------------------------------------------------------------------------


@pytest.mark.parametrize(("kind", "delay"), [
    ("smc_rbf", True), ("smc_do", True), ("spc_ffc", True), ("smc_do", 3),
])
def test_delay_applies_the_output_of_an_earlier_sample(kind, delay):
    ts, steps, d = 1.0e-3, 6, int(delay)
    now, later = FACTORIES[kind](dt=ts), FACTORIES[kind](dt=ts, delay=delay)
    assert now.block.feedthrough and not later.block.feedthrough
    nc, ny = now.nstates, now.noutputs
    assert later.state_labels[:nc] == now.state_labels
    tags = ["_held"] if d == 1 else [f"_held{j}" for j in range(1, d + 1)]
    assert later.state_labels[nc:] == [f"{lab.split('[')[0]}{tag}[{lab.split('[')[1]}"
                                       for tag in tags for lab in now.output_labels]
    init = later.block.info["initializer"]
    x0_later = init(signals(0.0))
    x0_now = x0_later[:nc]
    if now.nstates:
        assert_array_equal(x0_now, now.block.info["initializer"](signals(0.0)))
    xs_now, ys_now = discrete_run(now, x0_now, ts, steps)
    xs_later, ys_later = discrete_run(later, x0_later, ts, steps)
    # the held outputs start as those computed from the initial samples
    assert_array_equal(x0_later[nc:], np.tile(ys_now[0], d))
    assert_array_equal(ys_later[d:], ys_now[:-d])
    assert_array_equal(ys_later[:d], np.tile(ys_now[0], (d, 1)))
    assert_array_equal(xs_later[:, :nc], xs_now)
    assert ys_later.shape == (steps, ny)


def encoder(u: np.ndarray, res) -> np.ndarray:
    """The inputs with q and theta read by an encoder of resolution ``res``."""
    v = u.copy()
    res = np.broadcast_to(res, (N,))
    for start_ in (3 * N, 5 * N):
        v[start_ : start_ + N] = np.round(u[start_ : start_ + N] / res) * res
    return v


@pytest.mark.parametrize("kind", ["smc_rbf", "smc_do", "spc_ffc"])
def test_quantised_law_sees_the_encoder_reading(kind):
    ts, res = 1.0e-3, np.array([2 * np.pi / 2**10, 2 * np.pi / 2**12])
    plain, coarse = FACTORIES[kind](dt=ts), FACTORIES[kind](dt=ts, quantisation=res)
    assert_array_equal(coarse.params[f"{coarse.name}.resolution"], res)
    th_p, th_q = plain.block.pack({}), coarse.block.pack({})
    rng = np.random.default_rng(3)
    for _ in range(3):
        x = start(plain) + 0.05 * rng.standard_normal(plain.nstates)
        u = signals(rng.uniform(0, 0.5))
        assert not np.array_equal(encoder(u, res), u)
        assert_array_equal(coarse.block.output(0.0, x, u, th_q),
                           plain.block.output(0.0, x, encoder(u, res), th_p))
        if plain.nstates:
            assert_array_equal(coarse.block.update(0.0, x, u, th_q),
                               plain.block.update(0.0, x, encoder(u, res), th_p))


def test_quantisation_vanishes_with_the_resolution():
    """The quantised output tends to the unquantised one, at most linearly in res."""
    plain = FACTORIES["smc_rbf"](dt=1e-3)
    u, x = signals(0.21), start(FACTORIES["smc_rbf"]())
    y = plain.block.output(0.0, x, u, plain.block.pack({}))
    diffs = []
    for res in (1e-4, 1e-7, 1e-10):
        coarse = FACTORIES["smc_rbf"](dt=1e-3, quantisation=res)
        diffs.append(np.max(np.abs(coarse.block.output(0.0, x, u, coarse.block.pack({})) - y)))
    assert diffs[0] > 0
    # each 1000-fold finer encoder is at least 100 times closer
    assert diffs[1] < diffs[0] / 100 and diffs[2] < max(diffs[1] / 100, 1e-9 * np.max(np.abs(y)))


def test_initial_state_starts_the_filter_at_the_measured_positions():
    res = 1e-2
    cont = FACTORIES["smc_rbf"]()
    coarse = FACTORIES["smc_rbf"](dt=1e-3, quantisation=res)
    u0 = signals(0.0)
    x_q = initial_state(coarse, u0)
    assert_array_equal(u0, signals(0.0))  # the caller's inputs are not quantised in place
    assert_allclose(x_q, initial_state(cont, encoder(signals(0.0), res)), rtol=1e-14)
    assert not np.allclose(x_q, initial_state(cont, signals(0.0)), rtol=1e-6)
    assert_array_equal(coarse.block.info["initializer"](signals(0.0)), x_q)


# -- bad input, pickling ------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["smc_rbf", "smc_do", "spc_ffc"])
@pytest.mark.parametrize(("kwargs", "error", "match"), [
    ({"dt": -1e-3}, ValueError, "dt"),
    ({"dt": np.nan}, ValueError, "dt"),
    ({"dt": np.inf}, ValueError, "dt"),
    ({"dt": "1e-3"}, ValueError, "dt"),
    ({"dt": None}, ValueError, "dt"),
    ({"dt": False}, ValueError, "dt"),
    ({"dt": 1e-3, "quantisation": 0.0}, ValueError, "quantisation"),
    ({"dt": 1e-3, "quantisation": [1e-3, -1e-3]}, ValueError, "quantisation"),
    ({"dt": 1e-3, "quantisation": np.nan}, ValueError, "quantisation"),
    ({"dt": 1e-3, "quantisation": [1e-3, 1e-3, 1e-3]}, ValueError, "quantisation"),
    ({"dt": 1e-3, "quantisation": True}, TypeError, "quantisation"),
    ({"dt": 1e-3, "quantisation": "12 bit"}, TypeError, "quantisation"),
    ({"dt": 1e-3, "delay": "yes"}, ValueError, "delay"),
    ({"dt": 1e-3, "delay": -1}, ValueError, "delay"),
    ({"dt": 1e-3, "delay": 1.5}, ValueError, "delay"),
    ({"dt": 1e-3, "delay": None}, ValueError, "delay"),
    ({"delay": 0.0}, ValueError, "delay"),
    ({"delay": True}, ValueError, "delay needs a discrete controller"),
    ({"quantisation": 1e-3}, ValueError, "quantisation needs a discrete controller"),
])
def test_bad_options_are_named(kind, kwargs, error, match):
    with pytest.raises(error, match=match):
        FACTORIES[kind](**kwargs)


def test_parameters_are_checked_on_override():
    sys = FACTORIES["smc_rbf"](dt=1e-3, quantisation=1e-3)
    with pytest.raises(ValueError, match="smc.Ts.*sampling period"):
        sys.block.pack({"smc.Ts": 2e-3})
    with pytest.raises(ValueError, match="smc.resolution.*positive"):
        sys.block.pack({"smc.resolution": [1e-3, 0.0]})
    # another resolution is a parameter: the same kernel, a different reading
    theta = sys.block.pack({"smc.resolution": 0.5})
    x, u = start(FACTORIES["smc_rbf"]()), signals(0.1)
    plain = FACTORIES["smc_rbf"](dt=1e-3)
    assert_array_equal(sys.block.output(0.0, x, u, theta),
                       plain.block.output(0.0, x, encoder(u, 0.5), plain.block.pack({})))


def test_continuous_blocks_are_unchanged_by_dt_zero():
    a, b = smc_controller(ROBOT), smc_controller(ROBOT, dt=0.0)
    assert b.dt == 0 and list(b.params) == list(a.params)
    x, u = start(a), signals(0.1)
    assert_array_equal(a.block.update(0.0, x, u, a.block.pack({})),
                       b.block.update(0.0, x, u, b.block.pack({})))


@pytest.mark.parametrize("kind", ["smc_rbf", "smc_do", "spc_ffc"])
def test_pickle_round_trip(kind):
    sys = FACTORIES[kind](dt=5e-4, delay=True, quantisation=1e-3)
    first = next(k for k in sys.params if not k.endswith((".Ts", ".resolution", ".p")))
    sys.params[first] = sys.params[first] * 1.5
    back = pickle.loads(pickle.dumps(sys))
    assert back.dt == 5e-4 and back.state_labels == sys.state_labels
    assert not back.block.feedthrough
    for key in sys.params:
        assert_array_equal(back.params[key], sys.params[key])
    x = sys.block.info["initializer"](signals(0.0)) + 0.01
    u = signals(0.05)
    th, th_back = sys.block.pack(sys.params), back.block.pack(back.params)
    assert_array_equal(back.block.update(0.0, x, u, th_back), sys.block.update(0.0, x, u, th))


@pytest.mark.parametrize("options", [{}, {"delay": True}])
def test_python_control_steps_the_block_as_the_kernels_do(options):
    """input_output_response of the discrete block: x[k+1] = update, y[k] = output."""
    import control as ct

    ts, steps = 1.0e-3, 6
    sys = FACTORIES["smc_rbf"](dt=ts, quantisation=1e-3, **options)
    x0 = sys.block.info["initializer"](signals(0.0))
    time = ts * np.arange(steps)
    u = np.array([signals(t) for t in time]).T
    resp = ct.input_output_response(sys, time, u, x0)
    xs, ys = discrete_run(sys, x0, ts, steps)
    assert_allclose(resp.states, xs[:-1].T, rtol=1e-13, atol=1e-13)
    assert_allclose(resp.outputs, ys.T, rtol=1e-13, atol=1e-13)


def test_each_state_group_must_declare_its_discretisation():
    from fjctl.contract import Contract, Param, States
    from fjctl.digital.controllers import describe, discrete_kernels

    contract = Contract("lag", [Param("tau", "time constant")], [States("y", "filtered")])
    with pytest.raises(ValueError, match="'y' declares no discretisation"):
        discrete_kernels(lambda rk: (None, None, None), None, contract, {"n": 2}, ["x[0]"],
                         quantised=False, delayed=False)
    text = describe(FACTORIES["smc_do"](dt=1e-3))
    assert "sigma: exact_linear" in text and "hs_filt: exact_linear" in text
    assert "W_s: euler" in describe(FACTORIES["smc_rbf"](dt=1e-3))
