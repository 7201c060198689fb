"""Foundation benchmarks: derivation + code generation time, and kernel call costs.

Run:  python benchmarks/bench_foundation.py [--repeats 3] [--sizes 2 3 4 6]

Prints (and writes benchmarks/results/foundation.json):

* the wall time of ``planar_arm_symbolic(n)`` + ``generate_module_source`` for
  planar arms of n links (median of ``--repeats`` runs, with min and max);
* the cost in microseconds of one call of ``robot.dynamics`` and of each
  ``robot.jacobian`` for the paper's robot (the public API, with input
  validation, interpreted kernels), and of the raw kernels: interpreted
  (the generated numpy module, ``robot.kernels()``), and the generated C
  model functions (the C twin of the module, :func:`fjctl.ccore.model_c_source`)
  called from Python through cffi with pointers prepared beforehand
  (median of 7 timeit repeats) and looped inside C, timed there with
  ``clock_gettime`` (median of 7 loops of 100,000 calls).  Each C function
  is checked against its numpy kernel before it is timed.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time
import timeit
from functools import partial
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


#: The kernels timed, with their state: conventional or new.
_KERNELS = (("dynamics conventional", "dynamics_conventional", "x"),
            ("jacobian conventional", "jacobian_conventional", "x"),
            ("jacobian new exact", "jacobian_new_exact", "xn"),
            ("jacobian new paper", "jacobian_new_paper", "xn"))

_LOOP_C = """
double bench_NAME(long reps, const double *x, const double *u, const double *p,
                  const double *k, const double *j, const double *scale, double *out);
double bench_NAME(long reps, const double *x, const double *u, const double *p,
                  const double *k, const double *j, const double *scale, double *out) {
    double xx[4 * NLINKS];
    struct timespec a, b;
    memcpy(xx, x, sizeof xx);
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long r = 0; r < reps; ++r) {
        PREFIXNAME(xx, u, p, k, j, scale, out);
        xx[0] += 1e-300 * out[0];  /* a dependence, so the calls are not elided */
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    return ((double)(b.tv_sec - a.tv_sec) + 1e-9 * (double)(b.tv_nsec - a.tv_nsec)) / (double)reps;
}
"""


def _c_kernels(robot):
    """The robot's generated C model: exported wrappers, and the kernels looped inside C."""
    from fjctl.ccore import build_library, model_c_source
    from fjctl.ccore.models import build_model_library

    model = model_c_source(robot)
    exported = build_model_library(model)
    loops, cdef = [], []
    for _, name, _ in _KERNELS:
        code = _LOOP_C.replace("PREFIX", model.prefix).replace("NAME", name)
        loops.append(code.replace("NLINKS", str(model.n)))
        cdef.append(f"double bench_{name}(long reps, const double *x, const double *u, "
                    "const double *p, const double *k, const double *j, "
                    "const double *scale, double *out);")
    source = ("#define _POSIX_C_SOURCE 199309L\n#include <string.h>\n#include <time.h>\n"
              + model.source + "\n" + "\n".join(loops))
    looped = build_library(source, "\n".join(cdef), name="bench-foundation")
    return model, exported, looped


def call_costs() -> dict[str, float]:
    import fjctl

    robot = fjctl.models.paper_two_link()
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2),
                        rng.uniform(-1, 1, 2), rng.uniform(-1, 1, 2)])
    xn = robot.conventional_to_new(x)
    u = rng.uniform(-5, 5, 2)
    args = robot.kernel_args
    plain = robot.kernels()
    states = {"x": x, "xn": xn}
    cases = {
        "api dynamics conventional": lambda: robot.dynamics(x, u),
        "api dynamics new": lambda: robot.dynamics(xn, u, "new"),
        "api jacobian conventional exact": lambda: robot.jacobian(x, u),
        "api jacobian new exact": lambda: robot.jacobian(xn, u, "new", "exact"),
        "api jacobian new paper (47)": lambda: robot.jacobian(xn, u, "new", "paper"),
    }
    for label, name, state in _KERNELS:
        cases[f"interpreted kernel {label}"] = partial(getattr(plain, name), states[state],
                                                       u, *args)

    # The generated C model functions: called from Python through cffi (one
    # call, pointers prepared beforehand), and looped inside C (no Python).
    model, exported, looped = _c_kernels(robot)
    ffi = exported.ffi
    inputs = {key: np.ascontiguousarray(v, dtype=float)
              for key, v in {"x": x, "xn": xn, "u": u, "p": args[0], "k": args[1],
                             "j": args[2], "scale": args[3]}.items()}

    def pointer(a: np.ndarray):
        return ffi.from_buffer("double[]", a) if a.size else ffi.NULL

    pointers = {key: pointer(v) for key, v in inputs.items()}
    trailing = [pointers[key] for key in ("u", "p", "k", "j", "scale")]
    outputs = {}
    for label, name, state in _KERNELS:
        reference = getattr(plain, name)(states[state], u, *args)
        out = outputs[name] = np.full(reference.size, np.nan)
        c_args = [pointers[state], *trailing, ffi.from_buffer("double[]", out)]
        fn = getattr(exported.lib, f"export_{model.prefix}{name}")
        fn(*c_args)
        error = np.max(np.abs(out - reference.ravel())) / max(np.max(np.abs(reference)), 1e-300)
        if not error <= 1e-12:
            raise RuntimeError(f"the C {name} differs from the interpreted kernel: {error:.3g}")
        cases[f"c kernel {label} (call from Python)"] = partial(fn, *c_args)
    out = {}
    for name, fn in cases.items():
        out[name] = _median_us(fn, 2000)
        print(f"{name:50s} {out[name]:9.3f} us")
    for label, name, state in _KERNELS:
        bench = getattr(looped.lib, f"bench_{name}")
        c_args = [looped.ffi.cast("double *", inputs[state].ctypes.data),
                  *(looped.ffi.cast("double *", inputs[key].ctypes.data)
                    for key in ("u", "p", "k", "j", "scale")),
                  looped.ffi.cast("double *", outputs[name].ctypes.data)]
        key = f"c kernel {label} (looped in C)"
        out[key] = 1e6 * statistics.median(bench(100_000, *c_args) for _ in range(7))
        print(f"{key:50s} {out[key]:9.3f} us")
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
