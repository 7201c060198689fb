"""``fjctl study SPEC.toml``: run a study from a spec file on Dask workers."""

from __future__ import annotations

import sys
import time
from typing import Any

__all__ = ["add_command"]


def _cmd_study(args: Any) -> int:
    from .engine import run_study
    from .scenario import STATUSES
    from .spec import StudySpec

    def fail(message: str, status: int = 2) -> int:
        print(f"fjctl study: {message}", file=sys.stderr)
        return status

    try:
        spec = StudySpec.from_toml(args.spec)
        if args.samples is not None:
            spec = spec.with_samples(args.samples)
    except (OSError, TypeError, ValueError) as exc:
        return fail(str(exc))
    if args.workers is not None and args.workers < 1:
        return fail(f"--workers must be a positive integer, got {args.workers}")
    out = args.out or f"study_{spec.name}"
    if not args.quiet:
        print(f"fjctl study: {spec.name}: {spec.n_runs} runs "
              f"({len(spec.controllers)} controllers x {len(spec.space.cells())} cells x "
              f"{spec.samples} samples) -> {out}", file=sys.stderr)
    start = time.perf_counter()
    try:
        result = run_study(spec, out, workers=args.workers, scheduler=args.scheduler,
                           resume=not args.no_resume, progress=not args.quiet)
    except ConnectionError as exc:
        return fail(str(exc))
    except (OSError, ValueError) as exc:
        return fail(f"failed: {exc}", 1)
    if not args.quiet:
        counts = result.table["status"].value_counts().to_dict()
        text = ", ".join(f"{int(counts.get(k, 0))} {k}" for k in STATUSES)
        print(f"fjctl study: {len(result.table)} runs ({text}) in "
              f"{time.perf_counter() - start:.0f} s; wrote {out}/runs.parquet, "
              f"{out}/summary.json and {out}/figures/", file=sys.stderr)
        for controller, row in result.nominal.items():
            if row.get("status") != "ok":
                print(f"fjctl study: the nominal run of {controller} is "
                      f"{row.get('status')} ({row.get('reason')}); its runs are judged "
                      "relative to it", file=sys.stderr)
    return 0


def add_command(sub: Any) -> None:
    """Register ``study`` on the ``fjctl`` sub-command parser.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The parser's sub-commands.
    """
    from .spec import SPECS

    parser = sub.add_parser(
        "study",
        help="run a Monte Carlo or grid study of the controllers on Dask",
        description="Run the study a TOML spec describes (fjctl.studies.StudySpec) on a "
        "local Dask cluster (one worker per core) or on a running scheduler; write "
        "runs.parquet, summary.json and figures to --out.  Shipped specs: "
        f"{', '.join(SPECS)} (give the name instead of a file).",
        epilog="Exit status: 0 when the study finished (runs that lost tracking, diverged "
        "or failed are results, counted in the closing line); 1 when the output could not "
        "be written; 2 for a bad spec or arguments, or an unreachable scheduler.")
    parser.add_argument("spec", help="spec file (TOML), or the name of a shipped spec")
    parser.add_argument("--out", default=None, help="output directory (default study_<name>)")
    parser.add_argument("--scheduler", default=None,
                        help="address of a running Dask scheduler, e.g. tcp://host:8786")
    parser.add_argument("--workers", type=int, default=None,
                        help="worker processes of the local cluster (default: one per core)")
    parser.add_argument("--samples", type=int, default=None,
                        help="samples per cell and controller, overriding the spec's")
    parser.add_argument("--no-resume", action="store_true",
                        help="run every chunk again, even those a previous run finished")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.set_defaults(func=_cmd_study)
