"""Studies on Dask: scaling, scheduler overhead, memory, the 1,000-run study, the cost of 10^5 runs.

Every measurement runs in a fresh Python process with a fresh
:class:`distributed.LocalCluster` of single-threaded worker processes, on
the shipped robustness study (``StudySpec.from_toml("robustness")``, the
five controllers sampled at 0.1 ms over 3 s) with ``--samples`` samples:

* **warm-up**: the study with one sample (every controller's loop once) on
  two workers, so that the measurements below find the compiled C
  libraries in the cache.  With ``--cold`` the cache (``FJCTL_CACHE_DIR``)
  is an empty temporary directory, and the warm-up is the cold figure: what
  a first study on a fresh machine costs, the C compilation of every
  controller's loop included;
* **scaling**: the same study with 1 and with 2 workers (the default 40
  samples make 200 runs, 20 chunks: enough that the last chunk, which one
  worker finishes while the other waits, is a small share); throughput is
  runs per second of ``summary["execution"]["wall_time_s"]`` (from the
  first task submitted to the last result; the cluster's start and the
  workers' ``import fjctl``, done before, are reported apart).  Medians of
  ``--repeats`` (default 1), the two alternating;
* **scheduler overhead**: the 1-worker study's wall time against the sum
  of its runs' ``wall_time_s`` (what Dask adds around the runs), and
  against the same chunks run one after the other by
  :func:`fjctl.studies.engine.run_chunk` in a fresh process without Dask,
  ``(dask - serial) / serial``; the two tables' metrics and statuses are
  compared to the bit;
* **memory**: ``summary["execution"]["peak_rss_mb_per_worker"]`` (peak
  resident set of each worker process);
* ``--thousand``: the 1,000-run robustness study (200 samples, five
  controllers) on 2 workers, end to end (cluster start included): wall
  time, CPU time of the worker processes (their ``getrusage``, and the sum
  of the runs' wall times beside it), statuses;
* **per-run cost** by controller: the median ``wall_time_s`` of the ok runs
  (from the ``--thousand`` study when it ran, else the 1-worker studies),
  and from it the estimate of a 10^5-run study on 100 workers.

The 2-core machine these targets are set for must be otherwise idle: the
load average before and after is recorded, and so is the C compiler the
loops are compiled with (:func:`fjctl.ccore.find_compiler`, with
``$FJCTL_CFLAGS`` when set).  Run:

    python benchmarks/bench_studies.py [--samples 10] [--repeats 1] [--thousand] [--cold]

Writes benchmarks/results/studies.json and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent
RESULTS = ROOT / "benchmarks" / "results" / "studies.json"
#: The issue's targets.
TARGETS = {"scaling_ratio_min": 1.8, "overhead_max": 0.05, "thousand_wall_max_s": 600.0,
           "peak_rss_mb_max": 500.0}
#: The study the estimate extrapolates to.
ESTIMATE_RUNS, ESTIMATE_WORKERS = 100_000, 100


# -- the child processes ------------------------------------------------------------------


def _cpu_seconds() -> float:
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _import_fjctl() -> float:
    """Import what a worker needs for its first run; the seconds it took."""
    start = time.perf_counter()
    import fjctl.studies.engine  # noqa: F401

    return time.perf_counter() - start


def _spec(samples: int) -> Any:
    from fjctl.studies import StudySpec

    return StudySpec.from_toml("robustness").with_samples(samples)


def _fingerprint(rows: list[dict[str, Any]], columns: list[str]) -> str:
    """The non-volatile outcome of the runs, in run order, as text (NaN included)."""
    ordered = sorted(rows, key=lambda r: int(r["run"]))
    return json.dumps([[int(r["run"]), str(r["status"])] + [float(r[c]) for c in columns]
                       for r in ordered])


def _per_controller(rows: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for c in dict.fromkeys(str(r["controller"]) for r in rows):
        mine = [r for r in rows if r["controller"] == c]
        ok = [float(r["wall_time_s"]) for r in mine if r["status"] == "ok"]
        out[c] = {"runs": len(mine), "ok": len(ok),
                  "median_wall_s": statistics.median(ok) if ok else None,
                  "mean_wall_s": statistics.fmean(ok) if ok else None,
                  "max_wall_s": max(ok) if ok else None}
    return out


def child_dask(samples: int, workers: int, warm_workers: bool) -> dict[str, Any]:
    """One study on a fresh local cluster of ``workers`` processes."""
    import logging

    from distributed import Client, LocalCluster

    from fjctl.studies import run_study
    from fjctl.studies.scenario import metric_columns

    spec = _spec(samples)
    start = time.perf_counter()
    cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                           dashboard_address=":0", silence_logs=logging.ERROR)
    client = Client(cluster)
    started = time.perf_counter()
    imports = client.run(_import_fjctl) if warm_workers else {}
    warmed = time.perf_counter()
    try:
        cpu_before = client.run(_cpu_seconds)
        result = run_study(spec, client=client, progress=False, figures=False)
        cpu_after = client.run(_cpu_seconds)
    finally:
        client.close()
        cluster.close()
    end = time.perf_counter()
    rows = result.table.to_dict("records")
    execution = result.summary["execution"]
    return {
        "samples": samples, "workers": workers, "runs": len(rows),
        "chunk_size": spec.chunk_size, "chunks": execution["chunks"],
        "cluster_start_s": started - start,
        "worker_import_s": {str(k): v for k, v in imports.items()},
        "warm_workers_s": warmed - started,
        "wall_time_s": execution["wall_time_s"],
        "end_to_end_s": end - start,
        "runs_wall_sum_s": float(sum(float(r["wall_time_s"]) for r in rows)),
        "worker_cpu_s": {str(k): cpu_after[k] - cpu_before.get(k, 0.0) for k in cpu_after},
        "peak_rss_mb_per_worker": execution["peak_rss_mb_per_worker"],
        "statuses": {s: int(n) for s, n in result.table["status"].value_counts().items()},
        "reasons": sorted({str(r["reason"]) for r in rows if r["status"] != "ok"}),
        "per_controller": _per_controller(rows),
        "fingerprint": _fingerprint(rows, metric_columns(spec.metrics)),
    }


def child_serial(samples: int) -> dict[str, Any]:
    """The same chunks, one after the other in this process, without Dask."""
    from fjctl.studies.engine import chunk_runs, run_chunk, study_runs
    from fjctl.studies.scenario import metric_columns

    import_s = _import_fjctl()
    spec = _spec(samples)
    chunks = chunk_runs(study_runs(spec), spec.chunk_size)
    start = time.perf_counter()
    rows = [row for c, chunk in enumerate(chunks) for row in run_chunk(spec, c, chunk)]
    wall = time.perf_counter() - start
    return {"samples": samples, "runs": len(rows), "import_s": import_s, "wall_time_s": wall,
            "runs_wall_sum_s": float(sum(float(r["wall_time_s"]) for r in rows)),
            "per_controller": _per_controller(rows),
            "fingerprint": _fingerprint(rows, metric_columns(spec.metrics))}


# -- the parent ----------------------------------------------------------------------------


def _child(kind: str, env: dict[str, str], **kwargs: Any) -> dict[str, Any]:
    """Run one measurement in a fresh Python process; its result."""
    proc = subprocess.run(
        [sys.executable, __file__, "--child", json.dumps({"kind": kind, **kwargs})],
        capture_output=True, text=True, env=env, cwd=ROOT, check=False)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"measurement {kind} {kwargs} failed (exit {proc.returncode}):\n"
                           f"{proc.stderr[-4000:]}")
    return json.loads(lines[-1][len("RESULT "):])


def _median(values: list[float]) -> float:
    return float(statistics.median(values))


def _estimate(per_run_s: float, efficiency: float, first_s: float | None) -> dict[str, Any]:
    """Wall time of ESTIMATE_RUNS runs on ESTIMATE_WORKERS workers.

    T = R t / (W e) + t_first: R runs of mean cost t shared by W workers
    with parallel efficiency e (measured on this machine's two workers, at
    most 1), plus the compilation every machine pays once when its caches
    are empty (t_first, the cold warm-up; 0 with shared warm caches).
    """
    e = min(1.0, efficiency)
    compute = ESTIMATE_RUNS * per_run_s / (ESTIMATE_WORKERS * e)
    return {"runs": ESTIMATE_RUNS, "workers": ESTIMATE_WORKERS, "per_run_s": per_run_s,
            "efficiency": e, "compute_s": compute, "first_compile_s": first_s,
            "total_s": compute + (first_s or 0.0),
            "cpu_hours": ESTIMATE_RUNS * per_run_s / 3600.0,
            "formula": "T = R * t_run / (W * e) + t_first"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--samples", type=int, default=40,
                        help="samples per controller of the scaling and overhead study "
                             "(5 controllers: 5 x samples runs in chunks of 10; default 40)")
    parser.add_argument("--repeats", type=int, default=1,
                        help="repeats of each scaling and overhead measurement (medians; "
                             "default 1)")
    parser.add_argument("--thousand", action="store_true",
                        help="also the 1,000-run robustness study on 2 workers")
    parser.add_argument("--cold", action="store_true",
                        help="empty temporary compiled caches: the warm-up is the cold figure")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        job = json.loads(args.child)
        kind = job.pop("kind")
        result = child_dask(**job) if kind == "dask" else child_serial(**job)
        print("RESULT " + json.dumps(result))
        return
    for name in ("samples", "repeats"):
        if getattr(args, name) < 1:
            parser.error(f"--{name} must be a positive integer, got {getattr(args, name)}")

    env = dict(os.environ)
    tmp = None
    if args.cold:
        tmp = tempfile.TemporaryDirectory(prefix="fjctl-bench-studies-")
        env["FJCTL_CACHE_DIR"] = str(Path(tmp.name) / "fjctl")
    import dask
    import distributed

    from fjctl.ccore import find_compiler
    from fjctl.ccore.compiler import describe

    compiler = find_compiler()
    results: dict[str, Any] = {
        "machine": {"cpu_count": os.cpu_count(), "platform": platform.platform(),
                    "python": sys.version.split()[0],
                    "dask": dask.__version__, "distributed": distributed.__version__,
                    "c_compiler": describe(compiler),
                    "c_compiler_identity": None if compiler is None else compiler.identity,
                    "FJCTL_CFLAGS": env.get("FJCTL_CFLAGS", "")},
        "config": {"samples": args.samples, "repeats": args.repeats, "cold": args.cold,
                   "thousand": args.thousand, "study": "robustness"},
        "targets": TARGETS, "load_before": os.getloadavg(),
    }
    if compiler is None:
        print("note: no C compiler -- the loops run interpreted; the figures are not those "
              "of a normal installation", file=sys.stderr)
    elif env.get("FJCTL_CFLAGS"):
        print(f"note: FJCTL_CFLAGS={env['FJCTL_CFLAGS']!r} -- the libraries are built with "
              "these flags; the figures are not those of a normal installation",
              file=sys.stderr)
    try:
        print("warm-up: robustness, 1 sample, 2 workers ...", file=sys.stderr, flush=True)
        warm = _child("dask", env, samples=1, workers=2, warm_workers=False)
        results["warm_up"] = {**warm, "caches_empty_before": args.cold}

        one: list[dict[str, Any]] = []
        two: list[dict[str, Any]] = []
        serial: list[dict[str, Any]] = []
        for r in range(args.repeats):
            print(f"repeat {r + 1}/{args.repeats}: 1 worker, 2 workers, serial "
                  f"({5 * args.samples} runs each) ...", file=sys.stderr, flush=True)
            one.append(_child("dask", env, samples=args.samples, workers=1, warm_workers=True))
            two.append(_child("dask", env, samples=args.samples, workers=2, warm_workers=True))
            serial.append(_child("serial", env, samples=args.samples))
        n_runs = one[0]["runs"]
        thr1 = _median([n_runs / m["wall_time_s"] for m in one])
        thr2 = _median([n_runs / m["wall_time_s"] for m in two])
        results["scaling"] = {"runs": n_runs, "throughput_1_runs_per_s": thr1,
                              "throughput_2_runs_per_s": thr2, "ratio": thr2 / thr1,
                              "one_worker": one, "two_workers": two}
        dask_wall = _median([m["wall_time_s"] for m in one])
        sum_runs = _median([m["runs_wall_sum_s"] for m in one])
        serial_wall = _median([m["wall_time_s"] for m in serial])
        results["overhead"] = {
            "dask_wall_s": dask_wall, "runs_wall_sum_s": sum_runs, "serial_wall_s": serial_wall,
            "vs_runs": (dask_wall - sum_runs) / sum_runs,
            "vs_serial": (dask_wall - serial_wall) / serial_wall,
            "per_task_ms": 1e3 * (dask_wall - sum_runs) / one[0]["chunks"],
            "identical_to_serial": all(m["fingerprint"] == s["fingerprint"]
                                       for m, s in zip(one, serial, strict=True)),
            "identical_1_2_workers": all(a["fingerprint"] == b["fingerprint"]
                                         for a, b in zip(one, two, strict=True)),
            "serial": serial,
        }
        peaks = [v for m in one + two for v in m["peak_rss_mb_per_worker"].values()]
        results["memory"] = {"peak_rss_mb_max": max(peaks), "peak_rss_mb_median": _median(peaks)}
        source = "1-worker studies"
        per_controller: dict[str, Any] = {}
        for m in one:
            for c, stats in m["per_controller"].items():
                per_controller.setdefault(c, []).append(stats["median_wall_s"])
        cost = {c: _median([v for v in vs if v is not None]) for c, vs in per_controller.items()
                if any(v is not None for v in vs)}
        if args.thousand:
            print("the 1,000-run study: robustness, 200 samples, 2 workers ...", file=sys.stderr,
                  flush=True)
            big = _child("dask", env, samples=200, workers=2, warm_workers=False)
            results["thousand"] = {**big, "worker_cpu_sum_s": sum(big["worker_cpu_s"].values()),
                                   "cpu_proxy": "runs_wall_sum_s: the sum of the runs' wall "
                                                "times; worker_cpu_s: getrusage of each worker"}
            cost = {c: s["median_wall_s"] for c, s in big["per_controller"].items()
                    if s["median_wall_s"] is not None}
            source = "1,000-run study"
        if not cost:
            raise RuntimeError("no run finished: no per-run cost to report; see the "
                               "reasons in the measurements")
        results["per_run_cost"] = {"source": source, "median_wall_s": cost,
                                   "mean_of_medians_s": statistics.fmean(cost.values())}
        efficiency = results["scaling"]["ratio"] / 2.0
        per_run = results["per_run_cost"]["mean_of_medians_s"]
        results["estimate"] = {
            "shared_warm_caches": _estimate(per_run, efficiency, None),
            "each_machine_compiles": _estimate(
                per_run, efficiency, warm["end_to_end_s"] if args.cold else None),
        }
    finally:
        if tmp is not None:
            tmp.cleanup()
    results["load_after"] = os.getloadavg()
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(_without_fingerprints(results), indent=1))
    _print(results)
    print(f"wrote {RESULTS.relative_to(ROOT)}")


def _without_fingerprints(value: Any) -> Any:
    """``value`` without the runs' fingerprints (compared already; long)."""
    if isinstance(value, dict):
        return {k: _without_fingerprints(v) for k, v in value.items() if k != "fingerprint"}
    if isinstance(value, list):
        return [_without_fingerprints(v) for v in value]
    return value


def _print(results: dict[str, Any]) -> None:
    def check(ok: bool) -> str:
        return "meets" if ok else "MISSES"

    t = results["targets"]
    warm, sc, ov, mem = (results["warm_up"], results["scaling"], results["overhead"],
                         results["memory"])
    label = "cold (empty caches)" if warm["caches_empty_before"] else "warm-up (caches as found)"
    print(f"load average before {results['load_before'][0]:.2f}, after "
          f"{results['load_after'][0]:.2f}; C compiler {results['machine']['c_compiler']}; "
          f"medians of {results['config']['repeats']} repeat(s)")
    print(f"{label:34s} {warm['runs']} runs on 2 workers: {warm['end_to_end_s']:.1f} s end to "
          f"end ({warm['wall_time_s']:.1f} s study, {warm['cluster_start_s']:.1f} s cluster)")
    print(f"{'throughput, 1 worker':34s} {sc['throughput_1_runs_per_s']:.3f} runs/s "
          f"({sc['runs']} runs)")
    print(f"{'throughput, 2 workers':34s} {sc['throughput_2_runs_per_s']:.3f} runs/s")
    print(f"{'scaling ratio':34s} {sc['ratio']:.2f}x   target >= {t['scaling_ratio_min']}: "
          f"{check(sc['ratio'] >= t['scaling_ratio_min'])}")
    print(f"{'overhead vs the runs wall times':34s} {100 * ov['vs_runs']:+.1f} %  "
          f"({ov['dask_wall_s']:.1f} s study, {ov['runs_wall_sum_s']:.1f} s of runs; "
          f"{ov['per_task_ms']:.0f} ms per task)   target <= {100 * t['overhead_max']:.0f} %: "
          f"{check(ov['vs_runs'] <= t['overhead_max'])}")
    print(f"{'overhead vs serial, no Dask':34s} {100 * ov['vs_serial']:+.1f} %  "
          f"({ov['serial_wall_s']:.1f} s serial)   target <= {100 * t['overhead_max']:.0f} %: "
          f"{check(ov['vs_serial'] <= t['overhead_max'])}")
    print(f"{'tables identical (serial; 1 vs 2)':34s} {ov['identical_to_serial']}; "
          f"{ov['identical_1_2_workers']}")
    print(f"{'peak memory per worker':34s} {mem['peak_rss_mb_max']:.0f} MB max   target <= "
          f"{t['peak_rss_mb_max']:.0f} MB: {check(mem['peak_rss_mb_max'] <= t['peak_rss_mb_max'])}")
    if "thousand" in results:
        big = results["thousand"]
        print(f"{'1,000-run study, 2 workers':34s} {big['end_to_end_s']:.0f} s end to end "
              f"({big['wall_time_s']:.0f} s study); worker CPU {big['worker_cpu_sum_s']:.0f} s, "
              f"runs' wall sum {big['runs_wall_sum_s']:.0f} s; {big['statuses']}   target <= "
              f"{t['thousand_wall_max_s']:.0f} s: "
              f"{check(big['end_to_end_s'] <= t['thousand_wall_max_s'])}")
    cost = results["per_run_cost"]
    print(f"per-run cost (median wall of ok runs, {cost['source']}):")
    for c, v in cost["median_wall_s"].items():
        print(f"    {c:12s} {v:.3f} s")
    for name, e in results["estimate"].items():
        first = e["first_compile_s"]
        if name == "each_machine_compiles" and first is None:
            print("estimate, each machine compiles: run with --cold for its first-compile term")
            continue
        first_text = f" + {first:.0f} s" if first else ""
        print(f"estimate, {name.replace('_', ' ')}: {e['formula']} = {e['runs']} x "
              f"{e['per_run_s']:.3f} s / ({e['workers']} x {e['efficiency']:.2f}){first_text} "
              f"= {e['total_s'] / 60:.1f} min ({e['cpu_hours']:.1f} CPU hours)")


if __name__ == "__main__":
    main()
