"""The C core's speed: one right-hand side in C, compile times, warm loops against numba.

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
  :func:`fjctl.simulate` on the C path and, side by side in the same
  process, on the numba-fused path (``fjctl.closedloop.compiled.c_obstacle``
  switched off), after one warm-up run of each; the integration's wall time
  and the whole call's, the steps and right-hand-side calls, and the largest
  difference between the two link trajectories.

Run:  python benchmarks/bench_c_core.py [--repeats 3] [--no-numba]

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


def warm_10s(loop: object, repeats: int, numba: bool) -> dict[str, object]:
    """The 10 s scenario on the C path and (side by side) on the numba-fused path."""
    import fjctl
    import fjctl.closedloop.compiled as c_path

    result: dict[str, object] = {}
    original = c_path.c_obstacle
    responses = {}
    for label in ("c", "numba") if numba else ("c",):
        c_path.c_obstacle = original if label == "c" else (lambda sys: "benchmark: numba")
        try:
            fjctl.simulate(loop, 10.0)  # warm-up: compiles or loads
            walls, calls = [], []
            for _ in range(repeats):
                start = time.perf_counter()
                resp = fjctl.simulate(loop, 10.0)
                calls.append(time.perf_counter() - start)
                walls.append(resp.wall_time)
            responses[label] = resp
            result[label] = {"integration_s": statistics.median(walls),
                             "call_s": statistics.median(calls), "rhs_calls": resp.rhs_calls,
                             "backend": resp.solver.get("backend", "numba"),
                             "method": resp.solver["method"]}
        finally:
            c_path.c_obstacle = original
    if numba:
        q_c, q_n = (fjctl.signal(responses[k], "q") for k in ("c", "numba"))
        result["max_link_difference_rad"] = float(np.max(np.abs(q_c - q_n)))
        result["speedup"] = (result["numba"]["integration_s"]  # type: ignore[index]
                             / result["c"]["integration_s"])  # type: ignore[index]
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-numba", action="store_true", help="skip the numba side")
    args = parser.parse_args()
    os.environ.setdefault("FJCTL_CACHE_DIR", tempfile.mkdtemp(prefix="fjctl-bench-"))
    results: dict[str, object] = {"repeats": args.repeats}
    for name, loop in _loops().items():
        entry = {"rhs_ns": rhs_ns(loop, args.repeats),
                 "compile": compile_times(loop, args.repeats),
                 "warm_10s": warm_10s(loop, args.repeats, not args.no_numba)}
        results[name] = entry
        print(name, json.dumps(entry, indent=1))
    out = ROOT / "benchmarks" / "results" / "c_core.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
