"""Flexible-joint models from URDF: deriving the Panda, loading it, compiling it, evaluating it.

Measures, on this machine, for the Franka Panda of ``fjctl/data/urdf`` (7
joints, fingers locked):

* deriving it from the URDF in a fresh process with an empty cache (M, C,
  G, the derivative pieces by forward mode, printed as Python and C),
  wall time from before ``import fjctl``, and loading it again from the
  cache; each also split into the import of fjctl (python-control and
  SciPy are most of it) and the :func:`~fjctl.urdf.from_urdf` call;
* compiling its model C (every piece and the composition kernels) into a
  library;
* one evaluation of the flexible-joint plant's right-hand side (39), timed
  inside C (``fjctl_eval_repeat``);
* the sampled SMC+RBF and SMC+RBF+EKF loops (new-state EKF with (47), one
  RK4 step per period), 10 s at 1 kHz, warm, with the gains
  :func:`fjctl.gain_design.design_gains` gives for this arm at 1 kHz
  (``B_f = 0.572 A_f``, ``gamma_s = 200``); illustrative springs and motors
  (5000 N m/rad, 0.5 kg m^2).

Run:  python benchmarks/bench_urdf.py [--repeats 3]

Writes benchmarks/results/urdf.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
PANDA = ROOT / "fjctl" / "data" / "urdf" / "panda.urdf"
LOCKED = {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}

_CODE = textwrap.dedent(f"""
    import json, time
    start = time.perf_counter()
    from fjctl.urdf import from_urdf
    imported = time.perf_counter()
    robot = from_urdf({str(PANDA)!r}, stiffness=5000.0, motor_inertia=0.5, locked={LOCKED!r})
    end = time.perf_counter()
    print("RESULT " + json.dumps({{"seconds": end - start, "import_s": imported - start,
                                  "from_urdf_s": end - imported}}))
""")


def _run(cache: str) -> dict:
    env = dict(os.environ, FJCTL_CACHE_DIR=cache)
    done = subprocess.run([sys.executable, "-c", _CODE], capture_output=True, text=True,
                          env=env, check=True)
    line = next(s for s in done.stdout.splitlines() if s.startswith("RESULT "))
    return json.loads(line[len("RESULT "):])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cold, warm = [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as cache:
            cold.append(_run(cache))
            warm.append(_run(cache))

    def median(runs: list[dict], key: str) -> float:
        return float(np.median([r[key] for r in runs]))

    # whole process from before `import fjctl`; and the from_urdf call alone
    results = {"derive_cold_s": median(cold, "seconds"), "load_warm_s": median(warm, "seconds"),
               "import_fjctl_s": median(warm, "import_s"),
               "from_urdf_warm_s": median(warm, "from_urdf_s"),
               "from_urdf_cold_s": median(cold, "from_urdf_s")}
    import fjctl
    from fjctl.ccore.diagram import compile_diagram
    from fjctl.ccore.models import build_model_library, model_c_source
    from fjctl.urdf import from_urdf

    with tempfile.TemporaryDirectory() as cache:
        os.environ["FJCTL_CACHE_DIR"] = cache
        robot = from_urdf(PANDA, stiffness=5000.0, motor_inertia=0.5, locked=LOCKED)
        start = time.perf_counter()
        build_model_library(model_c_source(robot))
        results["compile_model_c_s"] = time.perf_counter() - start
        plant = fjctl.plant(robot)
        start = time.perf_counter()
        compiled = compile_diagram(plant)
        results["compile_plant_diagram_s"] = time.perf_counter() - start
        x = np.concatenate([np.full(7, 0.3), np.full(7, 0.1), np.full(7, 0.29), np.full(7, 0.1)])
        times = [compiled.evaluation_time(0.0, x, np.zeros(plant.ninputs), count=10000) / 10000
                 for _ in range(5)]
        results["plant_rhs_us"] = float(np.median(times)) * 1e6
        from fjctl.digital.ekf import discrete_ekf
        from fjctl.gain_design import FAST_RATIO
        from fjctl.gains import PAPER_GAINS
        from fjctl.reference import sinusoid
        from fjctl.signals import measurement_noise
        from fjctl.smc import smc_controller

        gains = PAPER_GAINS.replace(B_f=FAST_RATIO * 400.0, gamma_s=200.0)
        reference = sinusoid(np.full(7, 0.1), omega=np.pi, phase=np.linspace(0.0, 1.0, 7))
        for label, with_ekf in (("smc_rbf", False), ("smc_rbf_ekf", True)):
            estimator = discrete_ekf(robot, "new", "paper", dt=1e-3, substeps=1) \
                if with_ekf else None
            noise = measurement_noise(7, 1e-4, duration=10.5, seed=0, dt=1e-3, rate=1e3) \
                if with_ekf else None
            loop = fjctl.closed_loop(robot, smc_controller(robot, gains=gains, dt=1e-3),
                                     plant=robot, estimator=estimator, reference=reference,
                                     noise=noise, dt=1e-3)
            fjctl.simulate(loop, 0.1)
            walls = [fjctl.simulate(loop, 10.0).wall_time for _ in range(args.repeats)]
            results[f"sampled_{label}_10s_1khz_s"] = float(np.median(walls))
    for key, value in results.items():
        print(f"{key}: {value:.4g}")
    (ROOT / "benchmarks" / "results" / "urdf.json").write_text(json.dumps(results, indent=2)
                                                             + "\n")


if __name__ == "__main__":
    main()
