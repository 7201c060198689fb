"""Each claim of Section 7, our measured numbers, and a verdict.

A verdict is one of ``"reproduced"``, ``"partly reproduced"``, ``"not
reproduced"`` (or ``"not evaluated"`` when its scenario was not run).  The
rule behind each verdict is stated with the claim and uses the thresholds
below; nothing is tuned to match the paper.

The same claim functions evaluate both readings of the reproduction: given
the scenarios of the continuous-time loop or those of the sampled loop
(``scenario.reading``), they apply one rule to that reading's numbers.
:func:`evaluate_readings` puts the two verdicts of each claim side by side.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .paper import PAPER_TABLE1, PAPER_TABLE2, TABLE2_CONTROLLERS
from .scenarios import Scenario71, Scenario72, Scenario73

__all__ = ["Claim", "evaluate_claims", "evaluate_readings"]

REPRODUCED, PARTLY, NOT, SKIPPED = (
    "reproduced",
    "partly reproduced",
    "not reproduced",
    "not evaluated",
)

#: A change of a chattering measure below this (relative) is "negligible".
CHATTER_MIN_CHANGE = 0.10
#: Tracking gains below this (relative) are "not significant".
TRACKING_MIN_GAIN = 0.10
#: "Nearly equal" EKF accuracy: RMS norms within this relative difference.
EKF_EQUAL_TOL = 0.10
#: "Almost the same" control performance: RMS ratio at most this.
SAME_PERFORMANCE_RATIO = 1.25


@dataclass
class Claim:
    """One claim of Section 7 with our evidence.

    Attributes
    ----------
    id : str
        Short identifier (``"7.1-a"`` ...).
    section : str
        Where the paper says it.
    statement : str
        The claim, quoted or closely paraphrased.
    test : str
        What we compare, and the rule of the verdict.
    numbers : dict
        Our measured numbers (units in the keys).
    verdict : str
        ``reproduced``, ``partly reproduced``, ``not reproduced`` or ``not
        evaluated``.
    why : str
        The reason, in words.
    reading : {"continuous", "sampled"}
        The loop whose numbers these are.
    """

    id: str
    section: str
    statement: str
    test: str
    numbers: dict[str, Any] = field(default_factory=dict)
    verdict: str = SKIPPED
    why: str = ""
    reading: str = "continuous"

    def record(self) -> dict[str, Any]:
        """JSON form."""
        return asdict(self)


def _rel(a: float, b: float) -> float:
    """Relative change from ``a`` to ``b``."""
    return float(b / a - 1.0)


def _monotone_up(values: Sequence[float]) -> bool:
    return all(b > a for a, b in zip(values, values[1:], strict=False))


def _monotone_down(values: Sequence[float]) -> bool:
    return all(b < a for a, b in zip(values, values[1:], strict=False))


def _loop_text(scenario: Any) -> str:
    """``"the continuous-time loop"`` or ``"the sampled loop (Ts = ...)"``."""
    if getattr(scenario, "reading", "continuous") == "sampled":
        cfg = scenario.config
        return f"the sampled loop (Ts = {cfg.Ts:g} s, sat width {cfg.sat_width:g})"
    return "the continuous-time loop"


def _grade(flags: Sequence[bool]) -> str:
    if all(flags):
        return REPRODUCED
    return PARTLY if any(flags) else NOT


# -- Section 7.1 ---------------------------------------------------------------------


def _smc_keys(s71: Scenario71) -> list[str]:
    return [k for k in s71.runs if k.startswith("smc_eps")]


def claim_tracking_improves_with_gain(s71: Scenario71) -> Claim:
    """7.1-a: larger ``eps_s`` gives higher tracking accuracy."""
    keys = _smc_keys(s71)
    m = s71.metrics
    whole = [m[k]["rms"]["norm"] for k in keys]
    before = [m[k]["rms_before_disturbance"]["norm"] for k in keys]
    peak = [max(m[k]["disturbance_peak"]["per_link"]) for k in keys]
    flags = [_monotone_down(whole), _monotone_down(before), _monotone_down(peak)]
    return Claim(
        "7.1-a", "7.1, Figures 4-6",
        "In SMC, when eps_s becomes larger, the influence of uncertainty and disturbance is "
        "smaller and the trajectory tracking accuracy becomes higher.",
        "RMS of ||e|| (whole run; and 1 s to the disturbance) and peak |e| during the "
        "disturbance must all decrease from eps_s = 10 to 40 to 50.",
        {"eps_s": [s71.runs[k].settings["controller"]["gains"]["eps_s"] for k in keys],
         "rms_norm_rad": whole, "rms_norm_before_disturbance_rad": before,
         "disturbance_peak_rad": peak},
        _grade(flags),
        "all three decrease monotonically" if all(flags)
        else f"monotone decrease (whole, before, peak): {flags}",
    )


def _chatter_series(s71: Scenario71, keys: Sequence[str]) -> dict[str, list[list[float]]]:
    m = s71.metrics
    return {
        "total_variation_rate_Nm_per_s": [m[k]["chattering_u"]["total_variation_rate"]
                                          for k in keys],
        "hf_power_share": [m[k]["chattering_u"]["hf_power_share"] for k in keys],
    }


def claim_chattering_grows_with_gain(s71: Scenario71) -> Claim:
    """7.1-b: chattering becomes worse as ``eps_s`` grows."""
    keys = _smc_keys(s71)
    series = _chatter_series(s71, keys)
    monotone, large = [], []
    changes: dict[str, list[float]] = {}
    for name, values in series.items():
        arr = np.asarray(values)  # (controllers, links)
        for link in range(arr.shape[1]):
            col = arr[:, link]
            monotone.append(_monotone_up(list(col)))
            change = _rel(col[0], col[-1])
            changes.setdefault(name, []).append(change)
            large.append(change > CHATTER_MIN_CHANGE)
    if all(monotone) and all(large):
        verdict, why = REPRODUCED, "both measures grow with eps_s on both links"
    elif all(monotone):
        verdict = PARTLY
        why = (f"both measures grow with eps_s, but by less than {CHATTER_MIN_CHANGE:.0%} from "
               "10 to 50 on some link: the torque is smooth at every gain (no chattering to "
               f"speak of in {_loop_text(s71)})")
    else:
        verdict = NOT
        why = "the measures do not grow monotonically with eps_s"
    cw = s71.metrics[keys[0]]["chattering_u"]
    return Claim(
        "7.1-b", "7.1, Figures 5-6",
        "When eps_s becomes larger, the chattering phenomenon becomes worse.",
        f"Total variation rate and power share above {cw['cutoff_hz']:g} Hz of u on "
        f"{cw['window_s']} s must grow from eps_s = 10 to 40 to 50 on both links, by more "
        f"than {CHATTER_MIN_CHANGE:.0%} from 10 to 50 to count as worse.",
        {**series, "relative_change_10_to_50": changes},
        verdict, why,
    )


def claim_40_to_50(s71: Scenario71) -> Claim:
    """7.1-c: 40 -> 50 barely improves tracking but deteriorates chattering."""
    keys = _smc_keys(s71)
    m = s71.metrics
    rms = [m[k]["rms"]["norm"] for k in keys]
    tv = [float(np.mean(m[k]["chattering_u"]["total_variation_rate"])) for k in keys]
    gain_10_40, gain_40_50 = -_rel(rms[0], rms[1]), -_rel(rms[1], rms[2])
    tv_10_40, tv_40_50 = _rel(tv[0], tv[1]), _rel(tv[1], tv[2])
    tracking_part = gain_40_50 < TRACKING_MIN_GAIN and gain_40_50 < 0.5 * gain_10_40
    chatter_part = tv_40_50 > CHATTER_MIN_CHANGE and tv_40_50 > tv_10_40
    why = (f"tracking gain 40->50 {gain_40_50:.1%} (10->40: {gain_10_40:.1%}); chattering "
           f"(total variation) change 40->50 {tv_40_50:+.1%} (10->40: {tv_10_40:+.1%})")
    return Claim(
        "7.1-c", "7.1",
        "Especially when eps_s is changed from 40 to 50, the tracking is not significantly "
        "improved, but the chattering is extremely deteriorated.",
        f"Tracking part: RMS gain 40->50 below {TRACKING_MIN_GAIN:.0%} and below half the "
        f"gain 10->40. Chattering part: total variation of u grows 40->50 by more than "
        f"{CHATTER_MIN_CHANGE:.0%} and more than 10->40. Both: reproduced; one: partly.",
        {"rms_norm_rad": rms, "mean_total_variation_rate_Nm_per_s": tv,
         "rms_gain_10_40": gain_10_40, "rms_gain_40_50": gain_40_50,
         "tv_change_10_40": tv_10_40, "tv_change_40_50": tv_40_50},
        _grade([tracking_part, chatter_part]), why,
    )


def claim_rbf_beats_high_gain(s71: Scenario71) -> Claim:
    """7.1-d / abstract: SMC+RBF at eps_s = 10 tracks at least as well as SMC at 50."""
    m = s71.metrics
    hi = _smc_keys(s71)[-1]
    pairs = {
        "rms_norm_rad": (m["smc_rbf"]["rms"]["norm"], m[hi]["rms"]["norm"]),
        "rms_norm_before_disturbance_rad": (m["smc_rbf"]["rms_before_disturbance"]["norm"],
                                            m[hi]["rms_before_disturbance"]["norm"]),
        "disturbance_peak_rad": (max(m["smc_rbf"]["disturbance_peak"]["per_link"]),
                                 max(m[hi]["disturbance_peak"]["per_link"])),
    }
    ratios = {k: a / b for k, (a, b) in pairs.items()}
    flags = [r < 1.0 for r in ratios.values()]
    return Claim(
        "7.1-d", "7.1, abstract",
        "SMC+RBF shows superior tracking performance with a smaller eps_s (reduced by 80 %, "
        "10 instead of 50) than SMC.",
        "SMC+RBF (eps_s = 10) / SMC (eps_s = 50) ratios of RMS ||e|| (whole run, before the "
        "disturbance) and of the disturbance peak must all be below 1.",
        {"smc_rbf_vs_smc50": {k: list(v) for k, v in pairs.items()}, "ratios": ratios},
        _grade(flags),
        "ratios " + ", ".join(f"{k} {v:.3f}" for k, v in ratios.items()),
    )


def claim_rbf_compensation(s71: Scenario71) -> Claim:
    """7.1-e: the RBF generates a feedforward torque compensating the uncertainties."""
    comp = s71.metrics["smc_rbf"]["rbf_compensation"]
    corr, frac = comp["correlation_with_model_error_before_disturbance"], comp[
        "fraction_of_disturbance_compensated"]
    flags = [min(corr) > 0.5, min(frac) > 0.5]
    return Claim(
        "7.1-e", "7.1, Figure 7",
        "The RBF-based soft computing eliminates the adverse effects of the lumped "
        "uncertainties by generating a torque compensation of feedforward type, without "
        "increasing eps_s.",
        "The slow RBF torque (M+J) delta_hat_s must follow the model error 0.2 (M ddq + "
        "C dq + G) before the disturbance (correlation > 0.5, both links) and take up more "
        "than half of the torque -(d1 + d2) the disturbances require.",
        {k: comp[k] for k in ("correlation_with_model_error_before_disturbance",
                               "rms_before_disturbance_Nm",
                               "model_error_rms_before_disturbance_Nm",
                               "shift_during_disturbance_Nm", "required_shift_Nm",
                               "fraction_of_disturbance_compensated")},
        _grade(flags),
        f"correlation {', '.join(f'{c:.2f}' for c in corr)}; disturbance share "
        f"{', '.join(f'{f:.0%}' for f in frac)}",
    )


def claim_rbf_suppresses_chattering(s71: Scenario71) -> Claim:
    """Abstract: RBF suppresses chattering compared with the high gain it replaces."""
    keys = ["smc_rbf", _smc_keys(s71)[-1]]
    series = _chatter_series(s71, keys)
    flags = []
    ratios = {}
    for name, (rbf, hi) in series.items():
        ratios[name] = [a / b for a, b in zip(rbf, hi, strict=True)]
        flags.append(all(r < 1.0 - CHATTER_MIN_CHANGE for r in ratios[name]))
    return Claim(
        "7.1-f", "abstract, 7.1",
        "The proposed control is well qualified to suppress the chattering, with a switching "
        "gain reduced by 80 % in comparison to the controller without RBFNN.",
        f"Total variation rate and high-frequency share of u of SMC+RBF (eps_s = 10) must be "
        f"more than {CHATTER_MIN_CHANGE:.0%} below those of SMC at eps_s = 50 on both links.",
        {"ratios_smc_rbf_to_smc50": ratios, **series},
        _grade(flags),
        "ratios " + "; ".join(f"{k}: " + ", ".join(f"{v:.3f}" for v in r)
                              for k, r in ratios.items()),
    )


# -- Section 7.2 ---------------------------------------------------------------------


def claim_ekfs_equal_accuracy(s72: Scenario72) -> Claim:
    """7.2-a: the two EKFs have nearly equal accuracy."""
    t1 = s72.table1
    unc, nom = t1["uncertain_plant"], t1["nominal_plant"]
    diff = _rel(unc["ekf_conv"]["norm"], unc["ekf_new"]["norm"])
    diff_nom = _rel(nom["ekf_conv"]["norm"], nom["ekf_new"]["norm"])
    diff_exact = _rel(unc["ekf_conv"]["norm"], unc["ekf_new_exact"]["norm"])
    ok = abs(diff) <= EKF_EQUAL_TOL
    verdict = REPRODUCED if ok else (PARTLY if abs(diff) <= 2.5 * EKF_EQUAL_TOL else NOT)
    return Claim(
        "7.2-a", "7.2, Table 1, Figures 8-9",
        "The RMS values of the two EKF observers are very close to each other; both are "
        "qualified to implement the observation with nearly equal dynamic performance "
        "(without sacrificing the observation accuracy).",
        f"RMS of ||q - q_hat|| over the 0.6 s trip, new state with (47) vs conventional, "
        f"20 %-heavier plant: within {EKF_EQUAL_TOL:.0%} reproduced, within "
        f"{2.5 * EKF_EQUAL_TOL:.0%} partly.",
        {"rms_norm_rad": {k: v["norm"] for k, v in unc.items()},
         "rms_per_link_rad": {k: v["per_link"] for k, v in unc.items()},
         "relative_difference_new47_vs_conv": diff,
         "nominal_plant_rms_norm_rad": {k: v["norm"] for k, v in nom.items()},
         "nominal_plant_relative_difference_new47_vs_conv": diff_nom},
        verdict,
        f"new (47) vs conventional {diff:+.1%} (nominal plant {diff_nom:+.1%}); the new "
        f"state with the exact Jacobian: {diff_exact:+.1%}",
    )


def claim_table1_magnitude(s72: Scenario72) -> Claim:
    """Table 1 values: RMS of about 1e-2 rad."""
    unc = s72.table1["uncertain_plant"]
    ours = {"conventional": unc["ekf_conv"], "new": unc["ekf_new"]}
    ratios = {}
    for kind, entry in ours.items():
        paper = PAPER_TABLE1[kind]
        ratios[kind] = [entry["per_link"][0] / (paper["e1"] * 1e-2),
                        entry["per_link"][1] / (paper["e2"] * 1e-2),
                        entry["norm"] / (paper["e"] * 1e-2)]
    flat = [r for rs in ratios.values() for r in rs]
    within2 = all(0.5 <= r <= 2.0 for r in flat)
    within10 = all(0.1 <= r <= 10.0 for r in flat)
    return Claim(
        "7.2-b", "Table 1",
        "RMS values of the estimation error: 0.951 / 0.998 / 1.379 (conventional) and "
        "0.998 / 0.934 / 1.367 (new) x 1e-2 rad.",
        "Ours / paper for e1, e2, e: within a factor 2 reproduced, within a factor 10 "
        "partly (same order of magnitude); the paper's trajectory and noise, our choices of "
        "plant mismatch and initial estimates (its Q = R = P0 = I).",
        {"ratio_ours_to_paper": ratios},
        REPRODUCED if within2 else (PARTLY if within10 else NOT),
        "ratios " + "; ".join(f"{k}: " + ", ".join(f"{v:.2f}" for v in r)
                              for k, r in ratios.items()),
    )


def claim_ekf_cheaper(s72: Scenario72) -> Claim:
    """7.2-c / abstract: the new-state EKF is about 26 % cheaper."""
    tm = s72.timing
    modes = ("interpreted", "compiled")
    ratios = {k: tm[k]["ratio_new_paper_to_conventional"] for k in modes}
    cheaper = [ratios[k] < 0.95 for k in modes]
    near = any(0.64 <= ratios[k] <= 0.84 for k in modes)
    verdict = REPRODUCED if all(cheaper) and near else (PARTLY if any(cheaper) else NOT)
    unit = ("one discrete filter cycle (raw_update of the discrete EKF: update with the "
            f"sample and prediction over Ts = {s72.config.Ts:g} s)"
            if getattr(s72, "reading", "continuous") == "sampled"
            else "one update-kernel call")
    return Claim(
        "7.2-c", "7.2, Table 1, abstract",
        "The computation period is shortened from 6.8 to 5.0 ms: the efficiency increased "
        "by about 26 %.",
        f"Median time of {unit}, new state with (47) / conventional, "
        "interpreted and compiled (the filter compiled to C alone, timed inside C, without "
        "call overhead): cheaper (ratio < 0.95) in both modes and one ratio within 0.74 +- "
        "0.10: reproduced; cheaper in one mode: partly; otherwise not.",
        {"ratio_new47_to_conventional": ratios, "paper_ratio": 5.0 / 6.8,
         "median_us": {mode: {k: tm[mode][k]["median_us"]
                              for k in ("conventional", "new_paper", "new_exact")}
                       for mode in modes}},
        verdict,
        "ratios " + ", ".join(f"{k} {v:.2f}" for k, v in ratios.items()),
    )


#: Run key of SMC+RBF+EKF with the per-sample reading of Q = R = I.
VARIANT = "smc_rbf_ekf_per_sample"


def _loop_ratios(m: dict[str, Any], key: str) -> dict[str, float]:
    """Ratios of an EKF loop's tracking numbers to full-state SMC+RBF's."""
    return {
        "rms_norm": m[key]["rms"]["norm"] / m["smc_rbf"]["rms"]["norm"],
        "rms_norm_before_disturbance": (m[key]["rms_before_disturbance"]["norm"]
                                        / m["smc_rbf"]["rms_before_disturbance"]["norm"]),
        "disturbance_peak": (max(m[key]["disturbance_peak"]["per_link"])
                             / max(m["smc_rbf"]["disturbance_peak"]["per_link"])),
    }


def _chatter_ratios(m: dict[str, Any], key: str, ref: str) -> dict[str, list[float]]:
    return {name: [a / b for a, b in zip(m[key]["chattering_u"][name],
                                         m[ref]["chattering_u"][name], strict=True)]
            for name in ("total_variation_rate", "hf_power_share")}


def _chatter_text(m: dict[str, Any], key: str, ref: str) -> str:
    """Total-variation ratio and both high-frequency shares (a ratio of two
    near-zero shares says little)."""
    tv = _chatter_ratios(m, key, ref)["total_variation_rate"]
    hf_a = m[key]["chattering_u"]["hf_power_share"]
    hf_b = m[ref]["chattering_u"]["hf_power_share"]
    return ("total variation ratio " + ", ".join(f"{v:.3g}" for v in tv)
            + "; power share above the cutoff " + ", ".join(f"{v:.2g}" for v in hf_a)
            + " vs " + ", ".join(f"{v:.2g}" for v in hf_b))


def claim_ekf_loop_same_performance(s72: Scenario72) -> Claim:
    """7.2-d: SMC+RBF+EKF performs almost like SMC+RBF."""
    m = s72.metrics
    ratios = _loop_ratios(m, "smc_rbf_ekf")
    flags = [v <= SAME_PERFORMANCE_RATIO for v in ratios.values()]
    numbers: dict[str, Any] = {
        "ratios": ratios,
        "estimation_rms_rad": m["smc_rbf_ekf"]["estimation_rms"]["per_link"],
    }
    why = "ratios " + ", ".join(f"{k} {v:.3g}" for k, v in ratios.items())
    if VARIANT in m:
        alt = _loop_ratios(m, VARIANT)
        numbers["per_sample_covariances"] = {
            "ratios": alt, "estimation_rms_rad": m[VARIANT]["estimation_rms"]["per_link"]}
        why += ("; with Q, R read per 1 ms sample: " + ", ".join(f"{k} {v:.3g}"
                                                                 for k, v in alt.items()))
    return Claim(
        "7.2-d", "7.2, Figure 10",
        "The controller involving the EKF-New state (SMC+RBF+EKF) can achieve almost the same "
        "control performance as the controller SMC+RBF.",
        f"SMC+RBF+EKF / SMC+RBF (full state) ratios of RMS ||e|| (whole run, before the "
        f"disturbance) and of the disturbance peak: all at most {SAME_PERFORMANCE_RATIO} "
        "reproduced, some partly.",
        numbers, _grade(flags), why,
    )


def claim_ekf_loop_less_vibration(s72: Scenario72) -> Claim:
    """7.2-e: SMC+RBF+EKF alleviates torque vibration to a certain degree."""
    m = s72.metrics
    ratios = _chatter_ratios(m, "smc_rbf_ekf", "smc_rbf")
    flags = [all(r < 1.0 for r in v) for v in ratios.values()]
    numbers: dict[str, Any] = {"ratios": ratios}
    why = _chatter_text(m, "smc_rbf_ekf", "smc_rbf")
    if VARIANT in m:
        numbers["per_sample_covariances"] = _chatter_ratios(m, VARIANT, "smc_rbf")
        why += "; per-sample Q, R: " + _chatter_text(m, VARIANT, "smc_rbf")
    return Claim(
        "7.2-e", "7.2, Figure 11",
        "SMC+RBF+EKF can also alleviate the torque vibration caused by chattering to a "
        "certain degree.",
        "Total variation rate and high-frequency share of u, SMC+RBF+EKF / SMC+RBF, below 1 "
        "on both links (both measures: reproduced; one: partly).",
        numbers, _grade(flags), why,
    )


# -- Section 7.3 ---------------------------------------------------------------------

_CRITERIA = ("adjusting_time_s", "recovery_time_s", "steady_state_error_rad",
             "maximum_deviation_rad", "rms_rad")


def _wins(s73: Scenario73, ours: str, other: str) -> dict[str, list[bool]]:
    t2 = s73.table2
    return {c: [a < b for a, b in zip(t2[ours][c], t2[other][c], strict=True)]
            for c in _CRITERIA}


def claim_spc_worst(s73: Scenario73) -> Claim:
    """7.3-a: SPC+FFC is less accurate than the two SMC-type controllers."""
    m = s73.metrics
    whole = {k: m[k]["rms"]["norm"] for k in TABLE2_CONTROLLERS}
    before = {k: m[k]["rms_before_disturbance"]["norm"] for k in TABLE2_CONTROLLERS}
    flags = [max(d, key=lambda k: d[k]) == "spc_ffc" for d in (whole, before)]
    numbers: dict[str, Any] = {"rms_norm_rad": whole, "rms_norm_before_disturbance_rad": before}
    why = ("largest RMS (whole run, before disturbance): "
           f"{max(whole, key=lambda k: whole[k])}, {max(before, key=lambda k: before[k])}")
    if VARIANT in m:
        alt = {k: m[VARIANT if k == "smc_rbf_ekf" else k]["rms"]["norm"] for k in whole}
        alt_b = {k: m[VARIANT if k == "smc_rbf_ekf" else k]["rms_before_disturbance"]["norm"]
                 for k in whole}
        numbers["per_sample_covariances"] = {"rms_norm_rad": alt,
                                             "rms_norm_before_disturbance_rad": alt_b}
        why += (f"; with the per-sample SMC+RBF+EKF: {max(alt, key=lambda k: alt[k])}, "
                f"{max(alt_b, key=lambda k: alt_b[k])}")
    return Claim(
        "7.3-a", "7.3, Figure 12",
        "SPC+FFC, with a feedforward term based on the accurate model, presents a lower "
        "tracking accuracy than the other two controllers of SMC type.",
        "SPC+FFC must have the largest RMS ||e|| of the three, over the whole run and from "
        "1 s to the disturbance (both: reproduced; one: partly).",
        numbers, _grade(flags), why,
    )


def _wins_claim(s73: Scenario73, cid: str, section: str, statement: str,
                others: Sequence[str]) -> Claim:
    def tally(ours: str) -> tuple[dict[str, Any], int, int]:
        wins = {o: _wins(s73, ours, o) for o in others}
        flat = [w for per in wins.values() for vals in per.values() for w in vals]
        return wins, sum(flat), len(flat)

    wins, count, total = tally("smc_rbf_ekf")
    verdict = REPRODUCED if count == total else (PARTLY if count > total / 2 else NOT)
    numbers: dict[str, Any] = {"wins": wins, "wins_count": count, "comparisons": total}
    why = f"SMC+RBF+EKF smaller in {count} of {total} comparisons"
    if VARIANT in s73.table2:
        alt_wins, alt_count, _ = tally(VARIANT)
        numbers["per_sample_covariances"] = {"wins": alt_wins, "wins_count": alt_count}
        why += f" (with Q, R per 1 ms sample: {alt_count} of {total})"
    return Claim(
        cid, section, statement,
        "For each of the five criteria of Table 2 and each link, SMC+RBF+EKF must be "
        "strictly smaller than " + " and ".join(others) + " (all: reproduced; a majority: "
        "partly). inf (never settled) loses to any finite time; two inf are a loss.",
        numbers, verdict, why,
    )


def claim_beats_smc_do(s73: Scenario73) -> Claim:
    """7.3-b: SMC+RBF+EKF beats SMC+DO on all five criteria."""
    return _wins_claim(
        s73, "7.3-b", "7.3, Table 2",
        "SMC+RBF+EKF achieves superior performance to SMC+DO: shorter adjusting and recovery "
        "time, smaller maximum deviation, steady-state error and RMS value.", ["smc_do"])


def claim_beats_all(s73: Scenario73) -> Claim:
    """7.3-d / conclusions: SMC+RBF+EKF beats both baselines on all criteria."""
    return _wins_claim(
        s73, "7.3-d", "7.3, Table 2, conclusions",
        "Without link measurements, SMC+RBF+EKF has superior dynamic performance to the "
        "benchmark controllers with full-state feedback (SMC+DO and SPC+FFC) on all five "
        "criteria.", ["smc_do", "spc_ffc"])


def claim_chattering_vs_do(s73: Scenario73) -> Claim:
    """7.3-c: better chattering attenuation than SMC+DO."""
    m = s73.metrics
    ratios = _chatter_ratios(m, "smc_rbf_ekf", "smc_do")
    flags = [all(r < 1.0 for r in v) for v in ratios.values()]
    numbers: dict[str, Any] = {"ratios": ratios}
    why = _chatter_text(m, "smc_rbf_ekf", "smc_do")
    if VARIANT in m:
        numbers["per_sample_covariances"] = _chatter_ratios(m, VARIANT, "smc_do")
        why += "; per-sample Q, R: " + _chatter_text(m, VARIANT, "smc_do")
    return Claim(
        "7.3-c", "7.3, Figure 15",
        "SMC+RBF+EKF has better chattering attenuation than SMC+DO.",
        "Total variation rate and high-frequency share of u, SMC+RBF+EKF / SMC+DO, below 1 on "
        "both links (both: reproduced; one: partly).",
        numbers, _grade(flags), why,
    )


def claim_table2_values(s73: Scenario73) -> Claim:
    """Table 2 values: orderings and magnitudes."""
    keys = list(PAPER_TABLE2)
    scale = {"adjusting_time_s": 1.0, "recovery_time_s": 1.0,
             "steady_state_error_rad": 1e4, "maximum_deviation_rad": 1e4}
    paper_key = {"adjusting_time_s": "adjusting_time_s", "recovery_time_s": "recovery_time_s",
                 "steady_state_error_rad": "steady_state_error_1e-4rad",
                 "maximum_deviation_rad": "maximum_deviation_1e-4rad"}
    same_order, within2, rows = 0, 0, 0
    detail = {}
    for crit, sc in scale.items():
        for link in (0, 1):
            ours = [sc * s73.table2[k][crit][link] for k in keys]
            paper = [PAPER_TABLE2[k][paper_key[crit]][link] for k in keys]
            rows += 1
            same = list(np.argsort(ours, kind="stable")) == list(np.argsort(paper, kind="stable"))
            close = all(np.isfinite(o) and 0.5 <= o / p <= 2.0 for o, p in zip(ours, paper,
                                                                             strict=True))
            same_order += same
            within2 += close
            detail[f"{crit}[{link + 1}]"] = {"ours": ours, "paper": paper, "same_order": same}
    verdict = REPRODUCED if within2 == rows else (PARTLY if same_order > rows / 2 else NOT)
    return Claim(
        "7.3-e", "Table 2",
        "The values of Table 2 (adjusting time 0.77-1.38 s, recovery time 0.19-1.88 s, "
        "steady-state error 0.38-30 x 1e-4 rad, maximum deviation 0.4-72 x 1e-4 rad).",
        "Per row (criterion x link): the ordering of the three controllers and ours / paper "
        "within a factor 2. All rows within a factor 2: reproduced; a majority of rows in the "
        "paper's order: partly. (The paper's RMS rows are not comparable: RMS values of "
        "0.05-0.2 rad beside maximum deviations of 1e-4 rad, and an RMS of the norm below "
        "that of e2 for SMC+DO, cannot come from one error signal.)",
        {"rows": detail, "rows_in_paper_order": same_order, "rows_within_factor_2": within2,
         "rows_total": rows},
        verdict, f"{same_order} of {rows} rows in the paper's order, {within2} within a factor 2",
    )


# -- all -------------------------------------------------------------------------------

Check71 = Callable[[Scenario71], Claim]
Check72 = Callable[[Scenario72], Claim]
Check73 = Callable[[Scenario73], Claim]

_CLAIMS_71: tuple[tuple[str, Check71], ...] = (
    ("7.1-a", claim_tracking_improves_with_gain), ("7.1-b", claim_chattering_grows_with_gain),
    ("7.1-c", claim_40_to_50), ("7.1-d", claim_rbf_beats_high_gain),
    ("7.1-e", claim_rbf_compensation), ("7.1-f", claim_rbf_suppresses_chattering),
)
_CLAIMS_72: tuple[tuple[str, Check72], ...] = (
    ("7.2-a", claim_ekfs_equal_accuracy), ("7.2-b", claim_table1_magnitude),
    ("7.2-c", claim_ekf_cheaper), ("7.2-d", claim_ekf_loop_same_performance),
    ("7.2-e", claim_ekf_loop_less_vibration),
)
_CLAIMS_73: tuple[tuple[str, Check73], ...] = (
    ("7.3-a", claim_spc_worst), ("7.3-b", claim_beats_smc_do), ("7.3-c", claim_chattering_vs_do),
    ("7.3-d", claim_beats_all), ("7.3-e", claim_table2_values),
)


def evaluate_claims(
    s71: Scenario71 | None, s72: Scenario72 | None, s73: Scenario73 | None,
    *, reading: str | None = None,
) -> list[Claim]:
    """Every claim of Section 7 with our numbers and a verdict.

    Parameters
    ----------
    s71, s72, s73 : scenario results or None
        Claims of a scenario that was not run are returned "not evaluated".
        All of one reading (``scenario.reading``).
    reading : {"continuous", "sampled"}, optional
        The reading of the scenarios; default theirs (continuous if none
        was run).

    Returns
    -------
    list of Claim
        Each with ``reading`` set.

    Raises
    ------
    ValueError
        If the scenarios are of different readings, or ``reading``
        contradicts theirs.
    """
    found = {getattr(s, "reading", "continuous") for s in (s71, s72, s73) if s is not None}
    if reading is not None:
        if reading not in ("continuous", "sampled"):
            raise ValueError(f"reading must be 'continuous' or 'sampled', got {reading!r}")
        found.add(reading)
    if len(found) > 1:
        raise ValueError(f"the scenarios must be of one reading, got {sorted(found)}")
    which = found.pop() if found else "continuous"
    out: list[Claim] = []
    groups: tuple[tuple[Any, Sequence[tuple[str, Any]], str], ...] = (
        (s71, _CLAIMS_71, "7.1"), (s72, _CLAIMS_72, "7.2"), (s73, _CLAIMS_73, "7.3"))
    for scen, checks, sec in groups:
        for cid, check in checks:
            if scen is None:
                doc = (check.__doc__ or "").strip().splitlines()[0]
                out.append(Claim(cid, sec, doc.split(": ", 1)[-1], "", verdict=SKIPPED,
                                 why=f"Section {sec} was not run (--only)", reading=which))
            else:
                claim = check(scen)
                claim.reading = which
                out.append(claim)
    return out


def evaluate_readings(
    continuous: Sequence[Any], sampled: Sequence[Any] | None
) -> list[dict[str, Any]]:
    """Both verdicts of every claim, side by side.

    Parameters
    ----------
    continuous : (s71, s72, s73)
        The continuous-time scenarios (any None).
    sampled : (s71, s72, s73) or None
        The sampled scenarios; None when the sampled reading is off.

    Returns
    -------
    list of dict
        Per claim, in order: ``"id"``, ``"continuous"`` (a :class:`Claim`)
        and ``"sampled"`` (a :class:`Claim`, or None).
    """
    cont = evaluate_claims(*continuous, reading="continuous")
    samp = evaluate_claims(*sampled, reading="sampled") if sampled is not None else None
    return [{"id": c.id, "continuous": c, "sampled": None if samp is None else samp[i]}
            for i, c in enumerate(cont)]
