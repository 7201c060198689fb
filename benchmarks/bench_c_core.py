"""The C core's speed: one right-hand side in C, compile times, warm loops against interpreted.

Measured (medians of ``--repeats``):

* ``rhs_ns``: one evaluation of the closed loop's right-hand side inside C
  (a loop of 200,000 calls timed with ``clock_gettime``, no Python in it),
  for the paper's SMC+RBF loop and its SMC+RBF+EKF loop (new state, exact
  Jacobian, the paper's Q = R = P0 = I), 20 % model uncertainty and the
  disturbance;
* ``compile``: wall and CPU time of compiling each loop's translation unit
  (the diagram; the integrators are a library of their own, compiled once
  per machine, timed separately), in a fresh cache;
* ``warm_10s``: the 10 s scenario of each loop simulated by
  :func:`fjctl.simulate` on the C path after one warm-up run (the
  integration's wall time and the whole call's, the right-hand-side calls,
  the method); beside it, in the same process, one run of the first
  ``--interpreted-horizon`` seconds (1 s by default; 0 skips it) on the
  interpreted path (``fused=False``: python-control evaluates the blocks'
  numpy kernels, SciPy integrates) and the C path over the same horizon
  (median of ``--repeats``): the ratios of their wall times and of their
  times per right-hand-side call, and the largest difference between the
  two link trajectories (each path with its default method, so the
  difference is the solvers' tolerance, not rounding).

Run:  python benchmarks/bench_c_core.py [--repeats 3] [--interpreted-horizon 1]

Writes benchmarks/results/c_core.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

_BENCH_C = """
#include <time.h>
double bench_rhs(long reps, const double *x0, const double *theta);
double bench_rhs(long reps, const double *x0, const double *theta) {
    fj_loop loop;
    double x[NX], dx[NX];
    struct timespec a, b;
    fjctl_loop_init(&loop, theta);
    memcpy(x, x0, sizeof x);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long r = 0; r < reps; ++r) {
        fjctl_loop_rhs(&loop, 1e-3 * (double)(r % 1000), x, dx);
        x[0] += 1e-300 * dx[0];  /* a dependence, so the calls are not elided */
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    return ((double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec)) / (double)reps;
}
"""


def _loops() -> dict[str, object]:
    import fjctl
    from fjctl.ekf import ekf
    from fjctl.signals import disturbance_pulse

    robot = fjctl.models.paper_two_link()
    plant = robot.perturbed(1.2, 1.2, 1.2)
    return {
        "smc_rbf": fjctl.closed_loop(robot, plant=plant, disturbance=disturbance_pulse(robot.n)),
        # the paper's Q = R = P0 = I, as in the results recorded before the
        # physical covariances became the default
        "smc_rbf_ekf": fjctl.closed_loop(robot, plant=plant,
                                         estimator=ekf(robot, "new", "exact", covariances="paper"),
                                         disturbance=disturbance_pulse(robot.n)),
    }


def rhs_ns(loop: object, repeats: int) -> float:
    """Median time of one right-hand side in C (ns)."""
    import fjctl
    from fjctl.ccore.build import build_library
    from fjctl.ccore.diagram import compile_diagram, diagram_source

    source, _ = diagram_source(loop)
    source = "#define _POSIX_C_SOURCE 199309L\n" + source
    source += _BENCH_C.replace("NX", str(loop.nstates))  # type: ignore[attr-defined]
    lib = build_library(source, "double bench_rhs(long reps, const double *x0, "
                        "const double *theta);", name="bench-rhs")
    compiled = compile_diagram(loop)
    x0 = fjctl.closed_loop_x0(loop)
    theta = compiled.pack()
    ptr = lib.ffi.cast
    times = [lib.lib.bench_rhs(200_000, ptr("double *", x0.ctypes.data),
                               ptr("double *", theta.ctypes.data)) for _ in range(repeats)]
    return 1e9 * statistics.median(times)


def compile_times(loop: object, repeats: int) -> dict[str, float]:
    """Wall and CPU (the compiler's process) of compiling the loop's translation unit."""
    from fjctl.ccore.compiler import FLAGS, find_compiler
    from fjctl.ccore.diagram import diagram_source
    from fjctl.ccore.integrate import integrator_source

    compiler = find_compiler()
    assert compiler is not None, "no C compiler"
    out: dict[str, float] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for label, source in (("diagram", diagram_source(loop)[0]),
                              ("integrators", integrator_source())):
            path = Path(tmp) / f"{label}.c"
            path.write_text(source)
            walls, cpus = [], []
            for _ in range(repeats):
                before = resource.getrusage(resource.RUSAGE_CHILDREN)
                start = time.perf_counter()
                subprocess.run([*compiler.command, *FLAGS, "-o", str(path.with_suffix(".so")),
                                str(path), "-lm"], check=True)
                walls.append(time.perf_counter() - start)
                after = resource.getrusage(resource.RUSAGE_CHILDREN)
                cpus.append(after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime)
            out[f"{label}_wall_s"] = statistics.median(walls)
            out[f"{label}_cpu_s"] = statistics.median(cpus)
    return out


def warm_10s(loop: object, repeats: int, interpreted_horizon: float) -> dict[str, object]:
    """The 10 s scenario on the C path, and a shorter run of it interpreted (``fused=False``)."""
    import fjctl

    def c_runs(horizon: float) -> tuple[dict[str, object], object]:
        walls, calls = [], []
        for _ in range(repeats):
            start = time.perf_counter()
            resp = fjctl.simulate(loop, horizon)
            calls.append(time.perf_counter() - start)
            walls.append(resp.wall_time)
        return ({"horizon_s": horizon, "integration_s": statistics.median(walls),
                 "call_s": statistics.median(calls), "rhs_calls": resp.rhs_calls,
                 "backend": resp.solver.get("backend"), "method": resp.solver["method"]}, resp)

    fjctl.simulate(loop, 10.0)  # warm-up: compiles or loads
    result: dict[str, object] = {}
    result["c"], _ = c_runs(10.0)
    if interpreted_horizon > 0:
        # python-control's evaluation of the blocks' numpy kernels, one run: it is slow
        start = time.perf_counter()
        slow = fjctl.simulate(loop, interpreted_horizon, fused=False)
        call = time.perf_counter() - start
        result["interpreted"] = {"horizon_s": interpreted_horizon,
                                 "integration_s": slow.wall_time, "call_s": call,
                                 "rhs_calls": slow.rhs_calls, "backend": "interpreted",
                                 "method": slow.solver["method"]}
        same, fast = c_runs(interpreted_horizon)
        result["c_same_horizon"] = same
        # each path with its default method: the difference is the solvers' tolerance
        q_c, q_i = fjctl.signal(fast, "q"), fjctl.signal(slow, "q")
        result["max_link_difference_rad"] = float(np.max(np.abs(q_c - q_i)))
        result["speedup"] = slow.wall_time / same["integration_s"]  # type: ignore[operator]
        result["per_call_speedup"] = ((slow.wall_time / slow.rhs_calls)
                                      / (same["integration_s"]  # type: ignore[operator]
                                         / same["rhs_calls"]))  # type: ignore[operator]
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--interpreted-horizon", type=float, default=1.0,
                        help="simulated seconds of the interpreted run (fused=False) beside "
                             "the C path; 0 skips it (default 1)")
    args = parser.parse_args()
    os.environ.setdefault("FJCTL_CACHE_DIR", tempfile.mkdtemp(prefix="fjctl-bench-"))
    results: dict[str, object] = {"repeats": args.repeats,
                                  "interpreted_horizon_s": args.interpreted_horizon}
    for name, loop in _loops().items():
        entry = {"rhs_ns": rhs_ns(loop, args.repeats),
                 "compile": compile_times(loop, args.repeats),
                 "warm_10s": warm_10s(loop, args.repeats, args.interpreted_horizon)}
        results[name] = entry
        print(name, json.dumps(entry, indent=1))
    out = ROOT / "benchmarks" / "results" / "c_core.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
