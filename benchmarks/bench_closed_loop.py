"""Closed-loop speed: the paper's 10 s scenario, in C vs interconnected.

Scenario (Section 7): SMC + RBF + new-state EKF (covariances from
:func:`fjctl.ekf.physical_covariances`), 20 % model uncertainty,
disturbances d1 = 15 N m (link side) and d2 = 5 N m (motor side) during
5.5-6.5 s, trajectory (74), default solver settings of
:func:`fjctl.closedloop.simulate`.

Run:  python benchmarks/bench_closed_loop.py [--horizon 10] [--repeats 3]
      [--interconnect-horizon 10] [--method auto]
      [--methods BDF,RK45,BDF/scipy,RK45/scipy,LSODA,Radau]

Measured side by side in one run:

* the loop in C (``fused=True``: the diagram as one C translation unit,
  integrated by the C core's solvers, :mod:`fjctl.ccore`; the first call
  includes compiling it, or loading it from ``FJCTL_CACHE_DIR``; the
  median of ``--repeats`` warm runs is reported);
* the plain ``control.interconnect`` of the same blocks with interpreted
  numpy kernels (``fused=False``; one run: it is slow);
* wall times, RHS call counts and microseconds per RHS call, and the ratio;
* the CPU time of the warm fused runs, and the CPU time the hypervisor gave
  other guests during the benchmark (steal, Linux): on a shared virtual
  machine steal lengthens wall times, not the work;
* with ``--methods``, every listed solve_ivp method on the fused system
  (RK45 and BDF run in C, by the C core's ports of SciPy's solvers;
  ``BDF/scipy``, ``RK45/scipy``, LSODA and Radau are SciPy's own, calling
  the fused system's C evaluation once per right-hand side; median wall of
  ``--repeats`` warm runs, RHS and Jacobian calls), and the
  largest deviation of its link positions from a reference run at
  ``rtol = 1e-9`` (RK45), so that speed is never bought with accuracy
  unseen.

Writes benchmarks/results/closed_loop.json.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np

import fjctl
from fjctl.closedloop import SolverSettings, closed_loop, closed_loop_x0, signal, simulate
from fjctl.ekf import ekf, physical_covariances
from fjctl.experiments.report import cpu_usage
from fjctl.signals import disturbance_pulse
from fjctl.smc import smc_controller


def build_loop():
    robot = fjctl.models.paper_two_link()
    return closed_loop(
        robot,
        smc_controller(robot, rbf=True),
        plant=robot.perturbed(1.2, 1.2, 1.2),
        # covariances in physical units: with the paper's Q = R = P0 = I the
        # continuous-time filter does not track the 20 % wrong model
        estimator=ekf(robot, state="new", **physical_covariances(robot, "new")),
        disturbance=disturbance_pulse(robot.n),
    )


def compare_methods(loop, x0, args) -> dict:
    """Median warm wall time, calls and accuracy of each method on the fused loop."""
    tight = SolverSettings(method="RK45", rtol=1e-9, atol=1e-11)
    ref = simulate(loop, args.horizon, x0, solver=tight, fused=True)
    q_ref = signal(ref, "q")
    print(f"reference run (RK45, rtol 1e-9): {ref.wall_time:.1f} s, {ref.rhs_calls} RHS calls")
    table = {}
    for entry in args.methods.split(","):
        # "BDF" runs in C (the C core's port of SciPy's BDF),
        # "BDF/scipy" runs SciPy's own BDF on the fused system's C right-hand side
        method, _, variant = entry.partition("/")
        solver = SolverSettings(method=method, compiled=variant != "scipy")
        simulate(loop, args.horizon, x0, solver=solver, fused=True)  # compiles the Jacobian
        walls, cpus, resp = [], [], None
        for _ in range(args.repeats):
            cpu = time.process_time()
            resp = simulate(loop, args.horizon, x0, solver=solver, fused=True)
            cpus.append(time.process_time() - cpu)
            walls.append(resp.wall_time)
        deviation = float(np.max(np.abs(signal(resp, "q") - q_ref)))
        table[entry] = {"wall_s_median": statistics.median(walls), "wall_s": walls,
                        "cpu_s_median": statistics.median(cpus),
                        "rhs_calls": resp.rhs_calls, "jac_calls": resp.jac_calls,
                        "compiled": resp.solver["compiled"],
                        "max_q_deviation_rad": deviation}
        print(f"{entry:10s} {statistics.median(walls):7.2f} s ({statistics.median(cpus):.2f} s CPU)"
              f"  {resp.rhs_calls:7d} RHS  "
              f"{resp.jac_calls:5d} Jacobians  max |q - q_ref| = {deviation:.1e} rad")
    return table


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=10.0)
    parser.add_argument("--interconnect-horizon", type=float, default=10.0)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--method", default=SolverSettings().method)
    parser.add_argument("--methods", default="",
                        help="comma-separated solve_ivp methods to compare on the fused loop")
    args = parser.parse_args()
    solver = SolverSettings(method=args.method)
    usage_at_start = cpu_usage()
    loop = build_loop()
    x0 = closed_loop_x0(loop)

    start = time.perf_counter()
    first = simulate(loop, args.horizon, x0, solver=solver, fused=True)
    cold = time.perf_counter() - start
    print(f"fused, first run (compiles or loads the C): {cold:.2f} s wall, "
          f"{first.rhs_calls} RHS calls")
    warm, warm_cpu = [], []
    for i in range(args.repeats):
        start, cpu = time.perf_counter(), time.process_time()
        resp = simulate(loop, args.horizon, x0, solver=solver, fused=True)
        warm.append(time.perf_counter() - start)
        warm_cpu.append(time.process_time() - cpu)
        print(f"fused, warm run {i + 1}: {warm[-1]:.2f} s wall ({warm_cpu[-1]:.2f} s CPU), "
              f"{resp.rhs_calls} RHS calls")
    fused_wall = statistics.median(warm)
    fused_calls = resp.rhs_calls

    start = time.perf_counter()
    slow = simulate(loop, args.interconnect_horizon, x0, solver=solver, fused=False)
    icon_wall = time.perf_counter() - start
    print(f"interconnect: {icon_wall:.2f} s wall, {slow.rhs_calls} RHS calls "
          f"({args.interconnect_horizon} s simulated)")

    per_call_fused = fused_wall / fused_calls * 1e6
    per_call_icon = icon_wall / slow.rhs_calls * 1e6
    if args.interconnect_horizon == args.horizon:
        fused_same = fused_wall
    else:  # the fused loop over the interconnect's horizon, for a wall-time ratio
        fused_same = statistics.median(
            simulate(loop, args.interconnect_horizon, x0, solver=solver, fused=True).wall_time
            for _ in range(args.repeats)
        )
    ratio = icon_wall / fused_same
    e = signal(first, "qd") - signal(first, "q")
    results = {
        "scenario": "SMC+RBF+EKF(new), 20% uncertainty, d1=15, d2=5 N m in 5.5-6.5 s, (74)",
        "solver": first.solver,
        "horizon_s": args.horizon,
        "fused": {"cold_wall_s": cold, "warm_wall_s_median": fused_wall, "warm_wall_s": warm,
                  "warm_cpu_s_median": statistics.median(warm_cpu), "warm_cpu_s": warm_cpu,
                  "rhs_calls": fused_calls, "us_per_rhs_call_incl_solver": per_call_fused},
        "interconnect": {"horizon_s": args.interconnect_horizon, "wall_s": icon_wall,
                         "rhs_calls": slow.rhs_calls, "us_per_rhs_call_incl_solver": per_call_icon},
        "speedup": ratio,
        "speedup_basis": f"wall time over {args.interconnect_horizon} s, each path's defaults",
        "fused_wall_s_over_interconnect_horizon": fused_same,
        "per_call_ratio_incl_solver": per_call_icon / per_call_fused,
        "rms_error_rad": np.sqrt(np.mean(e[:, first.time >= 1.0] ** 2, axis=1)).tolist(),
    }
    print(f"fused median {fused_wall:.2f} s ({per_call_fused:.1f} us/call incl. solver), "
          f"interconnect {icon_wall:.2f} s ({per_call_icon:.1f} us/call): "
          f"speed-up {ratio:.1f}x ({results['speedup_basis']}; fused {fused_same:.2f} s)")
    if args.methods:
        results["methods"] = compare_methods(loop, x0, args)
    usage = cpu_usage()
    if "steal_s" in usage:
        results["steal_s_during_benchmark"] = usage["steal_s"] - usage_at_start["steal_s"]
        print(f"steal during the benchmark: {results['steal_s_during_benchmark']:.1f} s of CPU "
              "time given to other guests")
    out = Path(__file__).parent / "results" / "closed_loop.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
