"""Tests for the analytic desired trajectories and their python-control block."""

from __future__ import annotations

import copy
import pickle

import control as ct
import numpy as np
import pytest
from numpy.testing import assert_allclose

from fjctl import reference as R

TIMES = (0.0, 0.013, 0.1, 0.37, 1.0, 2.5, 5.5, 9.99)


def random_trajectory(rng: np.random.Generator, n: int, k: int, p: int) -> R.Trajectory:
    return R.Trajectory(
        rng.uniform(-0.5, 0.5, (n, k)),
        rng.uniform(-20.0, 20.0, (n, k)),
        rng.uniform(-np.pi, np.pi, (n, k)),
        rng.uniform(-1.0, 1.0, n),
        rng.uniform(-0.3, 0.3, (n, p)),
    )


CASES = [(2, 1, 0), (3, 4, 0), (1, 0, 5), (4, 3, 4), (2, 2, 1), (2, 0, 0)]


@pytest.fixture(params=CASES, ids=[f"n{n}-K{k}-P{p}" for n, k, p in CASES])
def trajectory(request) -> R.Trajectory:
    n, k, p = request.param
    return random_trajectory(np.random.default_rng(1000 * n + 10 * k + p), n, k, p)


# --- the paper's trajectories, against the printed formulas ----------------------------------


@pytest.mark.parametrize("t", TIMES)
def test_paper_trajectory_74(t):
    a, w = 1.0 / (5.0 * np.pi), 5.0 * np.pi
    phases = np.array([np.pi / 6.0, np.pi / 7.0])
    qd, dqd, ddqd = R.paper_trajectory_74().evaluate(t)
    assert_allclose(qd, a * np.sin(w * t + phases), rtol=1e-13, atol=1e-15)
    # d/dt [sin(5 pi t + phi) / (5 pi)] = cos(5 pi t + phi)
    assert_allclose(dqd, np.cos(w * t + phases), rtol=1e-13, atol=1e-13)
    assert_allclose(ddqd, -5.0 * np.pi * np.sin(w * t + phases), rtol=1e-13, atol=1e-12)


@pytest.mark.parametrize("t", TIMES)
def test_paper_trajectory_75(t):
    qd, dqd, ddqd = R.paper_trajectory_75().evaluate(t)
    expected = np.sin(10.0 * np.pi * t) / (10.0 * np.pi)
    assert_allclose(qd, [expected, expected], rtol=1e-13, atol=1e-15)
    assert_allclose(dqd, np.full(2, np.cos(10.0 * np.pi * t)), rtol=1e-13, atol=1e-13)
    assert_allclose(ddqd, np.full(2, -10.0 * np.pi * np.sin(10.0 * np.pi * t)), atol=1e-11)


def test_paper_trajectory_74_known_values():
    # At t = 0: q_d = sin(pi/6) / (5 pi) = 1 / (10 pi) for link 1.
    qd, dqd, _ = R.paper_trajectory_74().evaluate(0.0)
    assert_allclose(qd[0], 1.0 / (10.0 * np.pi), rtol=1e-15)
    assert_allclose(dqd[0], np.sqrt(3.0) / 2.0, rtol=1e-15)
    assert R.paper_trajectory_74().n == 2


# --- derivatives, vectorisation ------------------------------------------------------------


def test_derivatives_match_central_differences(trajectory):
    # Fourth-order central differences; h balances truncation (h^4 * 20^5)
    # against rounding (eps / h) for frequencies up to 20 rad/s.
    h = 1e-3

    def d(f, t):
        return (-f(t + 2 * h) + 8 * f(t + h) - 8 * f(t - h) + f(t - 2 * h)) / (12 * h)

    def q(t):
        return trajectory.evaluate(t)[0]

    def dq(t):
        return trajectory.evaluate(t)[1]

    for t in (0.0, 0.31, 1.7, 4.2):
        _, dqd, ddqd = trajectory.evaluate(t)
        assert_allclose(d(q, t), dqd, rtol=1e-6, atol=1e-6)
        assert_allclose(d(dq, t), ddqd, rtol=1e-6, atol=1e-5)


def test_evaluate_many_matches_evaluate(trajectory):
    ts = np.linspace(-1.0, 6.0, 57)
    many = trajectory.evaluate_many(ts)
    for arr in many:
        assert arr.shape == (trajectory.n, ts.size)
    for j, t in enumerate(ts):
        for got, want in zip(many, trajectory.evaluate(t), strict=True):
            assert_allclose(got[:, j], want, rtol=1e-12, atol=1e-12)


def test_evaluate_many_empty_times():
    qd, dqd, ddqd = R.paper_trajectory_74().evaluate_many(np.zeros(0))
    assert qd.shape == dqd.shape == ddqd.shape == (2, 0)


def test_polynomial_exact():
    traj = R.polynomial([[1.0, -2.0, 0.5, 3.0], [0.0, 0.0, 0.0, 0.0]])
    t = 1.3
    qd, dqd, ddqd = traj.evaluate(t)
    assert_allclose(qd, [1.0 - 2.0 * t + 0.5 * t**2 + 3.0 * t**3, 0.0], rtol=1e-14)
    assert_allclose(dqd, [-2.0 + t + 9.0 * t**2, 0.0], rtol=1e-14)
    assert_allclose(ddqd, [1.0 + 18.0 * t, 0.0], rtol=1e-14)


def test_sinusoid_frequency_hz_equals_omega():
    a = R.sinusoid([0.1, 0.2], frequency_hz=[0.5, 2.0], phase=0.3, offset=[1.0, -1.0])
    b = R.sinusoid([0.1, 0.2], omega=[np.pi, 4.0 * np.pi], phase=[0.3, 0.3], offset=[1.0, -1.0])
    for t in (0.0, 0.77):
        for x, y in zip(a.evaluate(t), b.evaluate(t), strict=True):
            assert_allclose(x, y, rtol=1e-15, atol=1e-15)
    assert_allclose(a.evaluate(0.0)[0], [1.0 + 0.1 * np.sin(0.3), -1.0 + 0.2 * np.sin(0.3)])


def test_add_sums_components():
    t = 0.42
    a = R.paper_trajectory_74()
    b = R.polynomial([[0.1, 0.2, 0.3], [0.0, -1.0, 0.0]])
    c = R.sinusoid([0.05, 0.0], omega=3.0, offset=[0.5, 0.25])
    total = a + b + c
    assert total.amplitudes.shape == (2, 2)
    assert total.poly.shape == (2, 3)
    parts = [x.evaluate(t) for x in (a, b, c)]
    for j, got in enumerate(total.evaluate(t)):
        assert_allclose(got, sum(p[j] for p in parts), rtol=1e-14, atol=1e-15)


def test_add_rejects_mismatched_joints_and_non_trajectories():
    with pytest.raises(ValueError, match="same number of joints"):
        R.paper_trajectory_74() + R.polynomial([[1.0]])
    with pytest.raises(TypeError):
        R.paper_trajectory_74() + 1.0


# --- immutability and validation -------------------------------------------------------------


def test_trajectory_is_immutable_and_copies_inputs():
    amp = np.array([[0.1], [0.2]])
    traj = R.Trajectory(amp, [[1.0], [2.0]])
    amp[0, 0] = 99.0
    assert traj.amplitudes[0, 0] == 0.1
    with pytest.raises(AttributeError):
        traj.amplitudes = amp
    with pytest.raises(AttributeError, match="immutable"):
        traj.extra = 1
    for arr in traj.kernel_args():
        with pytest.raises(ValueError, match="read-only"):
            arr[...] = 0.0


def test_trajectory_pickles_and_copies():
    traj = R.paper_trajectory_74() + R.polynomial([[0.0, 1.0], [2.0, 0.0]])
    clone = pickle.loads(pickle.dumps(traj))
    for a, b in zip(clone.kernel_args(), traj.kernel_args(), strict=True):
        assert_allclose(a, b, rtol=0, atol=0)
        assert not a.flags.writeable
    assert copy.copy(traj) is traj
    assert copy.deepcopy(traj) is traj


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"amplitudes": [0.1, 0.2]}, "amplitudes must have shape"),
        ({"amplitudes": np.zeros((0, 1)), "omegas": np.zeros((0, 1))}, "at least one joint"),
        ({"amplitudes": [[np.nan], [0.1]]}, "amplitudes must contain only finite"),
        ({"omegas": [[1.0, 2.0], [1.0, 2.0]]}, "omegas must have shape"),
        ({"omegas": [[np.inf], [1.0]]}, "omegas must contain only finite"),
        ({"phases": [[0.0]]}, "phases must have shape"),
        ({"offsets": [0.0, 0.0, 0.0]}, "offsets must have shape"),
        ({"offsets": [[0.0, 0.0]]}, "offsets must have shape"),
        ({"poly": [[1.0, 2.0]]}, "poly must have shape"),
        ({"poly": [1.0, 2.0]}, r"poly must have shape \(n, P\)"),
        ({"poly": [[1.0], [np.nan]]}, "poly must contain only finite"),
    ],
)
def test_trajectory_validation(kwargs, match):
    args = {"amplitudes": [[0.1], [0.2]], "omegas": [[1.0], [2.0]]} | kwargs
    with pytest.raises(ValueError, match=match):
        R.Trajectory(**args)


@pytest.mark.parametrize(
    ("call", "match"),
    [
        (lambda: R.sinusoid([0.1, 0.2]), "exactly one of frequency_hz and omega"),
        (lambda: R.sinusoid([0.1], frequency_hz=1.0, omega=1.0), "exactly one"),
        (lambda: R.sinusoid([[0.1]], omega=1.0), "amplitude must have shape"),
        (lambda: R.sinusoid([0.1, 0.2], omega=[1.0, 2.0, 3.0]), "omega must be a scalar"),
        (lambda: R.sinusoid([0.1, 0.2], frequency_hz=np.nan), "frequency_hz must contain"),
        (lambda: R.sinusoid([0.1, 0.2], omega=1.0, phase=[0.0] * 3), "phase must be"),
        (lambda: R.sinusoid([0.1, 0.2], omega=1.0, offset=np.inf), "offset must contain"),
        (lambda: R.polynomial([1.0, 2.0]), r"coefficients must have shape \(n, P\)"),
        (lambda: R.polynomial([[1.0, np.inf]]), "coefficients must contain only finite"),
    ],
)
def test_constructor_validation(call, match):
    with pytest.raises(ValueError, match=match):
        call()


@pytest.mark.parametrize(
    ("t", "match"),
    [
        (np.nan, "t must be finite"),
        (np.inf, "t must be finite"),
        ([0.1, 0.2], "t must be a scalar"),
    ],
)
def test_evaluate_validation(t, match):
    with pytest.raises(ValueError, match=match):
        R.paper_trajectory_74().evaluate(t)


@pytest.mark.parametrize(
    ("t", "match"),
    [
        (0.5, "t must have shape"),
        (np.zeros((2, 2)), "t must have shape"),
        ([0.0, np.nan], "t must contain only finite"),
    ],
)
def test_evaluate_many_validation(t, match):
    with pytest.raises(ValueError, match=match):
        R.paper_trajectory_74().evaluate_many(t)


# --- the python-control block ----------------------------------------------------------------


def test_reference_system_signals():
    sys = R.reference_system(R.paper_trajectory_74(), name="ref")
    assert sys.name == "ref"
    assert sys.ninputs == 0 and sys.nstates == 0 and sys.noutputs == 6
    assert sys.output_labels == ["qd[0]", "qd[1]", "dqd[0]", "dqd[1]", "ddqd[0]", "ddqd[1]"]
    assert sys.isctime(strict=True)
    # The trajectory arrays are prefixed parameters (overridable per simulation).
    assert sorted(sys.params) == [
        "ref.amplitudes", "ref.offsets", "ref.omegas", "ref.phases", "ref.poly",
    ]


def test_reference_system_response_matches_evaluate():
    traj = R.paper_trajectory_74() + R.polynomial([[0.0, 0.1], [0.2, 0.0]])
    sys = R.reference_system(traj)
    ts = np.linspace(0.0, 2.0, 201)
    resp = ct.input_output_response(sys, ts)
    qd, dqd, ddqd = traj.evaluate_many(ts)
    assert_allclose(resp.outputs, np.vstack((qd, dqd, ddqd)), rtol=1e-13, atol=1e-13)
    assert_allclose(resp.outputs[sys.output_index["ddqd[1]"]], ddqd[1], rtol=1e-13)


def test_reference_output_function_has_no_side_effects():
    traj = R.paper_trajectory_75()
    sys = R.reference_system(traj)
    before = [a.copy() for a in traj.kernel_args()]
    y1 = sys.output(0.3, [], [], params={"qd": 5.0})
    y2 = sys.output(0.3, [], [])
    assert_allclose(y1, y2, rtol=0, atol=0)
    for a, b in zip(before, traj.kernel_args(), strict=True):
        assert_allclose(a, b, rtol=0, atol=0)


def test_reference_interconnected_with_integrator():
    # x' = dq_d with x(0) = q_d(0) must reproduce q_d(t) through the ODE solver;
    # it checks the wiring by name and the consistency of q_d and dq_d.
    traj = R.paper_trajectory_74()
    ref = R.reference_system(traj, name="ref")
    integ = ct.nlsys(
        lambda t, x, u, params: u,
        lambda t, x, u, params: x,
        inputs=["dqd[0]", "dqd[1]"],
        states=["x[0]", "x[1]"],
        outputs=["x[0]", "x[1]"],
        name="integ",
    )
    loop = ct.interconnect(
        [ref, integ],
        inputs=[],
        outputs=["x[0]", "x[1]", "qd[0]", "qd[1]"],
        ignore_outputs=["ddqd[0]", "ddqd[1]"],
        name="loop",
    )
    assert loop.ninputs == 0 and loop.nstates == 2
    ts = np.linspace(0.0, 1.0, 101)
    resp = ct.input_output_response(
        loop, ts, X0=traj.evaluate(0.0)[0], solve_ivp_kwargs={"rtol": 1e-10, "atol": 1e-12}
    )
    qd = traj.evaluate_many(ts)[0]
    assert_allclose(resp.outputs[:2], qd, rtol=0, atol=1e-8)
    assert_allclose(resp.outputs[2:], qd, rtol=1e-13, atol=1e-15)


def test_reference_with_unspecified_timebase_fits_discrete_loop():
    traj = R.paper_trajectory_75()
    ref = R.reference_system(traj, name="ref", dt=None)
    hold = ct.nlsys(
        lambda t, x, u, params: u,
        lambda t, x, u, params: x,
        inputs=["qd[0]"],
        states=["z"],
        outputs=["z"],
        name="hold",
        dt=0.01,
    )
    loop = ct.interconnect([ref, hold], inputs=[], outputs=["z"], check_unused=False)
    assert loop.dt == 0.01
    ts = np.arange(0, 20) * 0.01
    resp = ct.input_output_response(loop, ts, X0=0.0)
    # z[k+1] = qd[0](t_k): a one-step delay of the sampled reference.
    z = resp.outputs.reshape(-1)  # zero inputs, one output: not squeezed to 1-D
    assert_allclose(z[1:], traj.evaluate_many(ts[:-1])[0][0], rtol=1e-13, atol=1e-15)


def test_trajectory_of_roundtrip_and_copies():
    traj = R.paper_trajectory_74()
    sys = R.reference_system(traj)
    assert R.trajectory_of(sys) is traj
    assert sys.trajectory is traj
    assert R.trajectory_of(sys.copy(name="ref2")) is traj
    with pytest.raises(TypeError, match="reference_system"):
        R.trajectory_of(ct.rss(2, 1, 1))


def test_reference_system_rejects_non_trajectory():
    with pytest.raises(TypeError, match="trajectory must be a Trajectory"):
        R.reference_system(np.zeros(2))
