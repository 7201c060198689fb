"""``fjctl reproduce``: the command-line entry of the Section 7 reproduction."""

from __future__ import annotations

import argparse
import os
from typing import Any

from .plan import SECTIONS

__all__ = ["add_commands"]


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import reproduce

    sections = args.only or list(SECTIONS)
    parts = ["fjctl reproduce", f"--out {args.out}"]
    parts += [f"--only {s}" for s in args.only or []]
    parts += ["--quick"] if args.quick else []
    parts += ["--no-variants"] if args.no_variants else []
    parts += [f"--jobs {args.jobs}"]
    parts += [f"--numba-opt {args.numba_opt}"] if args.numba_opt is not None else []
    reproduce(
        args.out,
        sections=sections,
        quick=args.quick,
        variants=not args.no_variants,
        jobs=args.jobs,
        formats=[f.strip() for f in args.formats.split(",") if f.strip()],
        command=" ".join(parts),
        numba_opt=args.numba_opt,
    )
    return 0


def _default_numba_opt() -> int | None:
    # Level 1 compiled the fused EKF loop in 27 s against 36 s at numba's
    # default 3, and it ran as fast (26.6-28.0 against 26.4-27.9 us per
    # evaluation).  A NUMBA_OPT set by the user wins.
    return None if "NUMBA_OPT" in os.environ else 1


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
    )
    rep.add_argument("--out", default="section7", help="output directory (default: section7)")
    rep.add_argument("--only", action="append", choices=SECTIONS,
                     help="run only this section (repeatable; default: all)")
    rep.add_argument("--quick", action="store_true",
                     help="shortened runs (3 s, disturbance at 1.5-2.0 s), for tests")
    rep.add_argument("--jobs", type=int, default=_default_jobs(),
                     help="worker processes for the simulations (default: %(default)s)")
    rep.add_argument("--no-variants", action="store_true",
                     help="skip the runs with the per-sample reading of the EKF covariances "
                     "(Q/Ts, R Ts), which explain the EKF verdicts but take a third of the time")
    rep.add_argument("--numba-opt", type=int, choices=(0, 1, 2, 3), default=_default_numba_opt(),
                     help="numba optimisation level of the simulations (default: 1, or "
                     "NUMBA_OPT when set; 1 compiles about a quarter faster than numba's 3 "
                     "and the compiled loops ran as fast)")
    rep.add_argument("--formats", default="png,pdf",
                     help="comma-separated figure formats (default: png,pdf)")
    rep.set_defaults(func=_cmd_reproduce)
