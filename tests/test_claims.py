"""The verdict rules of :mod:`fjctl.experiments.claims`, at their thresholds.

Each rule is fed stand-in scenario numbers (plain namespaces with only the
fields the rule reads) just inside and just outside every band it states, so
that a changed threshold, a ``<`` turned into ``<=`` or a swapped band shows
up here rather than as a silently different report.  The thresholds are
written out as numbers from the rules' own statements (``Claim.test``), not
read from the module.
"""

from __future__ import annotations

import copy
import math
from types import SimpleNamespace
from typing import Any

import pytest

from fjctl.experiments import claims as C
from fjctl.experiments.paper import PAPER_TABLE1, PAPER_TABLE2

REP, PART, NOT = "reproduced", "partly reproduced", "not reproduced"


def _metrics(rms=1.0, before=1.0, peak=(1.0, 1.0), tv=(1.0, 1.0), hf=(1e-3, 1e-3)):
    """The metrics entry of one run: only what the rules read."""
    return {
        "rms": {"norm": rms},
        "rms_before_disturbance": {"norm": before},
        "disturbance_peak": {"per_link": list(peak)},
        "chattering_u": {"total_variation_rate": list(tv), "hf_power_share": list(hf),
                         "cutoff_hz": 25.0, "window_s": [1.0, 5.5]},
        "estimation_rms": {"per_link": [1e-2, 1e-2]},
    }


# -- Section 7.1 ---------------------------------------------------------------------------

EPS = (10.0, 40.0, 50.0)


def _s71(**per_key: dict[str, Any]) -> SimpleNamespace:
    """Stand-in Scenario71: SMC at eps_s = 10, 40, 50 and SMC+RBF."""
    keys = [f"smc_eps{e:g}" for e in EPS] + ["smc_rbf"]
    runs = {k: SimpleNamespace(settings={"controller": {"gains": {"eps_s": e}}})
            for k, e in zip(keys, [*EPS, 10.0], strict=True)}
    metrics = {k: _metrics(**per_key.get(k, {})) for k in keys}
    metrics["smc_rbf"]["rbf_compensation"] = {
        "correlation_with_model_error_before_disturbance": [0.9, 0.9],
        "rms_before_disturbance_Nm": [1.0, 1.0],
        "model_error_rms_before_disturbance_Nm": [1.0, 1.0],
        "shift_during_disturbance_Nm": [-15.0, -5.0],
        "required_shift_Nm": [-15.0, -5.0],
        "fraction_of_disturbance_compensated": [0.9, 0.9],
    }
    return SimpleNamespace(runs=runs, metrics=metrics)


def _three(rule_key: str, values: tuple[float, float, float]) -> dict[str, dict[str, Any]]:
    return {f"smc_eps{e:g}": {rule_key: v} for e, v in zip(EPS, values, strict=True)}


def _merge(*parts: dict[str, dict[str, Any]]) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {}
    for part in parts:
        for key, fields in part.items():
            out.setdefault(key, {}).update(fields)
    return out


DOWN, FLAT, UP = (3.0, 2.0, 1.0), (2.0, 2.0, 1.0), (1.0, 2.0, 3.0)


@pytest.mark.parametrize(
    ("whole", "before", "peak", "verdict"),
    [
        (DOWN, DOWN, DOWN, REP),
        (DOWN, DOWN, FLAT, PART),  # equal is not a decrease
        (DOWN, UP, UP, PART),
        (UP, FLAT, UP, NOT),
    ],
)
def test_7_1_a_every_measure_must_decrease_strictly(whole, before, peak, verdict):
    s71 = _s71(**_merge(_three("rms", whole), _three("before", before),
                        {f"smc_eps{e:g}": {"peak": (p, 0.5 * p)} for e, p in
                         zip(EPS, peak, strict=True)}))
    assert C.claim_tracking_improves_with_gain(s71).verdict == verdict


@pytest.mark.parametrize(
    ("growth", "monotone", "verdict"),
    [
        (0.101, True, REP),  # more than 10 % from eps_s = 10 to 50 on every link and measure
        (0.099, True, PART),  # grows, but by less than 10 %
        (0.101, False, NOT),
    ],
)
def test_7_1_b_chattering_must_grow_monotonically_and_by_more_than_ten_percent(
    growth, monotone, verdict
):
    top = 1.0 + growth
    middle = 1.0 + 0.5 * growth if monotone else top + 0.01  # 40 above 50: not monotone
    per_key = {}
    for e, v in zip(EPS, (1.0, middle, top), strict=True):
        per_key[f"smc_eps{e:g}"] = {"tv": (v, v), "hf": (1e-3 * v, 1e-3 * v)}
    assert C.claim_chattering_grows_with_gain(_s71(**per_key)).verdict == verdict
    # one link of one measure below the band is enough to lose "reproduced"
    if verdict == REP:
        per_key["smc_eps50"]["hf"] = (1e-3 * top, 1e-3 * 1.099)
        assert C.claim_chattering_grows_with_gain(_s71(**per_key)).verdict == PART


def _claim_c(gain_10_40: float, gain_40_50: float, tv_10_40: float, tv_40_50: float) -> str:
    rms = [1.0, 1.0 - gain_10_40]
    rms.append(rms[1] * (1.0 - gain_40_50))
    tv = [1.0, 1.0 + tv_10_40]
    tv.append(tv[1] * (1.0 + tv_40_50))
    per_key = {f"smc_eps{e:g}": {"rms": r, "tv": (t, t)}
               for e, r, t in zip(EPS, rms, tv, strict=True)}
    return C.claim_40_to_50(_s71(**per_key)).verdict


@pytest.mark.parametrize(
    ("gain_10_40", "gain_40_50", "tracking_ok"),
    [
        (0.5, 0.099, True),  # below 10 % and below half of 50 %
        (0.5, 0.101, False),  # not below 10 %
        (0.101, 0.050, True),  # 5 % < half of 10.1 %
        (0.099, 0.050, False),  # 5 % > half of 9.9 %
    ],
)
@pytest.mark.parametrize(
    ("tv_10_40", "tv_40_50", "chatter_ok"),
    [
        (0.05, 0.101, True),  # more than 10 % and more than from 10 to 40
        (0.05, 0.099, False),  # less than 10 %
        (0.20, 0.150, False),  # more than 10 % but less than from 10 to 40
    ],
)
def test_7_1_c_both_parts_and_their_bands(gain_10_40, gain_40_50, tracking_ok, tv_10_40,
                                         tv_40_50, chatter_ok):
    expected = {2: REP, 1: PART, 0: NOT}[tracking_ok + chatter_ok]
    assert _claim_c(gain_10_40, gain_40_50, tv_10_40, tv_40_50) == expected


@pytest.mark.parametrize(
    ("ratios", "verdict"),
    [((0.999, 0.999, 0.999), REP), ((0.999, 1.001, 0.999), PART), ((1.0, 1.0, 1.0), NOT)],
)
def test_7_1_d_rbf_must_beat_eps_50_on_every_ratio(ratios, verdict):
    whole, before, peak = ratios
    s71 = _s71(smc_rbf={"rms": whole * 2.0, "before": before * 3.0, "peak": (peak * 4.0, 1.0)},
               smc_eps50={"rms": 2.0, "before": 3.0, "peak": (1.0, 4.0)})
    claim = C.claim_rbf_beats_high_gain(s71)
    assert claim.verdict == verdict
    assert list(claim.numbers["ratios"].values()) == pytest.approx(list(ratios), rel=1e-12)


@pytest.mark.parametrize(
    ("corr", "frac", "verdict"),
    [
        ((0.501, 0.9), (0.501, 0.9), REP),
        ((0.499, 0.9), (0.9, 0.9), PART),
        ((0.9, 0.9), (0.9, 0.499), PART),
        ((0.5, 0.9), (0.5, 0.9), NOT),  # "more than half": 0.5 is not enough
    ],
)
def test_7_1_e_rbf_torque_must_follow_the_error_and_take_half_the_disturbance(corr, frac,
                                                                             verdict):
    s71 = _s71()
    comp = s71.metrics["smc_rbf"]["rbf_compensation"]
    comp["correlation_with_model_error_before_disturbance"] = list(corr)
    comp["fraction_of_disturbance_compensated"] = list(frac)
    assert C.claim_rbf_compensation(s71).verdict == verdict


@pytest.mark.parametrize(
    ("tv_ratio", "hf_ratio", "verdict"),
    [
        ((0.899, 0.899), (0.899, 0.5), REP),  # more than 10 % below on both links
        ((0.899, 0.901), (0.5, 0.5), PART),
        ((0.901, 0.5), (0.5, 0.95), NOT),
    ],
)
def test_7_1_f_rbf_chattering_more_than_ten_percent_below_eps_50(tv_ratio, hf_ratio, verdict):
    s71 = _s71(smc_eps50={"tv": (10.0, 20.0), "hf": (1e-2, 2e-2)},
               smc_rbf={"tv": (10.0 * tv_ratio[0], 20.0 * tv_ratio[1]),
                        "hf": (1e-2 * hf_ratio[0], 2e-2 * hf_ratio[1])})
    assert C.claim_rbf_suppresses_chattering(s71).verdict == verdict


# -- Section 7.2 ---------------------------------------------------------------------------


def _entry(norm: float) -> dict[str, Any]:
    return {"norm": norm, "per_link": [norm / math.sqrt(2.0)] * 2}


def _s72(diff: float = 0.0, ratios_t1: dict[str, list[float]] | None = None,
         timing: tuple[float, float] = (0.74, 0.74), loop: dict[str, Any] | None = None,
         variant: bool = False) -> SimpleNamespace:
    """Stand-in Scenario72 with Table 1, the EKF timing and the loop metrics."""
    conv = 1.379e-2
    unc = {"ekf_conv": _entry(conv), "ekf_new": _entry(conv * (1.0 + diff)),
           "ekf_new_exact": _entry(conv)}
    if ratios_t1 is not None:  # ours / paper for e1, e2, e of each filter
        for name, kind in (("ekf_conv", "conventional"), ("ekf_new", "new")):
            p = PAPER_TABLE1[kind]
            r = ratios_t1[kind]
            unc[name] = {"per_link": [r[0] * p["e1"] * 1e-2, r[1] * p["e2"] * 1e-2],
                         "norm": r[2] * p["e"] * 1e-2}
    nominal = {k: _entry(1e-5) for k in unc}
    tm: dict[str, Any] = {}
    for mode, ratio in zip(("interpreted", "compiled"), timing, strict=True):
        tm[mode] = {"ratio_new_paper_to_conventional": ratio,
                    "conventional": {"median_us": 10.0},
                    "new_paper": {"median_us": 10.0 * ratio},
                    "new_exact": {"median_us": 10.0}}
    metrics = {"smc_rbf": _metrics(rms=1.0, before=1.0, peak=(1.0, 0.5), tv=(1.0, 1.0),
                                   hf=(1.0, 1.0))}
    metrics["smc_rbf_ekf"] = _metrics(**(loop or {}))
    if variant:  # the per-sample reading: far off, but not part of any verdict
        metrics[C.VARIANT] = _metrics(rms=100.0, before=100.0, peak=(100.0, 100.0),
                                      tv=(100.0, 100.0), hf=(100.0, 100.0))
    return SimpleNamespace(table1={"uncertain_plant": unc, "nominal_plant": nominal},
                           timing=tm, metrics=metrics)


@pytest.mark.parametrize(
    ("diff", "verdict"),
    [
        (0.0, REP), (0.099, REP), (-0.099, REP),
        (0.101, PART), (-0.101, PART), (0.249, PART), (-0.249, PART),
        (0.251, NOT), (-0.251, NOT), (3.0, NOT),
    ],
)
def test_7_2_a_ekf_accuracy_bands(diff, verdict):
    claim = C.claim_ekfs_equal_accuracy(_s72(diff=diff))
    assert claim.verdict == verdict
    assert claim.numbers["relative_difference_new47_vs_conv"] == pytest.approx(diff, abs=1e-12)


@pytest.mark.parametrize(
    ("ratio", "verdict"),
    [
        (1.0, REP), (0.501, REP), (1.999, REP),
        (0.499, PART), (2.001, PART), (0.101, PART), (9.99, PART),
        (0.099, NOT), (10.01, NOT),
    ],
)
def test_7_2_b_table1_magnitude_within_factors_two_and_ten(ratio, verdict):
    # one of the six numbers carries the ratio, the others equal the paper's
    ratios = {"conventional": [1.0, 1.0, 1.0], "new": [1.0, ratio, 1.0]}
    claim = C.claim_table1_magnitude(_s72(ratios_t1=ratios))
    assert claim.verdict == verdict
    assert claim.numbers["ratio_ours_to_paper"]["new"][1] == pytest.approx(ratio, rel=1e-12)


@pytest.mark.parametrize(
    ("interpreted", "compiled", "verdict"),
    [
        (0.74, 0.74, REP),
        (0.949, 0.84, REP),  # cheaper in both, one within 0.74 +- 0.10
        (0.64, 0.949, REP),
        (0.949, 0.841, PART),  # cheaper in both, none near the paper's 0.74
        (0.639, 0.639, PART),
        (0.951, 0.74, PART),  # cheaper in one mode only
        (0.74, 0.95, PART),  # "< 0.95": 0.95 is not cheaper
        (0.951, 1.2, NOT),
    ],
)
def test_7_2_c_cheaper_in_both_modes_and_near_the_papers_ratio(interpreted, compiled, verdict):
    assert C.claim_ekf_cheaper(_s72(timing=(interpreted, compiled))).verdict == verdict


@pytest.mark.parametrize(
    ("whole", "before", "peak", "verdict"),
    [
        (1.25, 1.25, 1.25, REP),  # "at most 1.25"
        (1.249, 0.5, 1.0, REP),
        (1.251, 1.0, 1.0, PART),
        (1.0, 1.0, 1.251, PART),
        (1.251, 1.251, 1.251, NOT),
    ],
)
@pytest.mark.parametrize("variant", [False, True])
def test_7_2_d_ekf_loop_ratios_at_most_1_25(whole, before, peak, verdict, variant):
    loop = {"rms": whole, "before": before, "peak": (0.5, peak)}
    claim = C.claim_ekf_loop_same_performance(_s72(loop=loop, variant=variant))
    assert claim.verdict == verdict  # the per-sample variant is reported, not graded
    assert ("per_sample_covariances" in claim.numbers) == variant


@pytest.mark.parametrize(
    ("tv", "hf", "verdict"),
    [
        ((0.999, 0.999), (0.999, 0.2), REP),
        ((0.999, 1.001), (0.5, 0.5), PART),
        ((1.0, 0.5), (0.5, 1.0), NOT),  # "below 1": equal is not below
    ],
)
def test_7_2_e_ekf_loop_torque_variation_below_full_state(tv, hf, verdict):
    claim = C.claim_ekf_loop_less_vibration(_s72(loop={"tv": tv, "hf": hf}, variant=True))
    assert claim.verdict == verdict


# -- Section 7.3 ---------------------------------------------------------------------------

CRITERIA = ("adjusting_time_s", "recovery_time_s", "steady_state_error_rad",
            "maximum_deviation_rad", "rms_rad")
_SCALE = {"adjusting_time_s": ("adjusting_time_s", 1.0),
          "recovery_time_s": ("recovery_time_s", 1.0),
          "steady_state_error_rad": ("steady_state_error_1e-4rad", 1e-4),
          "maximum_deviation_rad": ("maximum_deviation_1e-4rad", 1e-4)}


def _paper_table2() -> dict[str, dict[str, list[float]]]:
    """Table 2 in our units (s, rad), per controller and criterion, two links."""
    out: dict[str, dict[str, list[float]]] = {}
    for key, row in PAPER_TABLE2.items():
        out[key] = {crit: [v * scale for v in row[name]] for crit, (name, scale) in
                    _SCALE.items()}
        out[key]["rms_rad"] = list(row["rms_rad"][:2])
    return out


def _s73(table2=None, rms=None, before=None, tv=None, hf=None, variant_table=None):
    keys = ("smc_rbf_ekf", "smc_do", "spc_ffc")
    rms = rms or {"smc_rbf_ekf": 1.0, "smc_do": 2.0, "spc_ffc": 3.0}
    before = before or rms
    tv, hf = tv or {}, hf or {}
    metrics = {k: _metrics(rms=rms[k], before=before[k], tv=tv.get(k, (1.0, 1.0)),
                           hf=hf.get(k, (1.0, 1.0))) for k in keys}
    t2 = copy.deepcopy(table2 if table2 is not None else _paper_table2())
    if variant_table is not None:
        t2[C.VARIANT] = variant_table
        metrics[C.VARIANT] = _metrics(rms=rms["smc_rbf_ekf"], before=before["smc_rbf_ekf"])
    return SimpleNamespace(table2=t2, metrics=metrics)


def _uniform(ours: float, do: float, spc: float = 4.0) -> dict[str, dict[str, list[float]]]:
    """Every criterion of every link: one value per controller."""
    return {k: {c: [v, v] for c in CRITERIA}
            for k, v in (("smc_rbf_ekf", ours), ("smc_do", do), ("spc_ffc", spc))}


@pytest.mark.parametrize(
    ("whole", "before", "verdict"),
    [
        ({"smc_rbf_ekf": 1.0, "smc_do": 2.0, "spc_ffc": 3.0},
         {"smc_rbf_ekf": 1.0, "smc_do": 2.0, "spc_ffc": 2.001}, REP),
        ({"smc_rbf_ekf": 1.0, "smc_do": 2.0, "spc_ffc": 3.0},
         {"smc_rbf_ekf": 1.0, "smc_do": 2.0, "spc_ffc": 1.999}, PART),
        ({"smc_rbf_ekf": 3.0, "smc_do": 2.0, "spc_ffc": 1.0},
         {"smc_rbf_ekf": 1.0, "smc_do": 3.0, "spc_ffc": 2.0}, NOT),
    ],
)
def test_7_3_a_spc_ffc_must_have_the_largest_rms(whole, before, verdict):
    assert C.claim_spc_worst(_s73(rms=whole, before=before)).verdict == verdict


def _with_losses(table: dict[str, dict[str, list[float]]], losses: int, other: str,
                 how: str = "larger") -> dict[str, dict[str, list[float]]]:
    """Turn the first ``losses`` comparisons against ``other`` into losses."""
    table = copy.deepcopy(table)
    cells = [(c, link) for c in CRITERIA for link in (0, 1)]
    for crit, link in cells[:losses]:
        theirs = table[other][crit][link]
        if how == "larger":
            table["smc_rbf_ekf"][crit][link] = theirs * 1.001
        elif how == "equal":
            table["smc_rbf_ekf"][crit][link] = theirs
        elif how == "both_inf":
            table["smc_rbf_ekf"][crit][link] = table[other][crit][link] = math.inf
        elif how == "ours_inf":
            table["smc_rbf_ekf"][crit][link] = math.inf
    return table


@pytest.mark.parametrize(
    ("losses", "verdict"), [(0, REP), (1, PART), (4, PART), (5, NOT), (10, NOT)]
)
@pytest.mark.parametrize("how", ["larger", "equal", "both_inf", "ours_inf"])
def test_7_3_b_wins_must_be_strict_all_or_a_majority_of_ten(losses, verdict, how):
    table = _with_losses(_uniform(1.0, 2.0), losses, "smc_do", how)
    claim = C.claim_beats_smc_do(_s73(table2=table))
    assert (claim.numbers["wins_count"], claim.numbers["comparisons"]) == (10 - losses, 10)
    assert claim.verdict == verdict


def test_7_3_b_inf_against_a_finite_time_and_against_inf():
    table = _uniform(1.0, 2.0)
    # we never settle, they do: a loss; they never settle, we do: a win
    table["smc_rbf_ekf"]["recovery_time_s"] = [math.inf, 0.5]
    table["smc_do"]["recovery_time_s"] = [0.5, math.inf]
    wins = C.claim_beats_smc_do(_s73(table2=table)).numbers["wins"]["smc_do"]
    assert wins["recovery_time_s"] == [False, True]
    # neither settles: a loss, not a tie that counts for us
    table["smc_rbf_ekf"]["recovery_time_s"] = [math.inf, math.inf]
    table["smc_do"]["recovery_time_s"] = [math.inf, math.inf]
    claim = C.claim_beats_smc_do(_s73(table2=table))
    assert claim.numbers["wins"]["smc_do"]["recovery_time_s"] == [False, False]
    assert claim.numbers["wins_count"] == 8 and claim.verdict == PART


@pytest.mark.parametrize(("losses", "verdict"), [(0, REP), (1, PART), (9, PART), (10, NOT)])
def test_7_3_d_all_twenty_comparisons_or_a_majority(losses, verdict):
    # losses split over both baselines: 20 comparisons, a majority is 11
    table = _with_losses(_uniform(1.0, 2.0), min(losses, 5), "smc_do")
    table = _with_losses(table, losses - min(losses, 5), "spc_ffc")
    claim = C.claim_beats_all(_s73(table2=table))
    assert (claim.numbers["wins_count"], claim.numbers["comparisons"]) == (20 - losses, 20)
    assert claim.verdict == verdict


def test_7_3_b_the_per_sample_variant_is_reported_not_graded():
    variant = _uniform(5.0, 2.0)["smc_rbf_ekf"]  # loses every comparison
    claim = C.claim_beats_smc_do(_s73(table2=_uniform(1.0, 2.0), variant_table=variant))
    assert claim.verdict == REP
    assert claim.numbers["per_sample_covariances"]["wins_count"] == 0


@pytest.mark.parametrize(
    ("tv", "hf", "verdict"),
    [
        ((0.999, 0.999), (0.999, 0.1), REP),
        ((0.999, 0.999), (0.999, 1.001), PART),
        ((1.001, 0.5), (0.5, 0.5), PART),
        ((1.0, 0.5), (0.5, 1.0), NOT),  # "below 1": equal is not below
    ],
)
def test_7_3_c_chattering_below_smc_do(tv, hf, verdict):
    s73 = _s73(tv={"smc_do": (2.0, 4.0), "smc_rbf_ekf": (2.0 * tv[0], 4.0 * tv[1])},
               hf={"smc_do": (0.2, 0.4), "smc_rbf_ekf": (0.2 * hf[0], 0.4 * hf[1])})
    assert C.claim_chattering_vs_do(s73).verdict == verdict


def _table2_scaled(factors: dict[tuple[str, str, int], float]) -> dict[str, Any]:
    table = _paper_table2()
    for (key, crit, link), f in factors.items():
        table[key][crit][link] *= f
    return table


def test_7_3_e_table2_values_within_a_factor_two_is_reproduced():
    claim = C.claim_table2_values(_s73(table2=_paper_table2()))
    assert claim.verdict == REP
    assert (claim.numbers["rows_within_factor_2"], claim.numbers["rows_total"]) == (8, 8)
    near = {("smc_do", "recovery_time_s", 1): 1.999, ("spc_ffc", "adjusting_time_s", 0): 0.501}
    assert C.claim_table2_values(_s73(table2=_table2_scaled(near))).verdict == REP


@pytest.mark.parametrize("factor", [2.001, 0.499, math.inf])
def test_7_3_e_one_value_outside_a_factor_two_is_partly(factor):
    # SPC+FFC's recovery time (1.773 s against 0.199 and 0.213 s) stays the
    # largest of its row at any of these factors: the order is kept, the
    # factor of 2 (inf: never settled) is not
    table = _table2_scaled({("spc_ffc", "recovery_time_s", 0): factor})
    claim = C.claim_table2_values(_s73(table2=table))
    assert claim.numbers["rows_within_factor_2"] == 7
    assert claim.numbers["rows_in_paper_order"] == 8
    assert claim.verdict == PART


@pytest.mark.parametrize(("reversed_rows", "verdict"), [(3, PART), (4, NOT)])
def test_7_3_e_a_majority_of_rows_in_the_papers_order(reversed_rows, verdict):
    # swap SMC+RBF+EKF and SPC+FFC in the first rows (adjusting times, then
    # recovery times, which differ by a factor 9: not all rows within a factor
    # 2 any more), so the order decides: 5 of 8 rows in order partly, 4 not
    table = _paper_table2()
    rows = [(c, link) for c in CRITERIA[:4] for link in (0, 1)]
    for crit, link in rows[:reversed_rows]:
        a, b = table["smc_rbf_ekf"][crit][link], table["spc_ffc"][crit][link]
        table["smc_rbf_ekf"][crit][link], table["spc_ffc"][crit][link] = b, a
    claim = C.claim_table2_values(_s73(table2=table))
    assert claim.numbers["rows_in_paper_order"] == 8 - reversed_rows
    assert claim.verdict == verdict


# -- all -----------------------------------------------------------------------------------


def test_every_claim_has_a_rule_tested_here():
    tested = {"7.1-a", "7.1-b", "7.1-c", "7.1-d", "7.1-e", "7.1-f", "7.2-a", "7.2-b",
              "7.2-c", "7.2-d", "7.2-e", "7.3-a", "7.3-b", "7.3-c", "7.3-d", "7.3-e"}
    listed = {cid for group in (C._CLAIMS_71, C._CLAIMS_72, C._CLAIMS_73) for cid, _ in group}
    assert listed == tested


def test_claims_of_a_section_not_run_are_not_evaluated():
    out = C.evaluate_claims(_s71(), None, None)
    verdicts = {c.id: c.verdict for c in out}
    assert {v for k, v in verdicts.items() if not k.startswith("7.1")} == {"not evaluated"}
    assert verdicts["7.1-a"] == NOT  # all-equal stand-in numbers: nothing decreases


# -- the two readings ----------------------------------------------------------------------


def _sampled(scenario: SimpleNamespace, Ts: float = 2e-4, width: float = 0.5) -> SimpleNamespace:
    out = copy.deepcopy(scenario)
    out.reading = "sampled"
    out.config = SimpleNamespace(Ts=Ts, sat_width=width)
    return out


def test_claim_texts_name_the_loop_of_their_reading():
    # 7.1-b "partly": monotone growth below 10 %: the reason names the loop
    per_key = _three("tv", ((1.0, 1.0), (1.01, 1.01), (1.02, 1.02)))
    for key, fields in _three("hf", ((1.0, 1.0), (1.01, 1.01), (1.02, 1.02))).items():
        per_key[key].update(fields)
    cont = C.claim_chattering_grows_with_gain(_s71(**per_key))
    samp = C.claim_chattering_grows_with_gain(_sampled(_s71(**per_key)))
    assert cont.verdict == samp.verdict == PART
    assert "continuous-time loop" in cont.why and "sampled" not in cont.why
    assert "sampled loop (Ts = 0.0002 s, sat width 0.5)" in samp.why
    assert "continuous" not in samp.why


def test_evaluate_claims_sets_the_reading_and_refuses_a_mix():
    s71 = _s71()
    assert {c.reading for c in C.evaluate_claims(s71, None, None)} == {"continuous"}
    sampled = C.evaluate_claims(_sampled(s71), None, None)
    assert {c.reading for c in sampled} == {"sampled"}
    # the rule is the same: same verdicts and numbers on the same numbers
    cont = C.evaluate_claims(s71, None, None)
    assert [(c.verdict, c.numbers) for c in cont] == [(c.verdict, c.numbers) for c in sampled]
    # skipped sections carry the reading they were asked for
    assert {c.reading for c in C.evaluate_claims(None, None, None, reading="sampled")} == {
        "sampled"}
    with pytest.raises(ValueError, match="one reading"):
        C.evaluate_claims(s71, None, None, reading="sampled")
    with pytest.raises(ValueError, match="reading must be"):
        C.evaluate_claims(None, None, None, reading="discrete")
    paired = C.evaluate_readings((s71, None, None), (_sampled(s71), None, None))
    assert [p["continuous"].reading for p in paired] == ["continuous"] * len(paired)
    assert [p["sampled"].reading for p in paired] == ["sampled"] * len(paired)
    assert all(p["sampled"] is None for p in C.evaluate_readings((s71, None, None), None))


def test_7_2_c_in_the_sampled_reading_times_one_discrete_filter_cycle():
    cont = C.claim_ekf_cheaper(_s72())
    samp = C.claim_ekf_cheaper(_sampled(_s72(), Ts=1e-4))
    assert cont.verdict == samp.verdict == REP
    assert "one update-kernel call" in cont.test and "discrete" not in cont.test
    assert "one discrete filter cycle" in samp.test and "Ts = 0.0001 s" in samp.test
