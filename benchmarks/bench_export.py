"""The exported C99 controller: the cost of a step, of the pure-C loop and of the export.

Measures, on this machine (medians of ``--repeats`` runs):

* one ``NAME_step`` of SMC+RBF+EKF on the paper's arm (the EKF's prediction
  adaptive, as fjctl's default, and in one RK4 step per period), and of
  SMC+RBF alone, timed inside C (``repeat_steps``: no call overhead), from
  the loop's states a second into the Section 7 run;
* the pure-C loop of ``example_main.c`` (plant + controller + EKF), 10 s at
  0.1 ms, as a whole process;
* export plus compile of the three-block unit (controller, EKF, plant).

Run:  python benchmarks/bench_export.py [--repeats 5]

Writes benchmarks/results/export.json.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

import fjctl
from fjctl.ccore.compiler import find_compiler
from fjctl.ekf import ekf
from fjctl.export import export_c
from fjctl.signals import disturbance_pulse
from fjctl.smc import smc_controller

ROOT = Path(__file__).resolve().parents[1]
TS = 1e-4


def _step_time(export, repeats, steps=20000):
    library = export.load()
    times = []
    r = np.zeros(len(export.unit.r))
    y = np.zeros(len(export.unit.y))
    for _ in range(repeats):
        assert library.init() == 0
        library.repeat_steps(200, r, y)
        start = time.perf_counter()
        library.repeat_steps(steps, r, y)
        times.append((time.perf_counter() - start) / steps)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    robot = fjctl.models.paper_two_link()
    results = {"machine": find_compiler().version if find_compiler() else "no compiler"}
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        controller = smc_controller(robot, dt=TS)
        for label, estimator, params in (
                ("smc_rbf", None, None),
                ("smc_rbf_ekf_adaptive", ekf(robot, "new", "paper", dt=TS), None),
                ("smc_rbf_ekf_rk4", ekf(robot, "new", "paper", dt=TS), {"ekf.substeps": 1})):
            export = export_c(controller, estimator=estimator, out=out / label, params=params,
                              measure=False)
            results[f"step_{label}_us"] = _step_time(export, args.repeats) * 1e6
        plant = fjctl.plant(robot.perturbed(1.2, 1.2, 1.2), dt=TS,
                            disturbance=disturbance_pulse(robot.n))
        compile_times, loop_times = [], []
        compiler = find_compiler()
        for k in range(args.repeats):
            start = time.perf_counter()
            export = export_c(controller, estimator=ekf(robot, "new", "paper", dt=TS),
                              out=out / f"full{k}", plant=plant, measure=False)
            d = export.directory
            exe = d / "example"
            subprocess.run([*compiler.command, "-std=c99", "-O2", f"-I{d}",
                            str(d / "example_main.c"), str(d / f"{export.name}.c"),
                            str(d / f"{export.plant.name}.c"), "-o", str(exe), "-lm"],
                           check=True)
            compile_times.append(time.perf_counter() - start)
            start = time.perf_counter()
            subprocess.run([str(exe), "10", "100000"], check=True, capture_output=True)
            loop_times.append(time.perf_counter() - start)
        results["export_and_compile_s"] = float(np.median(compile_times))
        results["pure_c_loop_10s_s"] = float(np.median(loop_times))
    for key, value in results.items():
        print(f"{key}: {value}")
    path = ROOT / "benchmarks" / "results" / "export.json"
    path.write_text(json.dumps(results, indent=2) + "\n")


if __name__ == "__main__":
    main()
