"""``fjctl reproduce``: the command-line entry of the Section 7 reproduction.

Exit status of ``fjctl reproduce``:

* 0: every simulation ran and every output (figures, tables, results,
  report) was written.  Claims whose verdict is "not reproduced" are
  results of the reproduction, not failures: they do not change the status.
* 1: the reproduction failed: a simulation raised (solver failure,
  non-finite state, a worker process died) or an output could not be
  written.  The error is printed; nothing after the failure is run.
* 2: bad command-line arguments (argparse's convention), reported before
  any simulation starts.

Progress (a line per section and per run, a bar over the runs when standard
error is a terminal, the verdicts at the end) goes to standard error;
``--quiet`` silences it and ``--progress-bar`` draws the bar on any stream.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from typing import Any

from .plan import SECTIONS

__all__ = ["add_commands"]


def _jobs(text: str) -> int:
    # argparse reports a ValueError/TypeError from a type function as
    # "argument --jobs: invalid _jobs value"; ArgumentTypeError carries our text.
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {value}")
    return value


def _formats(text: str) -> tuple[str, ...]:
    from .figures import check_formats, supported_formats

    names = [f.strip() for f in text.split(",")]
    if not any(names) or not all(names):
        raise argparse.ArgumentTypeError(
            f"expected a comma-separated list of figure formats without empty entries "
            f"(supported: {', '.join(supported_formats())}), got {text!r}")
    try:
        return check_formats(names)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("formats: ")) from None


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from ..closedloop import SimulationError
    from .reproduce import check_output_dir, reproduce

    try:
        check_output_dir(args.out)
    except ValueError as exc:
        args.parser.error(f"argument --out: {str(exc).removeprefix('out_dir ')}")
    sections = args.only or list(SECTIONS)
    parts = ["fjctl reproduce", f"--out {args.out}"]
    parts += [f"--only {s}" for s in args.only or []]
    parts += ["--quick"] if args.quick else []
    parts += ["--no-variants"] if args.no_variants else []
    parts += ["--no-sampled"] if args.no_sampled else []
    parts += [f"--jobs {args.jobs}"]
    try:
        reproduce(
            args.out,
            sections=sections,
            quick=args.quick,
            variants=not args.no_variants,
            jobs=args.jobs,
            formats=args.formats,
            command=" ".join(parts),
            quiet=args.quiet,
            bar=True if args.progress_bar else None,
            sampled=not args.no_sampled,
        )
    except SimulationError as exc:
        print(f"fjctl reproduce: a simulation failed: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # a worker's crash, an output that cannot be written
        traceback.print_exc(file=sys.stderr)
        print(f"fjctl reproduce: failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    return 0


def _default_jobs() -> int:
    return max(1, min(2, os.cpu_count() or 1))


def add_commands(subparsers: Any) -> None:
    """Register ``reproduce`` on the ``fjctl`` sub-command parser.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        From ``parser.add_subparsers()`` (``fjctl.cli`` passes its own).
    """
    rep = subparsers.add_parser(
        "reproduce",
        help="reproduce Section 7 of the paper (Figures 4-15, Tables 1-2, claims)",
        description="Simulate the scenarios of Section 7, write Figures 4-15 (PNG and PDF), "
        "tables.md (Tables 1 and 2 beside the paper's), results.json (every number with its "
        "settings) and report.md (each claim of Section 7 with a verdict).",
        epilog="Exit status: 0 when every simulation ran and every output was written, "
        "whatever the verdicts (a claim that does not reproduce is a result, not a "
        "failure); 1 when a simulation or the writing of an output failed (the error is "
        "printed and the rest abandoned); 2 for bad arguments, reported before any "
        "simulation starts.",
    )
    rep.add_argument("--out", default="section7", help="output directory (default: section7)")
    rep.add_argument("--only", action="append", choices=SECTIONS,
                     help="run only this section (repeatable; default: all)")
    rep.add_argument("--quick", action="store_true",
                     help="shortened runs (3 s, disturbance at 1.5-2.0 s), for tests")
    rep.add_argument("--jobs", type=_jobs, default=_default_jobs(),
                     help="worker processes for the simulations (default: %(default)s)")
    rep.add_argument("--no-variants", action="store_true",
                     help="skip the runs with the per-sample reading of the EKF covariances "
                     "(Q/Ts, R Ts), which explain the EKF verdicts but take a third of the time")
    rep.add_argument("--no-sampled", action="store_true",
                     help="skip the sampled reading (every run again with every block discrete "
                     "at the sampling period Ts; figures in OUT/sampled/)")
    rep.add_argument("--formats", type=_formats, default=("png", "pdf"),
                     help="comma-separated figure formats, any that matplotlib writes "
                     "(default: png,pdf)")
    shown = rep.add_mutually_exclusive_group()
    shown.add_argument("-q", "--quiet", action="store_true",
                       help="no progress output (errors are still reported on stderr)")
    shown.add_argument("--progress-bar", action="store_true",
                       help="draw the progress bar even when stderr is not a terminal "
                       "(by default it is drawn on a terminal only; progress lines are "
                       "written either way)")
    rep.set_defaults(func=_cmd_reproduce, parser=rep)
