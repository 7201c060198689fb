"""Sampled-data loops: cold and warm cost, and the cost of a sample, beside the continuous loops.

Every measurement runs in a fresh Python process; "cold" means empty
``FJCTL_CACHE_DIR`` and ``NUMBA_CACHE_DIR`` (what a new user meets), "warm"
a second process with the caches the first left.  Loops (Section 7's arm,
20 % uncertainty, the disturbance pulse):

* ``smc_rbf``: SMC+RBF, full-state feedback;
* ``smc_rbf_ekf``: SMC+RBF on the new-state EKF with (47), noisy
  measurements, Q = R = I per sample for the discrete filter, the
  covariances of :func:`fjctl.ekf.physical_covariances` for the continuous
  one;

each continuous (``dt = 0``) and sampled at ``--ts`` (0.1 ms by default).
Reported per loop: the cold first :func:`fjctl.simulate` (0.1 s simulated,
wall from building the loop to the result, and CPU of the process), the
warm 10 s run (median of ``--repeats``, wall and CPU), and for the sampled
loops the wall time per sample of the warm run.

Run:  python benchmarks/bench_sampled.py [--ts 1e-4] [--repeats 3]

Writes benchmarks/results/sampled.json.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_CODE = textwrap.dedent(
    """
    import json, resource, time
    start = time.perf_counter()
    import numpy as np
    import fjctl
    from fjctl.ekf import ekf, physical_covariances
    from fjctl.signals import disturbance_pulse, measurement_noise

    def cpu():
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return usage.ru_utime + usage.ru_stime

    robot = fjctl.models.paper_two_link()
    dt = DT
    estimator = noise = None
    if WITH_EKF:
        covariances = {} if dt else physical_covariances(robot, "new")
        estimator = ekf(robot, "new", "paper", dt=dt, **covariances)
        noise = measurement_noise(robot.n, 1e-3, duration=10.5, seed=0, dt=dt,
                                  **({"rate": 1.0 / dt} if dt else {}))
    built = time.perf_counter()
    loop = fjctl.closed_loop(robot, plant=robot.perturbed(1.2, 1.2, 1.2),
                             disturbance=disturbance_pulse(robot.n), estimator=estimator,
                             noise=noise, dt=dt)
    resp = fjctl.simulate(loop, 0.1)
    first = time.perf_counter() - built
    walls, cpus = [], []
    if REPEATS:
        for _ in range(REPEATS):
            c = cpu()
            resp = fjctl.simulate(loop, 10.0)
            walls.append(resp.wall_time)
            cpus.append(cpu() - c)
    print("RESULT " + json.dumps({
        "first": first, "process_wall": time.perf_counter() - start, "process_cpu": cpu(),
        "walls": walls, "cpus": cpus, "steps": int(resp.rhs_calls),
        "method": resp.solver["method"], "fjctl": fjctl.__file__}))
    """
)


def _run(code: str, cache: Path) -> dict:
    env = dict(os.environ, FJCTL_CACHE_DIR=str(cache), NUMBA_CACHE_DIR=str(cache / "numba"))
    env.pop("NUMBA_OPT", None)
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"benchmark process failed:\n{done.stderr[-3000:]}")
    result = json.loads([x for x in done.stdout.splitlines() if x.startswith("RESULT ")][-1][7:])
    if not result["fjctl"].startswith(str(ROOT)):
        raise RuntimeError(f"imported {result['fjctl']}, not the fjctl of {ROOT}")
    return result


def measure(dt: float, with_ekf: bool, repeats: int) -> dict:
    """Cold first run, then the warm runs in a second process, of one loop."""
    code = _CODE.replace("WITH_EKF", repr(with_ekf)).replace("DT", repr(dt))
    with tempfile.TemporaryDirectory(prefix="fjctl-bench-") as tmp:
        cold = _run(code.replace("REPEATS", "0"), Path(tmp))
        warm = _run(code.replace("REPEATS", repr(repeats)), Path(tmp))
    wall = statistics.median(warm["walls"])
    out = {"cold_first_s": cold["first"], "cold_process_wall_s": cold["process_wall"],
           "cold_process_cpu_s": cold["process_cpu"], "warm_first_s": warm["first"],
           "warm_10s_wall_s": wall, "warm_10s_cpu_s": statistics.median(warm["cpus"]),
           "warm_10s_walls": warm["walls"], "steps_or_rhs_calls": warm["steps"],
           "method": warm["method"]}
    if dt:
        out["us_per_sample"] = 1e6 * wall / warm["steps"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ts", type=float, default=1e-4, help="sampling period (s)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    results: dict = {"ts": args.ts, "repeats": args.repeats, "load_before": os.getloadavg()}
    for with_ekf in (False, True):
        for dt in (0.0, args.ts):
            name = f"{'smc_rbf_ekf' if with_ekf else 'smc_rbf'}_{'sampled' if dt else 'continuous'}"
            r = measure(dt, with_ekf, args.repeats)
            results[name] = r
            extra = f", {r['us_per_sample']:.1f} us per sample" if dt else ""
            print(f"{name:26s} cold first simulate {r['cold_first_s']:5.1f} s "
                  f"(process {r['cold_process_wall_s']:.1f} s wall, "
                  f"{r['cold_process_cpu_s']:.1f} s CPU); warm first {r['warm_first_s']:.2f} s; "
                  f"warm 10 s {r['warm_10s_wall_s']:.2f} s wall "
                  f"({r['warm_10s_cpu_s']:.2f} s CPU){extra}", flush=True)
    results["load_after"] = os.getloadavg()
    out = ROOT / "benchmarks" / "results" / "sampled.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
