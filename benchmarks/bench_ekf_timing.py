"""Table 1's computation period: one EKF evaluation, new state (47) vs conventional.

The paper reports 6.8 ms (conventional state) against 5.0 ms (new state), a
ratio of 0.74 ("about 26 %" cheaper).  This benchmark runs the EKF
comparison of Section 7.2 (a) (0.6 s trip, 20 %-heavier plant, seeded
noise), takes the filters' final states and times one evaluation of each
filter with :func:`fjctl.experiments.timing.time_ekf_evaluations`
(interleaved repeats, thread CPU time, medians): interpreted, one call of
the block's numpy update kernel from Python; compiled, the filter compiled
to C alone (:func:`fjctl.ccore.diagram.compile_diagram`, checked against
the interpreted evaluation at the timed state) and its evaluations looped
inside C, so no Python call overhead is in the figure.  The ratio
new / conventional is what compares with the paper; absolute times depend
on the machine.

It is a measurement of speed, so it lives here and not in the unit tests:
on a loaded machine a ratio can move by the run-to-run noise.  With
``--check`` the run fails (exit 1) when the new state is not cheaper
interpreted by at least the stated margin (ratio below ``--max-ratio``,
default 0.9), the relation the unit tests used to assert.

Run:  python benchmarks/bench_ekf_timing.py [--repeats 31] [--check] [--max-ratio 0.9]

Writes benchmarks/results/ekf_timing.json.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from pathlib import Path

from fjctl.experiments import RunCache, Section7Config
from fjctl.experiments.report import cpu_usage
from fjctl.experiments.scenarios import ekf_timing
from fjctl.models import paper_two_link

#: The paper's ratio of computation periods, Table 1.
PAPER_RATIO = 5.0 / 6.8


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=31,
                        help="timing repeats per kernel (medians reported; default 31)")
    parser.add_argument("--check", action="store_true",
                        help="exit 1 unless the interpreted ratio is below --max-ratio")
    parser.add_argument("--max-ratio", type=float, default=0.9,
                        help="margin of --check (default 0.9; paper 0.74)")
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error(f"argument --repeats: expected an integer >= 1, got {args.repeats}")

    cfg = Section7Config(timing_repeats=args.repeats)
    before = cpu_usage()
    timing = ekf_timing(RunCache(), cfg, paper_two_link(), progress=print)
    used = {k: v - before[k] for k, v in cpu_usage().items() if k in before}
    print(f"\nmedian CPU time of one EKF evaluation (us), {args.repeats} repeats:")
    print(f"{'mode':12s} {'conventional':>13s} {'new (47)':>10s} {'new exact':>10s} "
          f"{'ratio':>7s}")
    for mode in ("interpreted", "compiled"):
        t = timing[mode]
        print(f"{mode:12s} {t['conventional']['median_us']:13.2f} "
              f"{t['new_paper']['median_us']:10.2f} {t['new_exact']['median_us']:10.2f} "
              f"{t['ratio_new_paper_to_conventional']:7.3f}")
    print(f"compiled: the filters in C, looped inside C; paper ratio: {PAPER_RATIO:.3f}")

    results = {
        "timing": timing,
        "paper_ratio": PAPER_RATIO,
        "repeats": args.repeats,
        "cpu_usage_s": used,
        "python": platform.python_version(),
        "machine": platform.machine(),
    }
    out = Path(__file__).parent / "results" / "ekf_timing.json"
    out.parent.mkdir(exist_ok=True)
    out.write_text(json.dumps(results, indent=2, default=float))
    print(f"wrote {out}")

    ratio = timing["interpreted"]["ratio_new_paper_to_conventional"]
    if args.check and not ratio < args.max_ratio:
        print(f"check failed: interpreted ratio {ratio:.3f} is not below {args.max_ratio}",
              file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
