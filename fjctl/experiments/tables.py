"""Tables 1 and 2 as the paper prints them, beside ours (Markdown).

Our numbers are converted to the paper's units (Table 1: 1e-2 rad and
microseconds instead of milliseconds, since the hardware differs; Table 2:
s, 1e-4 rad, rad).  ``inf`` marks a link whose error did not settle into
the band within the window.
"""

from __future__ import annotations

from typing import Any

from .paper import PAPER_TABLE1, PAPER_TABLE2, TABLE2_CONTROLLERS
from .scenarios import Scenario72, Scenario73

__all__ = ["table1_markdown", "table2_markdown"]


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "-"
    v = float(value)
    if v == float("inf"):
        return "inf"
    if v != 0 and (abs(v) >= 1e4 or abs(v) < 10 ** (-digits)):
        return f"{v:.{digits - 1}e}"
    return f"{v:.{digits}f}"


def table1_markdown(s72: Scenario72) -> str:
    """Table 1 (comparison of the two EKFs): paper beside ours.

    Parameters
    ----------
    s72 : Scenario72
        Results of Section 7.2.

    Returns
    -------
    str
        Markdown.
    """
    t1 = s72.table1
    window = t1["window_s"]
    cols = [("ekf_conv", "conventional"), ("ekf_new", "new (47)"), ("ekf_new_exact", "new exact")]
    lines = [
        "### Table 1. Comparison of two EKFs",
        "",
        f"RMS of the estimation error q - q_hat over [{window[0]:g}, {window[1]:g}] s "
        "(the trip T = 0.6 s), in 1e-2 rad. Ours: trajectory (75), SMC+RBF full-state "
        "feedback driving the 20 %-heavier plant, the EKFs observing the same noisy "
        "measurements, Q = R = P(0) = I, initial estimates equal to the true initial state. "
        "Nominal plant: the same with the filters' model exact.",
        "",
        "| | | paper conv. | paper new | ours conv. | ours new (47) | ours new exact "
        "| nominal plant: conv. | new (47) | new exact |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    rows = [("e1", 0), ("e2", 1), ("e", None)]
    for label, idx in rows:
        cells = ["RMS value (1e-2 rad)" if label == "e1" else "", label]
        cells += [_fmt(PAPER_TABLE1["conventional"][label]), _fmt(PAPER_TABLE1["new"][label])]
        for plant in ("uncertain_plant", "nominal_plant"):
            for key, _name in cols:
                entry = t1[plant][key]
                v = entry["norm"] if idx is None else entry["per_link"][idx]
                cells.append(_fmt(100.0 * v, 4 if plant == "nominal_plant" else 3))
        lines.append("| " + " | ".join(cells) + " |")
    timing = s72.timing
    comp, interp = timing["compiled"], timing["interpreted"]
    lines += [
        "",
        "Computation period (one EKF evaluation: one call of the block's update kernel, "
        f"median of {timing['repeats']} interleaved repeats, in CPU time of the calling thread; "
        "paper: ms on an Intel i3 M 380 laptop, ours: microseconds on this machine).",
        "",
        "| | conventional | new (47) | new exact | ratio new (47) / conv. |",
        "|---|---|---|---|---|",
        f"| paper (ms) | 6.8 | 5.0 | - | {5.0 / 6.8:.2f} |",
    ]
    for name, mode in (("ours, interpreted (us)", interp),
                       ("ours, compiled to C, timed inside C (us)", comp)):
        lines.append(
            f"| {name} | {mode['conventional']['median_us']:.2f} | "
            f"{mode['new_paper']['median_us']:.2f} | {mode['new_exact']['median_us']:.2f} | "
            f"{mode['ratio_new_paper_to_conventional']:.2f} |"
        )
    per_sample = t1.get("uncertain_plant_per_sample_covariances")
    if per_sample is not None:
        names = dict(cols)
        lines += ["", "Per-sample reading of Q = R = I (Q / Ts, R Ts with Ts = 1 ms), "
                  "uncertain plant, RMS in 1e-2 rad: " + "; ".join(
                      f"{names[key]}: e1 {_fmt(100 * v['per_link'][0])}, "
                      f"e2 {_fmt(100 * v['per_link'][1])}, e {_fmt(100 * v['norm'])}"
                      for key, v in per_sample.items())]
    return "\n".join(lines) + "\n"


_T2_ROWS = (
    ("Adjusting time (s)", "adjusting_time_s", "adjusting_time_s", 1.0),
    ("Recovery time (s)", "recovery_time_s", "recovery_time_s", 1.0),
    ("Steady-state error (1e-4 rad)", "steady_state_error_1e-4rad", "steady_state_error_rad", 1e4),
    ("Maximum deviation (1e-4 rad)", "maximum_deviation_1e-4rad", "maximum_deviation_rad", 1e4),
)


def table2_markdown(s73: Scenario73) -> str:
    """Table 2 (performance comparisons): paper beside ours.

    Parameters
    ----------
    s73 : Scenario73
        Results of Section 7.3.

    Returns
    -------
    str
        Markdown.
    """
    keys = list(TABLE2_CONTROLLERS)
    extra = [k for k in s73.table2 if k not in TABLE2_CONTROLLERS]
    win = s73.table2[keys[0]]["windows"]
    head = " | ".join(f"paper {TABLE2_CONTROLLERS[k]}" for k in keys)
    ours = " | ".join(f"ours {TABLE2_CONTROLLERS[k]}" for k in keys)
    ours += "".join(f" | ours {s73.runs[k].label}" for k in extra)
    lines = [
        "### Table 2. Performance comparisons",
        "",
        f"Band {win['band_rad']:.3g} rad; adjusting time on {win['adjusting_time']} s, recovery "
        f"time on {win['recovery_time']} s (from the disturbance onset), steady-state error = "
        f"mean |e| on {win['steady_state_error']} s, maximum deviation = peak |e| on "
        f"{win['maximum_deviation']} s, RMS on {win['rms']} s; e = q_d - q of the true links. "
        "SMC+DO and SPC+FFC with full-state feedback.",
        "",
        f"| | | {head} | {ours} |",
        "|---|---|" + "---|" * (2 * len(keys) + len(extra)),
    ]
    for title, pkey, okey, scale in _T2_ROWS:
        for link in (0, 1):
            cells = [title if link == 0 else "", f"Link {link + 1}"]
            cells += [_fmt(PAPER_TABLE2[k][pkey][link]) for k in keys]
            cells += [_fmt(scale * s73.table2[k][okey][link]) for k in keys + extra]
            lines.append("| " + " | ".join(cells) + " |")
    for i, label in enumerate(("e1", "e2", "e")):
        cells = ["RMS value (rad)" if i == 0 else "", label]
        cells += [_fmt(PAPER_TABLE2[k]["rms_rad"][i], 4) for k in keys]
        for k in keys + extra:
            t2 = s73.table2[k]
            cells.append(_fmt(t2["rms_norm_rad"] if i == 2 else t2["rms_rad"][i], 4))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
