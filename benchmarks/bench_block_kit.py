"""Cold and warm start, and foreign blocks in compiled loops: the block kit's speed targets.

Every measurement runs in a fresh Python process, so "cold" means what a
new user meets: ``FJCTL_CACHE_DIR`` points at an empty folder, and the
first :func:`fjctl.simulate` compiles the loop's C (:mod:`fjctl.ccore`:
the diagram's translation unit and the integrators' library).  With
``--base REV`` the same measurements run side by side on another commit of
fjctl (checked out in a temporary git worktree; the process imports the
package from there), so ratios compare like with like; the revision must
run in this environment (the C core).

Measured (wall time, and the CPU time of the whole process):

* ``cold_first_simulate``: the first :func:`fjctl.simulate` (0.1 s of
  simulated time) of the paper's SMC+RBF+EKF loop (20 % model uncertainty,
  disturbances, covariances of :func:`fjctl.ekf.physical_covariances`),
  empty caches; the process's whole wall time, imports included, the part
  from building the loop to the result, and the CPU time of the process
  with the C compiler processes it waited for; median of ``--repeats`` runs,
  each from empty caches;
* ``new_diagram``: then, in a new process with the caches the first one
  left, a diagram of the same block types wired differently (without the
  disturbance block), to its first result: its translation unit is new and
  compiles, the integrators' library is found in the cache;
* ``warm_10s``: the 10 s paper scenario with warm caches, median of
  ``--repeats`` runs in one process;
* ``foreign`` (current code only): the EKF loop of :func:`fjctl.closed_loop`
  against the same loop with a user's ``control.ss`` low-pass on the
  measured motor angles (compiled to C matrices), and with a user's
  ``control.nlsys`` PD controller in place of the SMC (called back into
  Python from the C loop; the diagrams of ``tests/diagram_catalogue.py``),
  1 s each, warm, median of ``--repeats``; wall time, RHS calls and time
  per RHS call;
* ``cold_reproduce`` (with ``--reproduce``): ``fjctl reproduce`` with empty
  caches.

Run:  python benchmarks/bench_block_kit.py [--base REV] [--repeats 3] [--reproduce]

Writes benchmarks/results/block_kit.json.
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
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

_PRELUDE = textwrap.dedent(
    """
    import json, resource, sys, time
    start = time.perf_counter()
    import numpy as np
    import fjctl
    from fjctl.closedloop import closed_loop, closed_loop_x0, simulate
    from fjctl.ekf import ekf, physical_covariances
    from fjctl.signals import disturbance_pulse
    from fjctl.smc import smc_controller
    imported = time.perf_counter() - start

    def paper_loop(disturbed=True):
        robot = fjctl.models.paper_two_link()
        return closed_loop(
            robot, smc_controller(robot, rbf=True), plant=robot.perturbed(1.2, 1.2, 1.2),
            estimator=ekf(robot, state="new", **physical_covariances(robot, "new")),
            disturbance=disturbance_pulse(robot.n) if disturbed else None,
        )

    def cpu():
        # this process and the C compiler processes it waited for
        return sum(u.ru_utime + u.ru_stime for u in (
            resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)))

    def report(**values):
        values.update(process_wall=time.perf_counter() - start, process_cpu=cpu(),
                      imported=imported, fjctl=fjctl.__file__)
        print("RESULT " + json.dumps(values))
    """
)

_FIRST = _PRELUDE + textwrap.dedent(
    """
    built = time.perf_counter()
    loop = paper_loop(DISTURBED)
    resp = simulate(loop, 0.1, closed_loop_x0(loop))
    report(to_result=time.perf_counter() - built, rhs_calls=resp.rhs_calls)
    """
)

_WARM = _PRELUDE + textwrap.dedent(
    """
    loop = paper_loop()
    x0 = closed_loop_x0(loop)
    simulate(loop, 0.1, x0)  # loads (or compiles) once
    walls, cpus = [], []
    for _ in range(REPEATS):
        c = cpu()
        resp = simulate(loop, 10.0, x0)
        walls.append(resp.wall_time)
        cpus.append(cpu() - c)
    report(walls=walls, cpus=cpus, rhs_calls=resp.rhs_calls)
    """
)

_FOREIGN = _PRELUDE + textwrap.dedent(
    """
    import warnings
    sys.path.insert(0, TESTS)
    from diagram_catalogue import ekf_loop_with_measurement_filter, ekf_loop_with_user_pd
    warnings.simplefilter("ignore")
    robot = fjctl.models.paper_two_link()
    loops = {
        "all_fjctl": closed_loop(robot, estimator=ekf(robot, "new"), name="all_fjctl"),
        "user_ss_lowpass": ekf_loop_with_measurement_filter(),
        "user_nlsys_pd": ekf_loop_with_user_pd(),
    }
    results = {}
    for name, loop in loops.items():
        x0 = closed_loop_x0(loop)
        simulate(loop, 0.05, x0)  # compiles the wiring
        walls, calls = [], 0
        for _ in range(REPEATS):
            resp = simulate(loop, 1.0, x0)
            walls.append(resp.wall_time)
            calls = resp.rhs_calls
        results[name] = {"walls": walls, "rhs_calls": calls,
                         "fusion": resp.solver["fusion"], "method": resp.solver["method"]}
    report(loops=results)
    """
)


def _run(code: str, cwd: Path, cache: Path) -> dict:
    env = dict(os.environ, FJCTL_CACHE_DIR=str(cache))
    done = subprocess.run([sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"benchmark process failed in {cwd}:\n{done.stderr[-3000:]}")
    line = [x for x in done.stdout.splitlines() if x.startswith("RESULT ")][-1]
    result = json.loads(line[len("RESULT "):])
    if not result["fjctl"].startswith(str(cwd)):
        raise RuntimeError(f"imported {result['fjctl']}, not the fjctl of {cwd}")
    return result


def _substitute(code: str, **values: object) -> str:
    for key, value in values.items():
        code = code.replace(key, repr(value))
    return code


def _median_run(runs: list[dict]) -> dict:
    """The run of median time to result, with every run's times beside it."""
    ordered = sorted(runs, key=lambda r: r["to_result"])
    return {**ordered[len(ordered) // 2],
            "runs": [{k: r[k] for k in ("to_result", "process_wall", "process_cpu")}
                     for r in runs]}


def measure(tree: Path, repeats: int, label: str) -> dict:
    """The cold, new-diagram and warm figures of the fjctl in ``tree`` (medians of ``repeats``)."""
    out: dict = {}
    firsts, news = [], []
    for _ in range(repeats):
        # each repeat starts from empty caches
        with tempfile.TemporaryDirectory(prefix="fjctl-bench-") as tmp:
            cache = Path(tmp)
            firsts.append(_run(_substitute(_FIRST, DISTURBED=True), tree, cache))
            news.append(_run(_substitute(_FIRST, DISTURBED=False), tree, cache))
    first = out["cold_first_simulate"] = _median_run(firsts)
    print(f"[{label}] cold first simulate, median of {repeats}: {first['to_result']:.1f} s "
          f"from building the loop ({first['process_wall']:.1f} s process wall, "
          f"{first['process_cpu']:.1f} s CPU with the compiler; "
          f"{first['imported']:.1f} s imports); "
          f"all: {', '.join(f'{r:.1f}' for r in sorted(x['to_result'] for x in firsts))} s")
    new = out["new_diagram"] = _median_run(news)
    print(f"[{label}] new diagram of the same block types, median of {repeats}: "
          f"{new['to_result']:.2f} s to the first result ({new['process_wall']:.1f} s wall "
          f"and {new['process_cpu']:.1f} s CPU for the process); "
          f"all: {', '.join(f'{r:.2f}' for r in sorted(x['to_result'] for x in news))} s")
    with tempfile.TemporaryDirectory(prefix="fjctl-bench-") as tmp:
        cache = Path(tmp)
        _run(_substitute(_FIRST, DISTURBED=True), tree, cache)  # fills the caches
        warm = _run(_substitute(_WARM, REPEATS=repeats), tree, cache)
        out["warm_10s"] = warm
        print(f"[{label}] warm 10 s scenario: median {statistics.median(warm['walls']):.2f} s "
              f"wall ({statistics.median(warm['cpus']):.2f} s CPU), {warm['rhs_calls']} RHS")
    return out


def foreign(repeats: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="fjctl-bench-") as tmp:
        result = _run(_substitute(_FOREIGN, REPEATS=repeats, TESTS=str(ROOT / "tests")), ROOT,
                      Path(tmp))
    loops = result["loops"]
    base = statistics.median(loops["all_fjctl"]["walls"])
    for name, entry in loops.items():
        wall = statistics.median(entry["walls"])
        entry["wall_median"] = wall
        entry["ratio_to_all_fjctl"] = wall / base
        entry["us_per_rhs_call"] = 1e6 * wall / max(entry["rhs_calls"], 1)
        print(f"[foreign] {name:16s} {wall:6.2f} s for 1 s ({entry['ratio_to_all_fjctl']:.2f}x), "
              f"{entry['rhs_calls']} RHS, {entry['us_per_rhs_call']:.1f} us per RHS call; "
              f"python: {entry['fusion']['python']}, linear: {entry['fusion']['linear']}")
    return loops


def cold_reproduce(tree: Path) -> dict:
    with tempfile.TemporaryDirectory(prefix="fjctl-bench-") as tmp:
        env = dict(os.environ, FJCTL_CACHE_DIR=str(Path(tmp) / "cache"))
        before = os.times()
        start = time.perf_counter()
        done = subprocess.run([sys.executable, "-m", "fjctl", "reproduce", "--out",
                               str(Path(tmp) / "out"), "--quiet"], cwd=tree, env=env,
                              capture_output=True, text=True, check=False)
        wall = time.perf_counter() - start
        after = os.times()
    cpu = (after.children_user - before.children_user) + (after.children_system
                                                          - before.children_system)
    print(f"cold fjctl reproduce: {wall:.1f} s wall, {cpu:.1f} s CPU (exit {done.returncode})")
    return {"wall": wall, "cpu": cpu, "returncode": done.returncode}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", help="git revision to measure side by side")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--reproduce", action="store_true", help="also a cold fjctl reproduce")
    args = parser.parse_args()
    results: dict = {"current": measure(ROOT, args.repeats, "current")}
    if args.base:
        with tempfile.TemporaryDirectory(prefix="fjctl-base-") as tmp:
            tree = Path(tmp) / "tree"
            subprocess.run(["git", "worktree", "add", "--detach", str(tree), args.base],
                           cwd=ROOT, check=True, capture_output=True)
            try:
                results["base"] = {"revision": args.base,
                                   **measure(tree, args.repeats, f"base {args.base}")}
            finally:
                subprocess.run(["git", "worktree", "remove", "--force", str(tree)], cwd=ROOT,
                               check=False, capture_output=True)
        for key in ("cold_first_simulate", "new_diagram"):
            cur, old = results["current"][key], results["base"][key]
            print(f"{key}: {old['to_result']:.1f} s -> {cur['to_result']:.1f} s to the result")
        cur = statistics.median(results["current"]["warm_10s"]["walls"])
        old = statistics.median(results["base"]["warm_10s"]["walls"])
        print(f"warm 10 s scenario: {old:.2f} s -> {cur:.2f} s (ratio {cur / old:.2f})")
    results["foreign"] = foreign(args.repeats)
    if args.reproduce:
        results["cold_reproduce"] = cold_reproduce(ROOT)
    out = ROOT / "benchmarks" / "results" / "block_kit.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
