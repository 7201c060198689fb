"""One call that reproduces Section 7: runs, figures, tables, results, report.

Progress goes to standard error through tqdm
(:class:`~fjctl.experiments.progress.ProgressReport`): a line per section
and per run, a bar over the planned runs when stderr is a terminal, and at
the end the verdict of each claim.  What is written to the output
directory does not depend on it.

With the sampled reading on (the default, ``Section7Config.sampled``)
every section is also run in sampled data at ``Ts``: its figures go to the
``sampled/`` subdirectory of the output (same file names), its tables after
the continuous ones in ``tables.md``, its verdicts beside the continuous
ones in ``report.md`` and ``results.json``.
"""

from __future__ import annotations

import dataclasses
import datetime
import operator
import os
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .config import Section7Config
from .figures import check_formats, write_figures
from .plan import SECTIONS, Task, execute, plan
from .progress import Progress, ProgressReport
from .report import cpu_usage, machine, write_outputs
from .runner import RunCache
from .scenarios import scenario_7_1, scenario_7_2, scenario_7_3

__all__ = ["SAMPLED_DIR", "check_jobs", "check_output_dir", "reproduce"]

#: The argument of :func:`write_figures` that takes each section's results.
_FIGURE_ARG = {"7.1": "s71", "7.2": "s72", "7.3": "s73"}

#: Subdirectory of the output directory with the sampled reading's figures.
SAMPLED_DIR = "sampled"


def check_jobs(jobs: object) -> int:
    """Validate a number of worker processes.

    Parameters
    ----------
    jobs : int
        Worker processes (1: everything in this process).

    Returns
    -------
    int

    Raises
    ------
    TypeError
        If ``jobs`` is not an integer (``True`` included).
    ValueError
        If it is below 1.
    """
    if isinstance(jobs, bool):
        raise TypeError(f"jobs must be an integer >= 1, got {jobs!r}")
    try:
        value = operator.index(jobs)  # type: ignore[arg-type]
    except TypeError:
        raise TypeError(f"jobs must be an integer >= 1, got {jobs!r}") from None
    if value < 1:
        raise ValueError(f"jobs must be an integer >= 1, got {value}")
    return value


def check_output_dir(out_dir: str | Path) -> Path:
    """Create the output directory if needed and check that files can be written in it.

    A file is created and removed there: permission bits alone do not say
    whether a write succeeds (a read-only file system, another user's
    directory, a path below a regular file).

    Parameters
    ----------
    out_dir : str or Path
        The output directory.

    Returns
    -------
    Path

    Raises
    ------
    ValueError
        If the directory cannot be created or written, with the reason.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(prefix=".fjctl-write-check-", dir=out)
        os.close(fd)
        os.remove(probe)
    except OSError as exc:
        raise ValueError(f"out_dir {str(out)!r} is not a writable directory: "
                         f"{exc.strerror or exc}") from None
    return out


def reproduce(
    out_dir: str | Path,
    *,
    sections: Iterable[str] = SECTIONS,
    quick: bool = False,
    variants: bool = True,
    jobs: int = 1,
    formats: Iterable[str] = ("png", "pdf"),
    command: str = "fjctl reproduce",
    progress: Progress | None = None,
    quiet: bool = False,
    bar: bool | None = None,
    sampled: bool = True,
) -> dict[str, Any]:
    """Run the scenarios of Section 7 and write figures, tables, results and report.

    Parameters
    ----------
    out_dir : str or Path
        Output directory (created if needed).
    sections : iterable of str
        Any of ``"7.1"``, ``"7.2"``, ``"7.3"`` (default all).
    quick : bool
        Shortened runs (:meth:`Section7Config.quick`), for tests.
    variants : bool
        Include the per-sample covariance runs (``Section7Config.variants``;
        the quick settings never do).
    jobs : int
        Worker processes for the simulations (1: all in this process).
    formats : iterable of str
        Figure formats.
    command : str
        Recorded in ``results.json`` and ``report.md``.
    progress : callable, optional
        Receives the progress lines instead of standard error.
    quiet : bool
        No progress lines and no bar.
    bar : bool, optional
        Draw a progress bar over the runs on standard error (True), or not
        (False); default only when standard error is a terminal.
    sampled : bool
        Also evaluate the sampled reading (``Section7Config.sampled``; on by
        default in the full and the quick reproduction): figures in
        ``<out_dir>/sampled/``, verdicts beside the continuous ones.

    Returns
    -------
    dict
        The content of ``results.json``.

    Raises
    ------
    TypeError, ValueError
        For bad arguments, before any simulation starts: ``sections`` not
        among :data:`~fjctl.experiments.plan.SECTIONS` (or empty), ``jobs``
        not an integer >= 1, ``formats`` empty or not writable by matplotlib,
        ``out_dir`` not a writable directory, ``quiet`` not a bool, ``bar``
        not a bool or None, ``progress`` not callable, ``sampled`` not a bool.
    fjctl.closedloop.SimulationError
        When a simulation fails (the remaining work is abandoned).
    """
    start = time.perf_counter()
    usage_at_start = cpu_usage()
    started = datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")
    # Everything is checked before the first simulation: a bad argument must
    # not surface only after minutes of work.
    requested = [sections] if isinstance(sections, str) else list(sections)
    unknown = [s for s in requested if s not in SECTIONS]
    if unknown or not requested:
        raise ValueError(f"sections must be a non-empty selection of {SECTIONS}, "
                         f"got {requested!r}")
    jobs = check_jobs(jobs)
    formats = check_formats(formats)
    wanted = [s for s in SECTIONS if s in set(requested)]
    if not isinstance(sampled, bool):
        raise TypeError(f"sampled must be a bool, got {sampled!r}")
    cfg = Section7Config.quick() if quick else Section7Config()
    if not variants:
        cfg = dataclasses.replace(cfg, variants=False)
    if not sampled:
        cfg = dataclasses.replace(cfg, sampled=False)
    tasks = plan(cfg, wanted)
    # The bar counts runs; closing it (also on a failure) removes it, so an
    # error message starts on a line of its own.
    with ProgressReport(sum(len(t.requests) for t in tasks), quiet=quiet, bar=bar,
                        sink=progress, desc="simulations") as report:
        out = check_output_dir(out_dir)
        host = machine()
        report(f"fjctl reproduce: sections {', '.join(wanted)}, "
               f"{'quick' if quick else 'full'} settings, {jobs} job(s), output {out}")
        from ..ccore.compiler import describe, find_compiler

        compiler = describe(find_compiler())
        report(f"C compiler: {compiler}")

        def say(line: str) -> None:
            # The scenario functions find every run cached; keep their headers.
            if not line.startswith("  "):
                report(line)

        scenario_of = {"7.1": scenario_7_1, "7.2": scenario_7_2, "7.3": scenario_7_3}
        readings = ["continuous"] + (["sampled"] if cfg.sampled else [])
        waiting = {(s, r): {t.name for t in tasks if s in t.sections and t.reading == r}
                   for s in wanted for r in readings}
        done: dict[tuple[str, str], Any] = {}
        figures: list[Path] = []
        subtitle = (f"sampled: Ts = {cfg.Ts:g} s, sat width {cfg.sat_width:g}"
                    if cfg.sampled else None)

        finished = [start]  # when the last task finished

        def analyse_ready(task: Task | None, cache: RunCache) -> None:
            # A section is analysed, and its figures drawn, as soon as its
            # runs are in: with worker processes that overlaps the slowest
            # tasks.
            if task is not None:
                finished[0] = time.perf_counter()
            for item, names in waiting.items():
                if task is not None:
                    names.discard(task.name)
                if not names and item not in done:
                    section, reading = item
                    is_sampled = reading == "sampled"
                    done[item] = scenario_of[section](config=cfg, cache=cache, progress=say,
                                                      sampled=is_sampled)
                    figures.extend(write_figures(
                        out / SAMPLED_DIR if is_sampled else out,
                        **{_FIGURE_ARG[section]: done[item]}, formats=formats,
                        subtitle=subtitle if is_sampled else None))

        cache = execute(tasks, cfg, jobs=jobs, progress=report, task_done=analyse_ready)
        sim_done = finished[0]
        report.close()  # the bar goes; the lines below stay
        report(f"simulations done in {sim_done - start:.1f} s")
        analyse_ready(None, cache)
        s71, s72, s73 = (done.get((s, "continuous")) for s in SECTIONS)
        sampled_scenarios = (tuple(done.get((s, "sampled")) for s in SECTIONS)
                             if cfg.sampled else None)
        figures.sort()
        report(f"wrote {len(figures)} figure files to {out}")
        runs = cache.runs()
        total = time.perf_counter() - start
        # the workers have exited: their CPU time is counted
        usage = {k: v - usage_at_start[k] for k, v in cpu_usage().items() if k in usage_at_start}
        meta = {
            "command": command,
            "quick": quick,
            "sampled_reading": cfg.sampled,
            "sections": wanted,
            "jobs": jobs,
            "started_utc": started,
            "total_wall_time_s": total,
            "simulations_wall_time_s": sim_done - start,
            "compile_wall_time_s": sum(r.compile_time for r in runs.values()),
            "simulation_wall_time_s": sum(r.wall_time for r in runs.values()),
            "simulated_time_s": sum(r.horizon for r in runs.values()),
            "rhs_calls": sum(r.rhs_calls for r in runs.values()),
            "wall_time_note": "compile and simulation sums add over runs (and over worker "
            "processes when jobs > 1); total_wall_time_s is the elapsed time",
            "cpu_time_s": usage["cpu_s"],
            **({"steal_time_s": usage["steal_s"]} if "steal_s" in usage else {}),
            "cpu_time_note": "user + system time of this process and its worker processes; "
            "steal_time_s: CPU time the hypervisor gave other guests meanwhile, summed over "
            "this machine's CPUs (Linux /proc/stat), which lengthens the elapsed time only",
            "c_compiler": compiler,
            "machine": {**host, "load_average_at_end": machine().get("load_average_1_5_15min")},
        }
        results = write_outputs(out, cfg, s71, s72, s73, runs, meta, figures,
                                sampled=sampled_scenarios)
        for claim in results["claims"]:
            report(f"  {claim['id']:6s} {claim['verdict']:18s} {claim['why']}")
            if claim["sampled"] is not None:
                report(f"  {'':6s} sampled: {claim['sampled']['verdict']:18s} "
                       f"{claim['sampled']['why']}")
        stolen = (f", {usage['steal_s']:.0f} s stolen by the hypervisor"
                  if "steal_s" in usage else "")
        report(f"fjctl reproduce: done in {time.perf_counter() - start:.1f} s "
               f"(CPU time {usage['cpu_s']:.0f} s{stolen}); see {out / 'report.md'}")
        return results
