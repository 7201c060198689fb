"""A 60 s soak of the reproduction's SMC+RBF+EKF loop (slow).

The loop of :func:`fjctl.experiments.runs.tracking_run` with ``with_ekf=True``
and the per-sample covariances (``reading="per_sample"``): the paper's
controller on the 20 %-heavier arm, fed by the new-state EKF with (47), which
sees motor positions with seeded uniform noise; the disturbance torques of
Section 7 act during 5.5-6.5 s.  Simulated twice from one compiled loop:

* with the paper's weight law (35), whose drift is measured and must exist
  (so that the comparison below means something);
* with sigma-modification on both networks (a parameter override: the same
  compiled kernel), whose weights must stop growing.

Along both runs the plant and the estimate stay bounded and the EKF
covariance stays positive definite at every output sample.  The measured
numbers are printed (``pytest -m slow -s tests/test_soak.py``) and recorded
as test properties.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.slow

HORIZON = 60.0
#: Leakage of the robust run (1/s): the fast weights forget over 2 s, so that they
#: have settled by the 10-20 s window; the slow ones (gamma_s = 2000) over 100 s.
ROBUST = {"smc.sigma_f": 0.5, "smc.sigma_s": 0.01}


def _windows(t):
    return {"10-20": (t >= 10) & (t < 20), "50-60": t >= 50}


def simulate_soak(horizon: float, out: Path) -> None:
    """Build the loop as the reproduction does, simulate both laws, save the traces."""
    from fjctl.closedloop import simulate
    from fjctl.experiments.config import Section7Config
    from fjctl.experiments.runs import ControllerSpec, tracking_loop
    from fjctl.fused import fuse
    from fjctl.models import paper_two_link

    cfg = Section7Config(horizon=horizon)
    robot = paper_two_link()
    n = robot.n
    loop, x0, solver, _ = tracking_loop(cfg, robot, ControllerSpec("smc", rbf=True), with_ekf=True,
                                   reading="per_sample")
    start = time.perf_counter()
    system = fuse(loop)
    system._update_params({})
    system._rhs(0.0, x0, np.zeros(0))
    saved: dict[str, np.ndarray] = {"compile_seconds": np.array(time.perf_counter() - start)}
    offsets = {sub.name: (off, sub)
               for sub, off in zip(loop.syslist, loop.state_offset, strict=True)}

    def rows(block: str, prefix: str) -> list[int]:
        off, sub = offsets[block]
        return [off + i for i, lab in enumerate(sub.state_labels) if lab.startswith(prefix)]

    for key, params in (("paper", {}), ("robust", ROBUST)):
        start = time.perf_counter()
        resp = simulate(system, horizon, x0, params=params, solver=solver, rate=cfg.rate)
        X = np.asarray(resp.states)
        outputs = dict(zip(resp.output_labels, np.asarray(resp.outputs), strict=True))
        saved.update({
            f"{key}_t": np.asarray(resp.time),
            f"{key}_W_s": np.linalg.norm(X[rows("smc", "W_s[")], axis=0),
            f"{key}_W_f": np.linalg.norm(X[rows("smc", "W_f[")], axis=0),
            f"{key}_P": X[rows("ekf", "P[")],
            f"{key}_plant": X[rows("plant", "")],
            f"{key}_xhat": X[rows("ekf", "xhat[")],
            f"{key}_e": np.array([outputs[f"qd[{i}]"] - outputs[f"q[{i}]"] for i in range(n)]),
            f"{key}_seconds": np.array(time.perf_counter() - start),
            f"{key}_rhs_calls": np.array(resp.rhs_calls),
        })
    np.savez(out, **saved)


@pytest.fixture(scope="module")
def soak(tmp_path_factory):
    # The soak runs in a child process, so that its 2 x 4.5 million evaluations
    # of the noisy loop and their memory stay out of the test process.
    from fjctl.ekf import covariance_matrix

    out = tmp_path_factory.mktemp("soak") / "soak.npz"
    env = dict(os.environ)
    code = (f"import sys; sys.path.insert(0, {str(Path(__file__).parent)!r}); "
            f"import test_soak; test_soak.simulate_soak({HORIZON!r}, {str(out)!r})")
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                          timeout=1800)
    assert done.returncode == 0, done.stderr[-4000:]
    data = np.load(out)
    runs = {}
    for key in ("paper", "robust"):
        run = {name: data[f"{key}_{name}"] for name in
               ("t", "W_s", "W_f", "plant", "xhat", "e", "seconds", "rhs_calls")}
        run["P"] = covariance_matrix(data[f"{key}_P"].T, run["xhat"].shape[0])
        run["compile_seconds"] = data["compile_seconds"]
        runs[key] = run
    return runs


def _report(record_property, key, name, value):
    record_property(f"{key}_{name}", value)
    print(f"{key}: {name} = {value}")


@pytest.mark.parametrize("key", ["paper", "robust"])
def test_states_stay_bounded(soak, key, record_property):
    run = soak[key]
    _report(record_property, key, "compile_seconds", round(float(run["compile_seconds"]), 1))
    _report(record_property, key, "seconds", round(float(run["seconds"]), 1))
    _report(record_property, key, "rhs_calls", int(run["rhs_calls"]))
    plant, xhat = run["plant"], run["xhat"]
    assert np.all(np.isfinite(plant)) and np.all(np.isfinite(xhat))
    # plant x = [q, dq, theta, dtheta], n = 2 each; the reference (74) moves by
    # 0.064 rad.  The velocity peaks are those of the start and of the disturbance.
    peak = np.abs(plant).max(axis=1)
    _report(record_property, key, "peak_plant_state", peak.round(4).tolist())
    assert np.all(peak[[0, 1, 4, 5]] < 0.2), peak  # q, theta (rad)
    assert np.all(peak[[2, 3, 6, 7]] < 25.0), peak  # dq, dtheta (rad/s)
    windows = _windows(run["t"])
    early = np.abs(plant[:, windows["10-20"]]).max(axis=1)
    late = np.abs(plant[:, windows["50-60"]]).max(axis=1)
    _report(record_property, key, "peak_plant_state_50_60", late.round(4).tolist())
    assert np.all(late <= 1.1 * early + 1e-3), (early, late)  # nothing grows
    # The new-state estimate [Z, dZ, theta, dtheta] (45) holds N m and N m/s: its
    # transient peak (dZ at the start) is about 1.2e5; later windows must not grow.
    assert np.abs(xhat).max() < 1e6
    early = np.abs(xhat[:, windows["10-20"]]).max(axis=1)
    late = np.abs(xhat[:, windows["50-60"]]).max(axis=1)
    _report(record_property, key, "peak_estimate_10_20_50_60",
            [early.round(3).tolist(), late.round(3).tolist()])
    assert np.all(late <= 1.25 * early + 1e-3), (early, late)
    # tracking holds after the disturbance, to the end
    error = np.abs(run["e"][:, windows["50-60"]]).max()
    _report(record_property, key, "peak_error_50_60_rad", float(error))
    assert error < 2e-3


@pytest.mark.parametrize("key", ["paper", "robust"])
def test_covariance_stays_positive_definite(soak, key, record_property):
    P = soak[key]["P"]
    # The EKF integrates the upper triangle of P (fjctl.ekf.covariance_states),
    # so P is symmetric by construction; what can fail is definiteness.
    eig = np.linalg.eigvalsh(P)
    _report(record_property, key, "min_eig_P", float(eig[:, 0].min()))
    _report(record_property, key, "max_eig_P", float(eig[:, -1].max()))
    assert np.all(eig[:, 0] > 0.0)
    # and P settles: no growth of the trace between the 10-20 s and 50-60 s windows
    trace = np.trace(P, axis1=1, axis2=2)
    windows = _windows(soak[key]["t"])
    early, late = trace[windows["10-20"]].max(), trace[windows["50-60"]].max()
    _report(record_property, key, "trace_P_10_20_50_60", [float(early), float(late)])
    assert late <= 1.05 * early


def test_papers_law_drifts_and_leakage_stops_it(soak, record_property):
    growth, slope = {}, {}
    for key in ("paper", "robust"):
        run = soak[key]
        t = run["t"]
        windows = _windows(t)
        for net in ("W_s", "W_f"):
            norm = run[net]
            per_window = [float(norm[(t >= a) & (t <= a + 10)].max()) for a in range(0, 60, 10)]
            _report(record_property, key, f"max_norm_{net}_per_10s",
                    np.round(per_window, 2).tolist())
            growth[key, net] = (float(norm[windows["10-20"]].max()),
                                float(norm[windows["50-60"]].max()))
            # least-squares growth rate of the norm over 20-60 s
            late = t >= 20
            slope[key, net] = float(np.polyfit(t[late], norm[late], 1)[0])
            _report(record_property, key, f"growth_rate_{net}_20_60_per_s", slope[key, net])
    # The paper's law (35): the fast weights keep growing, at a steady rate.
    early, late = growth["paper", "W_f"]
    assert late > 2.0 * early, growth
    assert slope["paper", "W_f"] > 1.0, slope
    # With leakage neither network grows between the two windows, the fast
    # weights' growth rate is gone, and they stay far below where (35) takes them.
    for net in ("W_s", "W_f"):
        early, late = growth["robust", net]
        assert late <= 1.1 * early, (net, growth)
        assert abs(slope["robust", net]) < 0.05 * slope["paper", "W_f"], (net, slope)
    assert growth["robust", "W_f"][1] < 0.25 * growth["paper", "W_f"][1]
