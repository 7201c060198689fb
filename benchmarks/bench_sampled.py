"""Sampled-data loops: cold and warm cost, and the cost of a sample, beside the continuous loops.

Every measurement runs in a fresh Python process; "cold" means an empty
``FJCTL_CACHE_DIR`` (what a new user meets: the first :func:`fjctl.simulate`
compiles the loop's C), "warm" a second process with the cache the first
left.  Loops (Section 7's arm, 20 % uncertainty, the disturbance pulse):

* ``smc_rbf``: SMC+RBF, full-state feedback;
* ``smc_rbf_ekf``: SMC+RBF on the new-state EKF with (47), noisy
  measurements, the paper's Q = R = I per sample for the discrete filter
  (``covariances="paper"``), the
  covariances of :func:`fjctl.ekf.physical_covariances` for the continuous
  one;

each continuous (``dt = 0``) and sampled at ``--ts`` (0.1 ms by default),
all simulated by :func:`fjctl.simulate` with its defaults (in C: the
continuous loops integrated by the C solvers, the sampled ones stepped in
C).  Reported per loop: the cold first :func:`fjctl.simulate` (0.1 s
simulated, wall from building the loop to the result, and CPU of the
process), the warm 10 s run (median of ``--repeats``, wall and CPU), and
for the sampled loops the wall time per sample of the warm run, and the
memory of one more warm 10 s run (its peak traced by :mod:`tracemalloc`,
beside the size of its recorded states and outputs).

The stepping measurement compares, for the sampled ``smc_rbf`` loop
(``fjctl.closed_loop(robot, ..., dt=Ts)``), the two ways
:func:`fjctl.simulate` steps it over the samples: in C (the default: the
diagram's translation unit holds its stepping loop,
``fjctl_step_samples``) and interpreted (``fused=False``: python-control's
stepping of the blocks' numpy kernels).  Each stepper's first
:func:`fjctl.simulate` (0.1 s simulated, from building the loop) is timed
in a cold process of its own, and again in a warm one (the cache the cold
C process left); the warm process then simulates ``--stepping-horizon``
seconds (1 s by default: the interpreted stepping is slow) with each,
alternately, ``--repeats`` times (medians of wall time, CPU time and wall
time per sample), and compares the two responses (the C takes the same
evaluations in the same order, so they agree to rounding: the largest
differences of states and outputs are reported, and whether they are equal
to the bit).

Run:  python benchmarks/bench_sampled.py [--ts 1e-4] [--repeats 3] [--stepping-horizon 1]
      [--stepping-only]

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
    memory = {}
    if REPEATS:
        # the memory of one more 10 s run: its traced peak against its record
        import tracemalloc
        del resp
        tracemalloc.start()
        resp = fjctl.simulate(loop, 10.0)
        memory = {"peak_traced_mb": tracemalloc.get_traced_memory()[1] / 1e6,
                  "record_mb": (resp.states.nbytes + resp.outputs.nbytes) / 1e6}
        tracemalloc.stop()
    print("RESULT " + json.dumps({
        "first": first, "process_wall": time.perf_counter() - start, "process_cpu": cpu(),
        "walls": walls, "cpus": cpus, "steps": int(resp.rhs_calls),
        "method": resp.solver["method"], "fjctl": fjctl.__file__, **memory}))
    """
)


_STEPPING_CODE = textwrap.dedent(
    """
    import json, resource, time
    start = time.perf_counter()
    import numpy as np
    import fjctl
    from fjctl.signals import disturbance_pulse

    def cpu():
        usage = resource.getrusage(resource.RUSAGE_SELF)
        return usage.ru_utime + usage.ru_stime

    robot = fjctl.models.paper_two_link()
    steppers = {"c": True, "interpreted": False}
    firsts = {}
    loops = {}
    for name in STEPPERS:
        built = time.perf_counter()
        loops[name] = fjctl.closed_loop(robot, plant=robot.perturbed(1.2, 1.2, 1.2),
                                        disturbance=disturbance_pulse(robot.n), dt=DT)
        first = fjctl.simulate(loops[name], 0.1, fused=steppers[name])
        firsts[name] = time.perf_counter() - built
        assert first.solver.get("backend") == ("c" if steppers[name] else None), first.solver
    runs = {name: [] for name in STEPPERS}
    last = {}
    for _ in range(REPEATS):
        for name in STEPPERS:  # alternately
            c = cpu()
            resp = fjctl.simulate(loops[name], HORIZON, fused=steppers[name])
            runs[name].append((resp.wall_time, cpu() - c))
            last[name] = resp
    compared = {}
    if REPEATS and len(STEPPERS) == 2:
        a, b = last["c"], last["interpreted"]
        for attr in ("states", "outputs"):
            x, y = getattr(a, attr), getattr(b, attr)
            scale = np.maximum(np.max(np.abs(y), axis=1, keepdims=True), 1e-300)
            compared[attr] = {"max_abs": float(np.max(np.abs(x - y))),
                              "max_relative_per_signal": float(np.max(np.abs(x - y) / scale))}
        compared["same_times"] = bool(np.array_equal(a.time, b.time))
        compared["bit_identical"] = all(np.array_equal(getattr(a, k), getattr(b, k))
                                        for k in ("time", "states", "outputs"))
    steps = int(next(iter(last.values())).rhs_calls) if last else 0
    print("RESULT " + json.dumps({"firsts": firsts, "runs": runs, "steps": steps,
                                  "compared": compared, "process_wall": time.perf_counter() - start,
                                  "process_cpu": cpu(), "fjctl": fjctl.__file__}))
    """
)


def measure_stepping(dt: float, repeats: int, horizon: float) -> dict:
    """C stepping against the interpreted stepping, on the sampled SMC+RBF loop.

    Returns each stepper's cold and warm first simulation and, per stepper,
    the medians of the warm runs over ``horizon`` seconds, and how the two
    responses differ.
    """
    code = (_STEPPING_CODE.replace("DT", repr(dt)).replace("HORIZON", repr(horizon)))
    out: dict = {"horizon_s": horizon}
    with tempfile.TemporaryDirectory(prefix="fjctl-bench-") as tmp:
        # each stepper's cold figure in a process of its own, from an empty cache
        cold = {name: _run(code.replace("STEPPERS", repr((name,))).replace("REPEATS", "0"),
                           Path(tmp) / name)
                for name in ("c", "interpreted")}
        warm = _run(code.replace("STEPPERS", repr(("c", "interpreted")))
                    .replace("REPEATS", repr(repeats)), Path(tmp) / "c")
    out.update(samples=warm["steps"], **warm["compared"])
    for name, runs in warm["runs"].items():
        wall = statistics.median(w for w, _ in runs) if runs else float("nan")
        out[name] = {"cold_first_s": cold[name]["firsts"][name],
                     "cold_process_wall_s": cold[name]["process_wall"],
                     "cold_process_cpu_s": cold[name]["process_cpu"],
                     "warm_first_s": warm["firsts"][name],
                     "wall_s": wall,
                     "cpu_s": statistics.median(c for _, c in runs) if runs else float("nan"),
                     "us_per_sample": 1e6 * wall / warm["steps"] if warm["steps"] else None,
                     "runs": runs}
    if repeats:
        out["speedup"] = out["interpreted"]["wall_s"] / out["c"]["wall_s"]
    return out


def _run(code: str, cache: Path) -> dict:
    env = dict(os.environ, FJCTL_CACHE_DIR=str(cache))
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
           "method": warm["method"], "peak_traced_mb": warm.get("peak_traced_mb"),
           "record_mb": warm.get("record_mb")}
    if dt:
        out["us_per_sample"] = 1e6 * wall / warm["steps"]
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ts", type=float, default=1e-4, help="sampling period (s)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--stepping-horizon", type=float, default=1.0,
                        help="simulated seconds of each warm run of the stepping measurement "
                             "(default 1)")
    parser.add_argument("--stepping-only", action="store_true",
                        help="only the C-against-interpreted stepping measurement")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be a positive integer, got {args.repeats}")
    results: dict = {"ts": args.ts, "repeats": args.repeats, "load_before": os.getloadavg()}
    stepping = measure_stepping(args.ts, args.repeats, args.stepping_horizon)
    stepping.update(ts=args.ts, repeats=args.repeats, load_before=results["load_before"],
                    load_after=os.getloadavg())
    for name in ("c", "interpreted"):
        r = stepping[name]
        print(f"stepping, {name:11s}: {args.stepping_horizon:g} s smc_rbf_sampled "
              f"{r['wall_s']:.2f} s wall ({r['cpu_s']:.2f} s CPU), "
              f"{r['us_per_sample']:.2f} us per sample; first simulate cold "
              f"{r['cold_first_s']:.2f} s, warm {r['warm_first_s']:.2f} s", flush=True)
    print(f"stepping: C {stepping['speedup']:.1f}x faster than interpreted over "
          f"{stepping['samples']} samples; responses bit-identical: "
          f"{stepping['bit_identical']} (largest difference: states "
          f"{stepping['states']['max_abs']:.2e}, outputs {stepping['outputs']['max_abs']:.2e})",
          flush=True)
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
                  f"({r['warm_10s_cpu_s']:.2f} s CPU){extra}; one 10 s run's traced peak "
                  f"{r['peak_traced_mb']:.0f} MB for a {r['record_mb']:.0f} MB record",
                  flush=True)
    results["load_after"] = os.getloadavg()
    out = ROOT / "benchmarks" / "results" / "sampled.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=1))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
