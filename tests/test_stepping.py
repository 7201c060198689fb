"""The compiled stepping loop of sampled-data loops (fjctl.integrators.step_samples).

``fjctl.simulate`` steps a fused discrete loop in compiled code, in chunks
(``fjctl.closedloop.sampled.step_fused``).  The reference is the loop in
Python it replaced (``_steps`` driven by the same fused evaluation, kept as
``_step_fused_in_python``): the responses must be equal to the bit, and the
runs must stop with the same exception at the same sample, for bounds,
non-finite states and budgets.  The loop itself is also checked against
closed forms on a scalar map and against an independent Python iteration
of a small hand-written loop.
"""

from __future__ import annotations

import control as ct
import numba
import numpy as np
import pytest
from diagram_catalogue import CATALOGUE, Case, random_diagram
from numpy.testing import assert_allclose

import fjctl
from fjctl.blocks import KernelBlock, KernelSystem
from fjctl.closedloop import SimulationError, SolverSettings
from fjctl.closedloop import sampled as sampled_module
from fjctl.closedloop.sampled import _step_fused_in_python, sample_times, step_fused
from fjctl.fused import fuse
from fjctl.integrators import (
    IntegrationLimits,
    IntegrationStopped,
    step_samples,
    stepping_loop,
)
from fjctl.integrators.common import FINISHED, OUT_OF_BOUNDS, RUNNING

# -- a scalar map with a closed form: x[k+1] = TH[0] x[k], y[k] = (x[k][0], t_k) ------------


@numba.njit
def _geometric(t, x, u, TH):
    y = np.empty(2)
    y[0] = x[0]
    y[1] = t
    return TH[0] * x, y


def _buffers(n_samples: int, stride: int, n: int = 2, p: int = 2):
    columns = (n_samples - 1) // stride + 1
    return np.empty((n, columns)), np.empty((p, columns))


def test_a_geometric_map_is_recorded_in_closed_form():
    times = np.arange(11) * 0.5
    x0 = np.array([1.0, -3.0])
    x = x0.copy()
    states, outputs = _buffers(times.size, 3)
    status, k, index = step_samples(_geometric, times, 3, x, np.array([2.0]),
                                    np.full(2, np.inf), states, outputs, 0, 100)
    assert (status, k, index) == (FINISHED, 11, -1)
    kept = np.arange(0, 11, 3)
    assert_allclose(states, x0[:, None] * 2.0 ** kept, rtol=0, atol=0)
    assert_allclose(outputs, np.vstack([2.0 ** kept, times[kept]]), rtol=0, atol=0)
    # the last sample's next state is not taken: x holds the state of sample 10
    assert_allclose(x, x0 * 2.0**10, rtol=0, atol=0)


def test_chunks_resume_where_they_stopped():
    times = np.arange(23) * 0.1
    whole_s, whole_o = _buffers(times.size, 4)
    x = np.array([1.0, 0.5])
    step_samples(_geometric, times, 4, x, np.array([0.9]), np.full(2, np.inf),
                 whole_s, whole_o, 0, 1000)
    for chunk in (1, 3, 4, 5):
        states, outputs = _buffers(times.size, 4)
        x, k, calls = np.array([1.0, 0.5]), 0, 0
        while True:
            status, k_next, _ = step_samples(_geometric, times, 4, x, np.array([0.9]),
                                             np.full(2, np.inf), states, outputs, k, chunk)
            calls += 1
            assert k_next == min(k + chunk, times.size)
            k = k_next
            if status == FINISHED:
                break
            assert status == RUNNING
        assert calls == -(-times.size // chunk)
        assert np.array_equal(states, whole_s) and np.array_equal(outputs, whole_o)
    # no steps asked for: nothing moves
    x = np.array([1.0, 0.5])
    assert step_samples(_geometric, times, 4, x, np.array([0.9]), np.full(2, np.inf),
                        *_buffers(times.size, 4), 7, 0) == (RUNNING, 7, -1)
    assert_allclose(x, [1.0, 0.5], rtol=0, atol=0)


def test_the_first_state_beyond_its_bound_stops_the_loop():
    times = np.arange(50) * 1.0
    x = np.array([1.0, 0.25])
    states, outputs = _buffers(times.size, 1)
    bound = np.array([np.inf, 100.0])
    status, k, index = step_samples(_geometric, times, 1, x, np.array([2.0]), bound,
                                    states, outputs, 0, 1000)
    # 0.25 * 2**k > 100 first for k = 9 (128); x[0] = 2**9 has no bound
    assert (status, k, index) == (OUT_OF_BOUNDS, 9, 1)
    assert_allclose(x, [2.0**9, 0.25 * 2.0**9], rtol=0, atol=0)
    assert_allclose(states[1, :9], 0.25 * 2.0 ** np.arange(9), rtol=0, atol=0)
    # a NaN fails every bound, an infinite one too
    x = np.array([1.0, 1.0])
    status, k, index = step_samples(_geometric, times, 1, x, np.array([np.nan]),
                                    np.full(2, np.inf), states, outputs, 0, 1000)
    assert (status, k, index) == (OUT_OF_BOUNDS, 1, 0)
    assert np.all(np.isnan(x))


@pytest.mark.parametrize("change, error, match", [
    ({"fun": lambda t, x, u, th: (x, x)}, TypeError, "fun must be a numba-compiled function"),
    ({"TH": [0.5]}, TypeError, "TH must be a numpy array, got list"),
    ({"times": np.arange(11)}, TypeError, "times must be a C-contiguous float64"),
    ({"x": np.zeros((2, 5))[:, 0]}, TypeError, "x must be a C-contiguous float64"),
    ({"states": np.zeros((4, 2)).T}, TypeError, "states must be a C-contiguous float64"),
    ({"stride": 1.0}, TypeError, "stride must be an integer"),
    ({"stride": 0}, ValueError, "stride must be >= 1"),
    ({"max_steps": -1}, ValueError, "max_steps must be >= 0"),
    ({"k0": 12}, ValueError, r"k0 must be <= len\(times\) = 11"),
    ({"k0": -1}, ValueError, "k0 must be >= 0"),
    ({"times": np.zeros(0)}, ValueError, "times must hold at least one sample time"),
    ({"bound": np.full(3, np.inf)}, ValueError, r"bound must have the shape of x \(2,\)"),
    ({"states": np.empty((2, 10))}, ValueError, r"states must have shape \(2, 11\)"),
    ({"outputs": np.empty((2, 4))}, ValueError, "outputs must have 11 columns"),
    # one output row instead of the two the map returns: checked in the loop
    ({"outputs": np.empty((1, 11))}, ValueError, "fun must return the next state"),
])
def test_bad_arguments_are_named(change, error, match):
    args = {"fun": _geometric, "times": np.arange(11) * 1.0, "stride": 1,
            "x": np.ones(2), "TH": np.array([0.5]), "bound": np.full(2, np.inf),
            "states": np.empty((2, 11)), "outputs": np.empty((2, 11)), "k0": 0,
            "max_steps": 100}
    args.update(change)
    with pytest.raises(error, match=match):
        step_samples(**args)


# -- a small hand-written sampled loop, with an independent Python iteration ----------------

TS = 0.01


def _plant_update(t, x, u, theta):
    a = theta[0][0]
    out = np.empty(2)
    out[0] = x[0] + a * x[1]
    out[1] = 0.9 * x[1] + a * (1.0 + 0.5 * np.sin(t)) * u[0]
    return out


def _plant_output(t, x, u, theta):
    return x.copy()


def _law_output(t, x, u, theta):
    # a growing excitation (t/2 sin 3t) keeps the loop moving for the whole run
    out = np.empty(1)
    out[0] = -theta[0][0] * u[0] - 0.5 * u[1] + x[0] + 0.5 * t * np.sin(3.0 * t)
    return out


def _law_update(t, x, u, theta):
    out = np.empty(1)
    out[0] = 0.5 * x[0] + 0.1 * u[2] - 0.05 * u[0]
    return out


def _small_loop(gain: float = 2.0) -> ct.InterconnectedSystem:
    plant = KernelSystem(KernelBlock(
        name="p", states=["x[0]", "x[1]"], inputs=["u[0]"], outputs=["y[0]", "y[1]"],
        update=numba.njit(_plant_update), output=numba.njit(_plant_output),
        params={"a": [TS]}, feedthrough=False, jit=True, dt=TS,
        state_bound=np.array([50.0, 50.0])))
    law = KernelSystem(KernelBlock(
        name="c", states=["m[0]"], inputs=["y[0]", "y[1]", "u_applied[0]"], outputs=["u[0]"],
        update=numba.njit(_law_update), output=numba.njit(_law_output), params={"k": [gain]},
        feedthrough=True, jit=True, dt=TS, direct_inputs=["y[0]", "y[1]"]))
    return ct.interconnect(
        [plant, law],
        connections=[["p.u[0]", "c.u[0]"], ["c.y[0]", "p.y[0]"], ["c.y[1]", "p.y[1]"],
                     ["c.u_applied[0]", "c.u[0]"]],
        inplist=[], outlist=["p.y[0]", "p.y[1]", "c.u[0]"], outputs=["y[0]", "y[1]", "u[0]"],
        name="small")


def _small_loop_by_hand(times: np.ndarray, x0: np.ndarray, gain: float) -> np.ndarray:
    """States of :func:`_small_loop`, iterated in plain Python from the equations."""
    x = np.array(x0, dtype=float)
    out = np.empty((3, times.size))
    for k, t in enumerate(times):
        out[:, k] = x
        u = -gain * x[0] - 0.5 * x[1] + x[2] + 0.5 * t * np.sin(3.0 * t)
        x = np.array([x[0] + TS * x[1], 0.9 * x[1] + TS * (1.0 + 0.5 * np.sin(t)) * u,
                      0.5 * x[2] + 0.1 * u - 0.05 * x[0]])
    return out


X0 = np.array([1.0, -0.5, 0.2])
#: 2501 samples: two chunk boundaries of the compiled loop (1024 samples each).
T_SMALL = 25.0


@pytest.fixture(scope="module")
def small():
    loop = _small_loop()
    return loop, fuse(loop)


@pytest.fixture(scope="module")
def unstable():
    loop = _small_loop(gain=2000.0)
    return loop, fuse(loop)


def _both(loop, fused, T, x0, limits=None, stride=1, params=None):
    times, _ = sample_times(T, fused.dt, None)
    limits = IntegrationLimits() if limits is None else limits
    out = []
    for stepper in (step_fused, _step_fused_in_python):
        out.append(stepper(loop, fused, times, stride, x0, dict(params or {}), limits))
    return out


def _stops(loop, fused, T, x0, limits, params=None):
    """The IntegrationStopped of the compiled and of the Python loop."""
    times, _ = sample_times(T, fused.dt, None)
    stops = []
    for stepper in (step_fused, _step_fused_in_python):
        with pytest.raises(IntegrationStopped) as info:
            stepper(loop, fused, times, 1, x0, dict(params or {}), limits)
        stops.append(info.value)
    return stops


def _same_stop(a: IntegrationStopped, b: IntegrationStopped) -> None:
    assert str(a) == str(b)
    assert (a.reason, a.t, a.index, a.bound) == (b.reason, b.t, b.index, b.bound)
    assert a.value == b.value or (np.isnan(a.value) and np.isnan(b.value))


@pytest.mark.parametrize("stride", [1, 3])
def test_the_small_loop_equals_the_python_loop_and_its_equations(small, stride):
    loop, fused = small
    (compiled, n_c), (python, n_p) = _both(loop, fused, T_SMALL, X0, stride=stride)
    assert n_c == n_p == 2501
    assert np.array_equal(compiled.time, python.time)
    assert np.array_equal(compiled.states, python.states)
    assert np.array_equal(compiled.outputs, python.outputs)
    times = np.arange(2501) * TS
    by_hand = _small_loop_by_hand(times, X0, 2.0)[:, ::stride]
    assert_allclose(compiled.states, by_hand, rtol=1e-12, atol=1e-14)
    assert np.max(np.abs(compiled.states[:, -50:])) > 1e-3  # still moving at the end


def test_chunk_boundaries_anywhere_change_nothing(small, monkeypatch):
    loop, fused = small
    (reference, _), _ = _both(loop, fused, T_SMALL, X0, stride=3)
    for chunk in (1, 7, 1000):
        monkeypatch.setattr(sampled_module, "_CHUNK", chunk)
        (chunked, steps), _ = _both(loop, fused, T_SMALL, X0, stride=3)
        assert steps == 2501
        assert np.array_equal(chunked.states, reference.states)
        assert np.array_equal(chunked.outputs, reference.outputs)


def test_a_tight_bound_stops_both_loops_at_the_same_sample(small):
    loop, fused = small
    (full, _), _ = _both(loop, fused, T_SMALL, X0)
    # a bound on x[1] first crossed after the first chunk, found from the run
    late = np.abs(full.states[1])
    bound = 0.5 * (late[:1500].max() + late.max())
    assert late.max() > late[:1500].max()
    first = int(np.argmax(late > bound))
    assert first > 1500
    limits = IntegrationLimits(state_bound=np.array([np.inf, bound, np.inf]))
    compiled, python = _stops(loop, fused, T_SMALL, X0, limits)
    _same_stop(compiled, python)
    assert compiled.reason == "bound" and compiled.index == 1
    assert compiled.t == full.time[first] and compiled.value == full.states[1, first]


def test_an_unstable_gain_diverges_at_the_same_sample(unstable):
    loop, fused = unstable
    plant_bounds = IntegrationLimits(state_bound=np.array([50.0, 50.0, np.inf]))
    compiled, python = _stops(loop, fused, 5.0, X0, plant_bounds)
    _same_stop(compiled, python)
    assert compiled.reason == "bound" and compiled.t > 0
    # without bounds the states overflow: the first non-finite one is named
    compiled, python = _stops(loop, fused, 100.0, X0, IntegrationLimits())
    _same_stop(compiled, python)
    assert compiled.reason == "non-finite"


def test_simulate_raises_the_python_loops_error(unstable, monkeypatch):
    loop, fused = unstable
    messages = []
    for stepper in (step_fused, _step_fused_in_python):
        monkeypatch.setattr(sampled_module, "step_fused", stepper)
        with pytest.raises(SimulationError, match=r"diverging: state 'x\[\d\]' of block 'p'") \
                as info:
            fjctl.simulate(fused, 5.0, X0)
        messages.append(str(info.value))
    assert messages[0] == messages[1]


def test_budgets_stop_both_loops_at_the_same_sample(small):
    loop, fused = small
    # wall time: checked after every 1024 samples, so the first check stops the run
    compiled, python = _stops(loop, fused, T_SMALL, X0, IntegrationLimits(max_wall_time=1e-9))
    assert compiled.reason == python.reason == "wall_time"
    assert compiled.t == python.t == pytest.approx(1023 * TS, rel=1e-12)
    # evaluations: the check after 2048 samples is the first past 1500
    compiled, python = _stops(loop, fused, T_SMALL, X0, IntegrationLimits(max_rhs_calls=1500))
    _same_stop(compiled, python)
    assert compiled.used == 2048 and compiled.t == pytest.approx(2047 * TS, rel=1e-12)


def test_the_wall_time_budget_stops_a_simulation(small):
    _, fused = small
    with pytest.raises(SimulationError, match=r"wall-time budget exhausted: .* by t = 10\.23 s "
                                              r"of 2000 s"):
        fjctl.simulate(fused, 2000.0, X0, solver=SolverSettings(max_wall_time=1e-9))


class _Failure(RuntimeError):
    pass


def test_a_python_block_runs_and_raises_through_the_compiled_loop():
    # a python-control block in the fused loop is called from compiled code in Python;
    # its exception reaches the caller through the compiled stepping loop
    failing = {"after": np.inf}

    def update(t, x, u, params):
        if t > failing["after"]:
            raise _Failure(f"law failed at t = {t:.4g} s")
        return 0.5 * x - 0.05 * u[0]

    def output(t, x, u, params):
        return -2.0 * u[0] - 0.5 * u[1] + x[0] + 0.5 * t * np.sin(3.0 * t)

    plant = _small_loop().syslist[0]
    law = ct.nlsys(update, output, states=["m"], inputs=["y[0]", "y[1]"], outputs=["u[0]"],
                   dt=TS, name="c")
    loop = ct.interconnect([plant, law], connections=[
        ["p.u[0]", "c.u[0]"], ["c.y[0]", "p.y[0]"], ["c.y[1]", "p.y[1]"]],
        inplist=[], outlist=["p.y[0]", "c.u[0]"], name="mixed")
    fused = fuse(loop)
    assert fused.fusion_report()["python"] == ["c"]
    (compiled, _), (python, _) = _both(loop, fused, 15.0, X0)
    assert np.array_equal(compiled.states, python.states)
    assert np.array_equal(compiled.outputs, python.outputs)
    failing["after"] = 12.345
    times, _ = sample_times(15.0, TS, None)
    messages = []
    for stepper in (step_fused, _step_fused_in_python):
        with pytest.raises(_Failure) as info:
            stepper(loop, fused, times, 1, X0, {}, IntegrationLimits())
        messages.append(str(info.value))
    assert messages[0] == messages[1] == "law failed at t = 12.35 s"


def test_the_loop_is_compiled_once_for_every_diagram(small, unstable):
    loop = stepping_loop()
    assert loop is stepping_loop()
    # one specialisation, whatever evaluation it is given
    assert len(loop.signatures) == 1
    _both(*small, 0.05, X0)
    _both(*unstable, 0.05, X0)
    assert len(loop.signatures) == 1


# -- the sampled diagrams of the catalogue ------------------------------------------------------

#: Sampled diagrams stepped in the default run: each compiles for tens of seconds at
#: NUMBA_OPT=0 (once per process: tests/test_fused_differential.py compiles the same ones),
#: and the EKF loop holds every discrete block type and option.
FAST = ("sampled_ekf_loop", "random1_sampled")
SAMPLED = sorted(name for name in CATALOGUE if name.startswith("sampled_")) + [
    f"random{seed}_sampled" for seed in (0, 1, 2)]


def _sampled_case(name: str) -> Case:
    if name in CATALOGUE:
        return CATALOGUE[name]()
    return random_diagram(int(name.removeprefix("random").removesuffix("_sampled")), dt=1e-4)


@pytest.mark.parametrize("name", [
    name if name in FAST else pytest.param(name, marks=pytest.mark.slow) for name in SAMPLED])
def test_sampled_diagrams_equal_the_python_loop(name, monkeypatch):
    case = _sampled_case(name)
    fused = fuse(case.diagram)
    # 0.12 s at Ts = 0.1 ms: 1201 samples, across a chunk boundary
    monkeypatch.setattr(sampled_module, "step_fused", _step_fused_in_python)
    python = fjctl.simulate(fused, 0.12, case.x0, params=case.params)
    monkeypatch.undo()
    compiled = fjctl.simulate(fused, 0.12, case.x0, params=case.params)
    assert compiled.rhs_calls == python.rhs_calls == 1201
    assert np.array_equal(compiled.time, python.time)
    assert np.array_equal(compiled.states, python.states)
    assert np.array_equal(compiled.outputs, python.outputs)
    # a recording rate (stride 3, not a divisor of the chunk): every third sample of the same run
    sparse = fjctl.simulate(fused, 0.12, case.x0, params=case.params, rate=1.0 / (3 * fused.dt))
    assert sparse.solver["stride"] == 3
    assert np.array_equal(sparse.states, python.states[:, ::3])
    assert np.array_equal(sparse.outputs, python.outputs[:, ::3])
