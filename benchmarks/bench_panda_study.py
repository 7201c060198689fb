"""The 500-run Panda robustness study (``fjctl study panda_robustness``), cold and warm.

Runs the shipped spec (five controllers x 100 samples on the Franka Panda
at 1 kHz, fingers locked, illustrative springs and motors) as a user
would, in a fresh process:

* **cold**: empty fjctl cache (``FJCTL_CACHE_DIR``) and an empty ``HOME``
  (no compiler or Dask caches): the run derives the Panda from its URDF,
  designs its gains for 1 kHz, compiles every loop and runs the 500 runs;
* **warm**: the same command again on the filled cache (``--no-resume``:
  every run simulated again).

Reports whole-process wall time and the CPU time of the process and its
children, each worker's peak memory (from the study's ``summary.json``)
and the count of each outcome.

Run:  python benchmarks/bench_panda_study.py [--workers 2] [--samples 100]

Writes benchmarks/results/panda_study.json.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results" / "panda_study.json"


def _run(cache: str, home: str, out: str, workers: int, samples: int) -> dict[str, object]:
    env = {**os.environ, "FJCTL_CACHE_DIR": cache, "HOME": home, "MPLBACKEND": "Agg"}
    env.pop("XDG_CACHE_HOME", None)
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "fjctl", "study", "panda_robustness", "--workers",
                    str(workers), "--samples", str(samples), "--out", out, "--no-resume",
                    "--quiet"], env=env, check=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    summary = json.loads((Path(out) / "summary.json").read_text())
    return {
        "wall_s": wall,
        "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
        "peak_rss_mb_per_worker": sorted(
            summary["execution"]["peak_rss_mb_per_worker"].values()),
        "statuses": summary["totals"]["statuses"],
        "by_controller": {g["key"]["controller"]: g["statuses"] for g in summary["groups"]},
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--samples", type=int, default=100)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as root:
        cache, home, out = (os.path.join(root, d) for d in ("cache", "home", "out"))
        os.makedirs(home)
        results = {"cold": _run(cache, home, out, args.workers, args.samples),
                   "warm": _run(cache, home, out, args.workers, args.samples),
                   "runs": 5 * args.samples, "workers": args.workers}
    RESULTS.parent.mkdir(exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2))
    for reading in ("cold", "warm"):
        r = results[reading]
        print(f"{reading}: {r['wall_s']:.0f} s wall, {r['cpu_s']:.0f} s CPU, peak "
              f"{max(r['peak_rss_mb_per_worker']):.0f} MB per worker; {r['statuses']}")


if __name__ == "__main__":
    main()
