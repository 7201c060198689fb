"""Sampled-data loops: cold and warm cost, and the cost of a sample, beside the continuous loops.

Every measurement runs in a fresh Python process; "cold" means empty
``FJCTL_CACHE_DIR`` and ``NUMBA_CACHE_DIR`` (what a new user meets), "warm"
a second process with the caches the first left.  Loops (Section 7's arm,
20 % uncertainty, the disturbance pulse):

* ``smc_rbf``: SMC+RBF, full-state feedback;
* ``smc_rbf_ekf``: SMC+RBF on the new-state EKF with (47), noisy
  measurements, the paper's Q = R = I per sample for the discrete filter
  (``covariances="paper"``), the
  covariances of :func:`fjctl.ekf.physical_covariances` for the continuous
  one;

each continuous (``dt = 0``) and sampled at ``--ts`` (0.1 ms by default).
Reported per loop: the cold first :func:`fjctl.simulate` (0.1 s simulated,
wall from building the loop to the result, and CPU of the process), the
warm 10 s run (median of ``--repeats``, wall and CPU), and for the sampled
loops the wall time per sample of the warm run.

The stepping measurement compares, for the sampled ``smc_rbf`` loop, the
two ways of stepping its fused evaluation over the samples: the compiled
loop :func:`fjctl.simulate` uses (:func:`fjctl.integrators.step_samples`,
in chunks) and the former loop in Python around one compiled evaluation
per sample (``fjctl.closedloop.sampled._step_fused_in_python``).  A cold
process (empty caches) times the compilation of the stepping loop; a warm
one runs the 10 s simulation with each, alternately, ``--repeats`` times
(medians of wall time, CPU time and wall time per sample) and checks that
the two responses are equal to the bit.

Run:  python benchmarks/bench_sampled.py [--ts 1e-4] [--repeats 3] [--stepping-only]

Writes benchmarks/results/sampled.json (not with ``--stepping-only``) and
benchmarks/results/sampled_stepping.json.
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
        covariances = {"covariances": "paper"} if dt else physical_covariances(robot, "new")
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


_STEPPING_CODE = textwrap.dedent(
    """
    import json, resource, time
    import numpy as np
    import fjctl
    from fjctl.closedloop import sampled
    from fjctl.integrators import stepping_loop
    from fjctl.signals import disturbance_pulse

    def cpu():
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return usage.ru_utime + usage.ru_stime

    start = time.perf_counter()
    stepping_loop()  # compiled, or loaded from the disk cache
    loop_s = time.perf_counter() - start
    robot = fjctl.models.paper_two_link()
    loop = fjctl.closed_loop(robot, plant=robot.perturbed(1.2, 1.2, 1.2),
                             disturbance=disturbance_pulse(robot.n), dt=DT)
    fjctl.simulate(loop, 0.1)
    compiled_step = sampled.step_fused
    runs = {"compiled": [], "python": []}
    last = {}
    for _ in range(REPEATS):
        for name, stepper in (("compiled", compiled_step),
                              ("python", sampled._step_fused_in_python)):
            sampled.step_fused = stepper
            c = cpu()
            resp = fjctl.simulate(loop, 10.0)
            runs[name].append((resp.wall_time, cpu() - c))
            last[name] = resp
    sampled.step_fused = compiled_step
    identical = bool(REPEATS) and all(
        np.array_equal(getattr(last["compiled"], a), getattr(last["python"], a))
        for a in ("time", "states", "outputs"))
    steps = int(last["compiled"].rhs_calls) if REPEATS else 0
    print("RESULT " + json.dumps({"loop_s": loop_s, "runs": runs, "steps": steps,
                                  "identical": identical, "fjctl": fjctl.__file__}))
    """
)


def measure_stepping(dt: float, repeats: int) -> dict:
    """Compiled stepping against the loop in Python, on the sampled SMC+RBF loop.

    Returns the cold compilation (or, warm, the disk-cache load) of the
    stepping loop and, per stepper, the medians of the warm 10 s runs.
    """
    code = _STEPPING_CODE.replace("DT", repr(dt))
    with tempfile.TemporaryDirectory(prefix="fjctl-bench-") as tmp:
        cold = _run(code.replace("REPEATS", "0"), Path(tmp))
        warm = _run(code.replace("REPEATS", repr(repeats)), Path(tmp))
    out: dict = {"cold_stepping_loop_compile_s": cold["loop_s"],
                 "warm_stepping_loop_load_s": warm["loop_s"], "samples": warm["steps"],
                 "bit_identical": warm["identical"]}
    for name, runs in warm["runs"].items():
        wall = statistics.median(w for w, _ in runs)
        out[name] = {"wall_s": wall, "cpu_s": statistics.median(c for _, c in runs),
                     "us_per_sample": 1e6 * wall / warm["steps"], "runs": runs}
    return out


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
    parser.add_argument("--stepping-only", action="store_true",
                        help="only the compiled-against-Python stepping measurement")
    args = parser.parse_args()
    results: dict = {"ts": args.ts, "repeats": args.repeats, "load_before": os.getloadavg()}
    stepping = measure_stepping(args.ts, args.repeats)
    stepping.update(ts=args.ts, repeats=args.repeats, load_before=results["load_before"],
                    load_after=os.getloadavg())
    for name in ("compiled", "python"):
        r = stepping[name]
        print(f"stepping, {name:8s}: 10 s smc_rbf_sampled {r['wall_s']:.2f} s wall "
              f"({r['cpu_s']:.2f} s CPU), {r['us_per_sample']:.2f} us per sample", flush=True)
    print(f"stepping loop: cold compilation {stepping['cold_stepping_loop_compile_s']:.2f} s, "
          f"warm load {stepping['warm_stepping_loop_load_s']:.3f} s; responses bit-identical: "
          f"{stepping['bit_identical']}", flush=True)
    out = ROOT / "benchmarks" / "results" / "sampled_stepping.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(stepping, indent=1))
    print(f"wrote {out}")
    if args.stepping_only:
        return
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
