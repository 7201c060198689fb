"""``results.json``, ``tables.md`` and ``report.md`` of a Section 7 reproduction.

:func:`write_outputs` takes the scenario results (any may be missing when
``--only`` was used) and writes:

* ``results.json`` -- every number with its definition, unit and window,
  the settings of every scenario and run (seed, solver, horizon,
  ``rhs_calls``, compile and simulation wall times), and the versions of
  fjctl, python-control, numpy, scipy and matplotlib (and the C compiler);
* ``tables.md`` -- Tables 1 and 2 as the paper prints them beside ours;
* ``report.md`` -- each claim of Section 7 with our numbers and a verdict.

With the sampled reading (``Section7Config.sampled``) every claim has two
verdicts, side by side: the continuous-time loop's and the sampled loop's.
``results.json`` keeps the continuous reading where it always was (each
claim record gains a ``"sampled"`` entry with the same fields) and adds the
top-level ``"sampled"`` (setting, scenarios, tables); ``tables.md`` shows
the sampled tables after the continuous ones.
"""

from __future__ import annotations

import json
import math
import platform
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .claims import Claim, evaluate_readings
from .config import Section7Config
from .runner import RunResult
from .scenarios import Scenario71, Scenario72, Scenario73
from .tables import table1_markdown, table2_markdown

__all__ = ["DEFINITIONS", "TOP_LEVEL_KEYS", "build_results", "write_outputs"]

#: Top-level keys of ``results.json`` (always present; null when not run).
TOP_LEVEL_KEYS = (
    "meta",
    "settings",
    "definitions",
    "choices",
    "runs",
    "scenarios",
    "tables",
    "claims",
    "sampled",
    "files",
)

#: What each reported quantity is, and its unit.
DEFINITIONS: dict[str, dict[str, str]] = {
    "e": {"definition": "tracking error q_d - q of the true link positions, (18)", "unit": "rad"},
    "rms": {"definition": "sqrt of the time average of e_i^2 over the window, trapezoidal "
            "(fjctl.metrics.rms); 'norm' is the same for ||e||_2 (fjctl.metrics.rms_norm)",
            "unit": "rad"},
    "estimation error": {"definition": "q - q_hat, true minus estimated link position",
                         "unit": "rad"},
    "total_variation_rate": {"definition": "sum |u(t_k+1) - u(t_k)| / window length on the "
                             "output grid (fjctl.metrics.total_variation_rate); in the sampled "
                             "reading the grid is every sample and u is held between samples, "
                             "so the sum is the total variation of the applied torque",
                             "unit": "N m / s"},
    "hf_power_share": {"definition": "share of the fluctuating power of u above the cutoff, "
                       "Hann window, mean removed (fjctl.metrics.high_frequency_power_share)",
                       "unit": "1"},
    "adjusting_time": {"definition": "time from 0 after which |e_i| stays within the band up to "
                       "the disturbance onset (fjctl.metrics.adjusting_time)", "unit": "s"},
    "recovery_time": {"definition": "time from the disturbance onset after which |e_i| stays "
                      "within the band up to the removal (fjctl.metrics.recovery_time); "
                      "'after_removal': the same from the removal to the end", "unit": "s"},
    "steady_state_error": {"definition": "mean |e_i| over the final window "
                           "(fjctl.metrics.steady_state_error)", "unit": "rad"},
    "maximum_deviation": {"definition": "peak |e_i| from the disturbance onset to "
                          "deviation_after seconds after its removal", "unit": "rad"},
    "disturbance_peak": {"definition": "the maximum deviation window's peak |e_i| (7.1, 7.2)",
                         "unit": "rad"},
    "computation period": {"definition": "one call of an EKF block's update kernel, median of "
                           "interleaved repeats, in CPU time of the calling thread "
                           "(fjctl.experiments.timing); in the sampled reading the discrete "
                           "EKF's update kernel, one filter cycle (update with the sample and "
                           "prediction over Ts)", "unit": "us"},
    "inf": {"definition": "written as the string 'inf': the error did not settle into the band "
            "within the window", "unit": "-"},
}

#: The choices the paper leaves open (DESIGN.md, "What the paper leaves open").
CHOICES: dict[str, str] = {
    "1 deta": "filtered derivative of h_s (tau = 1 ms), started on the slow manifold "
              "(fjctl.smc deta='filtered'); also for SMC+DO",
    "2 disturbances": "d1 = 15 N m on the link side of (1), d2 = 5 N m on the motor side of (2), "
                      "both joints, rectangular, 5.5 s <= t < 6.5 s",
    "3 uncertainty": "plant M, C, G multiplied by 1.2 (physically consistent heavier arm); "
                     "controllers and EKFs use the nominal model",
    "4 saturation": "sat = atan with saturation factor 1 (fast and slow)",
    "5 initial states": "arm at rest at q = theta = 0 (G(0) = 0); RBF weights 0; EKF estimates "
                        "equal to the true initial state, P(0) = I; horizon 10 s (EKF trip 0.6 s)",
    "6 Table 2 criteria": "see settings.criteria: band 2 % of the amplitude of (74); windows per "
                          "criterion",
    "7 baselines": "SMC+DO [38]: the paper's SMC with a generalised-momentum disturbance observer "
                   "(bandwidth 50 rad/s, filtered deta; fjctl.baselines.smc_do_controller); "
                   "SPC+FFC [37]: "
                   "fjctl.baselines.spc_ffc_controller (rigid-model feedforward along q_d + PD at "
                   "a 20 rad/s double pole + elastic damping at 0.7), both full-state feedback",
    "8 Jacobian (47)": "the SMC+RBF+EKF loop uses the new-state EKF with (47) as printed; Table 1 "
                       "also shows the exact Jacobian of (46)",
    "EKF comparison loop": "SMC+RBF with full-state feedback drives the 20 %-heavier plant along "
                           "(75); all EKFs observe the same measurements (motor positions + "
                           "seeded uniform noise 0.001 rad, exact motor velocities) and the same u",
    "Q, R": "Q = R = P(0) = I in each filter's own coordinates, as printed (continuous-time "
            "filter); note that for a filter discretised at a sampling period Ts the same "
            "printed values correspond to Q/Ts and R Ts in continuous time",
    "9 sampled reading": "every run built again with every block discrete at Ts "
                         "(settings.sampled_reading): ZOH plant with the disturbance inside "
                         "each period, control laws and reference at the samples, sat factor "
                         "1 / sat_width for SMC, SMC+RBF and SMC+DO, discrete EKFs with "
                         "Q = R = P(0) = I per sample (the filter runs once per sampling "
                         "period), noise drawn once per sample; measures from every sample",
}


#: What explains the verdicts that are not "reproduced" (true of the setting,
#: whatever the numbers of a particular run).
NOTES: tuple[str, ...] = (
    "Chattering (7.1-b, 7.1-c, 7.1-f, 7.2-e, 7.3-c), continuous reading: the loop is "
    "simulated in continuous time and sat = atan is smooth; for the small sliding variables "
    "of tracking, eps_s atan(s_s) is a linear feedback term, not a switching one, so u has no "
    "chattering whose growth could be measured. The paper speaks of sampling periods; "
    "chattering of this kind needs a sampled-data loop (zero-order hold of u): the sampled "
    "reading simulates it, at the period and sat width of settings.sampled_reading.",
    "Q = R = I (7.2-d, 7.3-a/b/d): in the continuous-time EKF (42)-(44) R = I means a "
    "measurement noise of 1 rad^2 per unit bandwidth; the filter then corrects its model "
    "slowly and drifts when the unmodelled disturbances act on the plant (the new-state "
    "filter, like the conventional one, does not know d1, d2). A filter run once per "
    "sampling period Ts with Q = R = I per sample is the continuous-time filter with "
    "Q / Ts and R Ts; with Ts = 1 ms (the run marked 'Q, R per 1 ms sample') the closed "
    "loop with the EKF behaves like the full-state one. The paper does not state which it "
    "used or its sampling period.",
    "Table 2 values (7.3-e): the paper's RMS rows (0.05-0.2 rad) cannot come from the same "
    "errors as its maximum deviations (1e-4 rad), and its RMS of the norm for SMC+DO is "
    "below that of e2; bands and windows of [39] are not given. Only orderings are "
    "comparable, and our baselines (SMC+DO, SPC+FFC) are reconstructions.",
    "Computation period (7.2-c): the paper's 6.8 ms / 5.0 ms are from a 2010 laptop and an "
    "unknown implementation; ours are microseconds per kernel call, interpreted and "
    "compiled, on a shared machine; only the ratio is compared.",
)


def _versions() -> dict[str, str]:
    import control
    import matplotlib
    import scipy

    from .. import __version__ as fjctl_version

    return {
        "fjctl": str(fjctl_version),
        "python-control": control.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "matplotlib": matplotlib.__version__,
        "python": sys.version.split()[0],
    }


def _clean(value: Any) -> Any:
    """JSON-safe copy: arrays to lists, inf/nan to strings, tuples to lists."""
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, (np.floating, float)):
        v = float(value)
        return v if math.isfinite(v) else ("inf" if v > 0 else "-inf" if v < 0 else "nan")
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.bool_,)):
        return bool(value)
    return value


def build_results(
    config: Section7Config,
    s71: Scenario71 | None,
    s72: Scenario72 | None,
    s73: Scenario73 | None,
    runs: Mapping[str, RunResult],
    claims: Sequence[Claim],
    meta: Mapping[str, Any],
    files: Sequence[str],
    sampled: Sequence[Any] | None = None,
    sampled_claims: Sequence[Claim] | None = None,
) -> dict[str, Any]:
    """The content of ``results.json``.

    Parameters
    ----------
    config : Section7Config
        The settings.
    s71, s72, s73 : scenario results or None
        Results of the scenarios that were run.
    runs : mapping
        Every simulated run by key.
    claims : sequence of Claim
        Evaluated claims.
    meta : mapping
        Command, wall times, machine.
    files : sequence of str
        Files written (relative to the output directory).
    sampled : (s71, s72, s73), optional
        The sampled reading's scenarios (None: the reading is off).
    sampled_claims : sequence of Claim, optional
        Their claims, in the order of ``claims``.

    Returns
    -------
    dict
        With the keys :data:`TOP_LEVEL_KEYS`; each claim record has a
        ``"sampled"`` entry (its sampled reading's record, or None).
    """
    tables = _tables(s72, s73)
    results = {
        "meta": {**meta, "versions": _versions()},
        "settings": config.record(),
        "definitions": DEFINITIONS,
        "choices": CHOICES,
        "runs": {key: run.record() for key, run in runs.items()},
        "scenarios": {
            "7.1": s71.record() if s71 is not None else None,
            "7.2": s72.record() if s72 is not None else None,
            "7.3": s73.record() if s73 is not None else None,
        },
        "tables": tables,
        "claims": [
            {**c.record(), "sampled": None if sampled_claims is None
             else sampled_claims[i].record()}
            for i, c in enumerate(claims)
        ],
        "sampled": None if sampled is None else {
            "setting": config.sampled_record(),
            "scenarios": {sec: (scen.record() if scen is not None else None)
                          for sec, scen in zip(("7.1", "7.2", "7.3"), sampled, strict=True)},
            "tables": _tables(sampled[1], sampled[2]),
        },
        "files": list(files),
    }
    return _clean(results)


def _tables(s72: Scenario72 | None, s73: Scenario73 | None) -> dict[str, Any]:
    tables: dict[str, Any] = {"table1": None, "table2": None}
    if s72 is not None:
        from .paper import PAPER_TABLE1

        tables["table1"] = {"paper": PAPER_TABLE1, "ours": s72.table1,
                            "computation_period": s72.timing}
    if s73 is not None:
        from .paper import PAPER_TABLE2

        tables["table2"] = {"paper": PAPER_TABLE2, "ours": s73.table2}
    return tables


def _fmt_numbers(numbers: Mapping[str, Any]) -> str:
    text = json.dumps(_clean(numbers), separators=(", ", ": "))
    return text if len(text) < 900 else text[:900] + " ..."


def report_markdown(
    claims: Sequence[Claim], meta: Mapping[str, Any], config: Section7Config,
    sampled_claims: Sequence[Claim] | None = None,
) -> str:
    """``report.md``: the claims of Section 7 with our numbers and verdicts.

    Parameters
    ----------
    claims : sequence of Claim
        Evaluated claims (the continuous reading).
    meta : mapping
        Wall times and command.
    config : Section7Config
        The settings.
    sampled_claims : sequence of Claim, optional
        The same claims in the sampled reading, shown beside each.

    Returns
    -------
    str
        Markdown.
    """
    if sampled_claims is not None:
        return _report_both(claims, sampled_claims, meta, config)
    counts: dict[str, int] = {}
    for c in claims:
        counts[c.verdict] = counts.get(c.verdict, 0) + 1
    lines = [
        "# Section 7 of the paper, reproduced with fjctl",
        "",
        f"Command: `{meta.get('command', '')}`"
        + (" (quick: shortened runs, not the paper's setting)" if config.quick_mode else ""),
        "",
        f"Wall time: {meta.get('total_wall_time_s', float('nan')):.1f} s in total "
        f"(C compilation {meta.get('compile_wall_time_s', float('nan')):.1f} s, "
        f"integration {meta.get('simulation_wall_time_s', float('nan')):.1f} s) on "
        f"{meta.get('machine', {}).get('cpu_count', '?')} CPUs" + _cpu_note(meta) + ".",
        "",
        "Verdicts: " + ", ".join(f"{v}: {n}" for v, n in counts.items()),
        "",
        "Every number below is in `results.json`; the tables are in `tables.md`.  The rule "
        "behind each verdict is stated with the claim; no model, gain or setting was tuned "
        "to match the paper's numbers.",
        "",
        "| claim | section | verdict | why |",
        "|---|---|---|---|",
    ]
    for c in claims:
        lines.append(f"| {c.id} | {c.section} | **{c.verdict}** | {c.why} |")
    lines.append("")
    for c in claims:
        lines += [
            f"## {c.id} ({c.section}): {c.verdict}",
            "",
            f"> {c.statement}",
            "",
            f"Test: {c.test}",
            "",
            f"Measured: {c.why}.",
            "",
            f"Numbers: `{_fmt_numbers(c.numbers)}`",
            "",
        ]
    lines += ["## Notes on the verdicts", ""]
    lines += [f"* {note}" for note in NOTES]
    lines += ["", "## Choices the paper leaves open", ""]
    lines += [f"* {k}: {v}" for k, v in CHOICES.items()]
    lines.append("")
    return "\n".join(lines)


def _header_lines(meta: Mapping[str, Any], config: Section7Config) -> list[str]:
    return [
        "# Section 7 of the paper, reproduced with fjctl",
        "",
        f"Command: `{meta.get('command', '')}`"
        + (" (quick: shortened runs, not the paper's setting)" if config.quick_mode else ""),
        "",
        f"Wall time: {meta.get('total_wall_time_s', float('nan')):.1f} s in total "
        f"(C compilation {meta.get('compile_wall_time_s', float('nan')):.1f} s, "
        f"integration {meta.get('simulation_wall_time_s', float('nan')):.1f} s) on "
        f"{meta.get('machine', {}).get('cpu_count', '?')} CPUs" + _cpu_note(meta) + ".",
        "",
    ]


def _counts(claims: Sequence[Claim]) -> str:
    counts: dict[str, int] = {}
    for c in claims:
        counts[c.verdict] = counts.get(c.verdict, 0) + 1
    return ", ".join(f"{v}: {n}" for v, n in counts.items())


def _report_both(
    claims: Sequence[Claim], sampled: Sequence[Claim], meta: Mapping[str, Any],
    config: Section7Config,
) -> str:
    """``report.md`` with the two readings of every claim side by side."""
    setting = (f"Ts = {config.Ts:g} s, sat width {config.sat_width:g} (saturation factor "
               f"{config.saturation_factor:g})")
    lines = _header_lines(meta, config) + [
        "Every claim is judged in two readings by the same rule: **continuous** (the loop "
        "in continuous time) and **sampled** (the same runs with every block discrete at "
        f"{setting}: ZOH plant, control laws and EKFs once per period, EKF Q = R = I per "
        "sample; `results.json` settings.sampled_reading).",
        "",
        "Verdicts, continuous: " + _counts(claims) + ".  Sampled: " + _counts(sampled) + ".",
        "",
        "Every number below is in `results.json`; the tables are in `tables.md`.  The rule "
        "behind each verdict is stated with the claim; no model, gain or setting was tuned "
        "to match the paper's numbers.",
        "",
        "| claim | section | continuous | sampled | why (continuous) | why (sampled) |",
        "|---|---|---|---|---|---|",
    ]
    for c, d in zip(claims, sampled, strict=True):
        lines.append(f"| {c.id} | {c.section} | **{c.verdict}** | **{d.verdict}** | {c.why} "
                     f"| {d.why} |")
    lines.append("")
    for c, d in zip(claims, sampled, strict=True):
        lines += [
            f"## {c.id} ({c.section}): {c.verdict} (continuous), {d.verdict} (sampled)",
            "",
            f"> {c.statement}",
            "",
            f"Test (continuous): {c.test}",
            "",
        ]
        if d.test != c.test:
            lines += [f"Test (sampled): {d.test}", ""]
        lines += [
            f"Measured, continuous: {c.why}.",
            "",
            f"Measured, sampled: {d.why}.",
            "",
            f"Numbers, continuous: `{_fmt_numbers(c.numbers)}`",
            "",
            f"Numbers, sampled: `{_fmt_numbers(d.numbers)}`",
            "",
        ]
    lines += ["## Notes on the verdicts", ""]
    lines += [f"* {note}" for note in NOTES]
    lines += ["", "## Choices the paper leaves open", ""]
    lines += [f"* {k}: {v}" for k, v in CHOICES.items()]
    lines.append("")
    return "\n".join(lines)


def write_outputs(
    out_dir: Path,
    config: Section7Config,
    s71: Scenario71 | None,
    s72: Scenario72 | None,
    s73: Scenario73 | None,
    runs: Mapping[str, RunResult],
    meta: dict[str, Any],
    figure_files: Sequence[Path],
    sampled: Sequence[Any] | None = None,
) -> dict[str, Any]:
    """Write ``tables.md``, ``report.md`` and ``results.json``; return the results.

    Parameters
    ----------
    out_dir : Path
        Output directory.
    config : Section7Config
        The settings.
    s71, s72, s73 : scenario results or None
        Results of the scenarios that were run.
    runs : mapping
        Every simulated run.
    meta : dict
        Command, wall times, machine (completed here with the file list).
    figure_files : sequence of Path
        Figures already written (paths under ``out_dir``).
    sampled : (s71, s72, s73), optional
        The sampled reading's scenarios; None when it is off.

    Returns
    -------
    dict
        The content of ``results.json``.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    paired = evaluate_readings((s71, s72, s73), sampled)
    claims = [p["continuous"] for p in paired]
    sampled_claims = None if sampled is None else [p["sampled"] for p in paired]
    parts = ["# Tables 1 and 2: the paper beside fjctl", ""]
    parts.append(table1_markdown(s72) if s72 is not None else "Table 1: Section 7.2 not run.\n")
    parts.append(table2_markdown(s73) if s73 is not None else "Table 2: Section 7.3 not run.\n")
    if sampled is not None:
        parts += ["", f"# The sampled reading (Ts = {config.Ts:g} s, sat width "
                  f"{config.sat_width:g})", ""]
        parts.append(table1_markdown(sampled[1]) if sampled[1] is not None
                     else "Table 1: Section 7.2 not run.\n")
        parts.append(table2_markdown(sampled[2]) if sampled[2] is not None
                     else "Table 2: Section 7.3 not run.\n")
    (out_dir / "tables.md").write_text("\n".join(parts))
    (out_dir / "report.md").write_text(report_markdown(claims, meta, config, sampled_claims))
    files = [_relative(p, out_dir) for p in figure_files] + ["tables.md", "report.md",
                                                             "results.json"]
    results = build_results(config, s71, s72, s73, runs, claims, meta, files, sampled,
                            sampled_claims)
    (out_dir / "results.json").write_text(json.dumps(results, indent=1, allow_nan=False))
    return results


def _relative(path: Path, out_dir: Path) -> str:
    """A figure's path relative to the output directory (``sampled/fig04_...png``)."""
    try:
        return Path(path).relative_to(out_dir).as_posix()
    except ValueError:
        return Path(path).name


def _cpu_note(meta: Mapping[str, Any]) -> str:
    """``"; CPU time ... s (... s stolen ...)"`` for the report's timing line."""
    if "cpu_time_s" not in meta:
        return ""
    note = f"; CPU time {meta['cpu_time_s']:.1f} s"
    if "steal_time_s" in meta:
        note += (f", and the hypervisor ran other guests for {meta['steal_time_s']:.1f} s "
                 "of CPU time meanwhile (steal)")
    return note


def cpu_usage() -> dict[str, float]:
    """CPU seconds so far, of this process and its finished child processes, and the steal.

    Returns
    -------
    dict
        ``cpu_s``: user plus system time of this process and of the child
        processes it has waited for (finished worker processes).
        ``steal_s`` (Linux only): time the hypervisor gave other guests while
        this machine's virtual CPUs had work, summed over CPUs, from
        ``/proc/stat``.  On a shared virtual machine steal is why one run
        takes longer than the same run at another time; the CPU time is the
        work itself.
    """
    import os
    import resource

    usage = {"cpu_s": 0.0}
    for who in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN):
        r = resource.getrusage(who)
        usage["cpu_s"] += r.ru_utime + r.ru_stime
    try:
        with open("/proc/stat", encoding="ascii") as stat:
            fields = stat.readline().split()
    except OSError:
        return usage
    if len(fields) > 8 and fields[0] == "cpu":
        usage["steal_s"] = int(fields[8]) / os.sysconf("SC_CLK_TCK")
    return usage


def machine() -> dict[str, Any]:
    """Platform, CPU count and load (for ``results.json``)."""
    import os

    info: dict[str, Any] = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }
    if hasattr(os, "getloadavg"):
        info["load_average_1_5_15min"] = list(os.getloadavg())
    return info
