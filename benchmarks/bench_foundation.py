"""Foundation benchmarks: derivation + code generation time, and kernel call costs.

Run:  python benchmarks/bench_foundation.py [--repeats 3] [--sizes 2 3 4 6]

Prints (and writes benchmarks/results/foundation.json):

* the wall time of ``planar_arm_symbolic(n)`` + ``generate_module_source`` for
  planar arms of n links (median of ``--repeats`` runs, with min and max);
* the cost in microseconds of one call of ``robot.dynamics`` and of each
  ``robot.jacobian`` for the paper's robot (the public API, with input
  validation, interpreted kernels), and of the raw kernels interpreted and
  numba-compiled (median of 7 timeit repeats).
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
import timeit
from pathlib import Path

import numpy as np


def derivation_times(sizes: list[int], repeats: int) -> dict[int, dict[str, float]]:
    from fjctl.symbolic import generate_module_source, planar_arm_symbolic

    out: dict[int, dict[str, float]] = {}
    for n in sizes:
        runs = []
        ops = 0
        for _ in range(repeats):
            start = time.perf_counter()
            arm = planar_arm_symbolic(n)
            source = generate_module_source(arm)
            runs.append(time.perf_counter() - start)
            ops = len(source.splitlines())
        out[n] = {
            "median_s": statistics.median(runs),
            "min_s": min(runs),
            "max_s": max(runs),
            "generated_lines": ops,
        }
        print(f"n = {n}: derive + codegen median {out[n]['median_s']:.3f} s "
              f"(min {out[n]['min_s']:.3f}, max {out[n]['max_s']:.3f}), {ops} lines")
    return out


def _median_us(fn, number: int) -> float:
    times = timeit.repeat(fn, number=number, repeat=7)
    return statistics.median(times) / number * 1e6


def call_costs() -> dict[str, float]:
    import fjctl

    robot = fjctl.models.paper_two_link()
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2),
                        rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)])
    xn = robot.conventional_to_new(x)
    u = rng.uniform(-5, 5, 2)
    args = robot.kernel_args
    plain = robot.kernels(jit=False)
    jit = robot.kernels(jit=True)
    cases = {
        "api dynamics conventional": lambda: robot.dynamics(x, u),
        "api dynamics new": lambda: robot.dynamics(xn, u, "new"),
        "api jacobian conventional exact": lambda: robot.jacobian(x, u),
        "api jacobian new exact": lambda: robot.jacobian(xn, u, "new", "exact"),
        "api jacobian new paper (47)": lambda: robot.jacobian(xn, u, "new", "paper"),
    }
    for label, mod in (("interpreted", plain), ("compiled", jit)):
        mod.dynamics_conventional(x, u, *args)  # compile / warm up
        mod.jacobian_conventional(x, u, *args)
        mod.jacobian_new_exact(xn, u, *args)
        mod.jacobian_new_paper(xn, u, *args)
        mod.dynamics_new(xn, u, *args)
        cases[f"{label} kernel dynamics conventional"] = (
            lambda m=mod: m.dynamics_conventional(x, u, *args))
        cases[f"{label} kernel jacobian conventional"] = (
            lambda m=mod: m.jacobian_conventional(x, u, *args))
        cases[f"{label} kernel jacobian new exact"] = (
            lambda m=mod: m.jacobian_new_exact(xn, u, *args))
        cases[f"{label} kernel jacobian new paper"] = (
            lambda m=mod: m.jacobian_new_paper(xn, u, *args))
    out = {}
    for name, fn in cases.items():
        out[name] = _median_us(fn, 2000)
        print(f"{name:45s} {out[name]:9.2f} us")
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--sizes", type=int, nargs="+", default=[2, 3, 4, 6])
    args = parser.parse_args()
    results = {
        "machine": {"python": platform.python_version(), "processor": platform.processor(),
                    "machine": platform.machine()},
        "derivation": derivation_times(args.sizes, args.repeats),
        "calls_us": call_costs(),
    }
    out = Path(__file__).parent / "results" / "foundation.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
