"""Results of a study: the summary, the Parquet/JSON files and the plots, on synthetic tables.

The tables are built here with a seeded generator in the schema the study engine writes (no
simulation); every expected value is computed independently with numpy on the same arrays.
"""

from __future__ import annotations

import json
import math

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402
from matplotlib.collections import PathCollection, PolyCollection  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import PathPatch, Rectangle  # noqa: E402

from fjctl.studies import CONTROLLER_LABELS, plots  # noqa: E402
from fjctl.studies.plots import (  # noqa: E402
    controller_label,
    metric_distributions,
    metric_heatmap,
    outcome_counts,
    pareto_front,
    pareto_indices,
    study_figures,
)
from fjctl.studies.results import (  # noqa: E402
    SCALAR_METRICS,
    read_results,
    summarise,
    write_results,
)

CONTROLLERS = ["smc", "smc_rbf", "smc_rbf_ekf", "smc_do", "spc_ffc"]
#: The statuses of the runs that finished (their metrics measured).
FINISHED = ("ok", "lost_tracking")
EPS = [0.01, 0.04, 0.1]
TS = [0.0, 1e-4, 1e-3]
SAMPLES = 4
PER_LINK = ["rms_e", "max_deviation", "adjusting_time", "recovery_time", "tv_u", "hf_u"]
MARGINS = ["margin_51", "margin_57", "margin_58", "margin_59"]


def synthetic_table(seed: int = 16) -> pd.DataFrame:
    """A grid study (controller x eps_s x Ts x samples) with every outcome and odd value.

    ``smc_do`` diverges in every run of the cell (eps_s = 0.1, Ts = 1e-3); ``spc_ffc`` never
    finishes at all; a few runs of the others lose tracking (finished, with metrics ten times
    larger), diverge or fail at random, and some finished runs have an infinite adjusting
    time (a link that never settles).
    """
    rng = np.random.default_rng(seed)
    rows = []
    run = 0
    for c in CONTROLLERS:
        for cell, (e, ts) in enumerate((e, ts) for e in EPS for ts in TS):
            for s in range(SAMPLES):
                u = rng.random()
                status = ("ok" if u < 0.72 else "lost_tracking" if u < 0.8
                          else "diverged" if u < 0.92 else "failed")
                if c == "spc_ffc" or (c == "smc_do" and e == 0.1 and ts == 1e-3):
                    status = "diverged"
                row = {"run": run, "controller": c, "cell": cell, "sample": s,
                       "chunk": run // 10, "scale_M": rng.uniform(0.7, 1.3), "eps_s": e,
                       "Ts": ts, "noise_seed": int(rng.integers(0, 2**31))}
                for m in PER_LINK:
                    links = rng.lognormal(np.log(1e-3 + 10 * e + 100 * ts), 1.0, size=2)
                    if m == "hf_u":
                        links = np.minimum(links / 10, 1.0)
                    if m == "adjusting_time" and rng.random() < 0.1:
                        links[rng.integers(0, 2)] = np.inf
                    if status == "lost_tracking":
                        links *= 10.0
                    if status not in FINISHED:
                        links[:] = np.nan
                    for i in range(2):
                        row[f"{m}[{i}]"] = float(links[i])
                    row[m] = float(np.max(links))
                for k, m in enumerate(MARGINS):
                    row[m] = float(rng.normal(k, 1.0)) if status in FINISHED else np.nan
                row.update(status=status, reason="" if status == "ok" else f"{status} at t=1",
                           wall_time_s=float(rng.uniform(0.5, 2.0)),
                           evaluations=int(rng.integers(1000, 10**6)), solver="rk45",
                           worker=f"tcp://w{run % 2}")
                rows.append(row)
                run += 1
    table = pd.DataFrame(rows)
    for c in ("run", "cell", "sample", "chunk", "noise_seed", "evaluations"):
        table[c] = table[c].astype(np.int64)
    return table


@pytest.fixture(scope="module")
def table() -> pd.DataFrame:
    return synthetic_table()


def _expected_stats(values: np.ndarray) -> dict:
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return {"count": 0}
    ordered = np.sort(finite)
    n = ordered.size

    def pct(q: float) -> float:  # linear interpolation between order statistics, written out
        h = (n - 1) * q / 100.0
        lo = math.floor(h)
        hi = min(lo + 1, n - 1)
        return float(ordered[lo] + (h - lo) * (ordered[hi] - ordered[lo]))

    return {"count": n, "median": pct(50), "mean": math.fsum(finite) / n, "p5": pct(5),
            "p95": pct(95), "min": float(ordered[0]), "max": float(ordered[-1]),
            "infinite": int(np.isinf(values).sum()), "missing": int(np.isnan(values).sum())}


# --------------------------------------------------------------------------- summary


def test_summary_matches_independent_statistics(table):
    summary = summarise(table)
    assert summary["by"] == ["controller"]
    assert summary["metrics"] == [m for m in SCALAR_METRICS]
    assert [g["key"]["controller"] for g in summary["groups"]] == CONTROLLERS
    controller = table["controller"].to_numpy()
    status = table["status"].to_numpy()
    for group in summary["groups"]:
        mine = controller == group["key"]["controller"]
        assert group["runs"] == int(mine.sum())
        for s in ("ok", "lost_tracking", "diverged", "failed"):
            assert group["statuses"][s] == int(np.sum(mine & (status == s)))
        finished = np.isin(status, FINISHED)
        for m in SCALAR_METRICS:
            got = group["metrics"][m]
            # over the finished runs: those that lost tracking have measured metrics
            want = _expected_stats(table[m].to_numpy()[mine & finished])
            assert got["count"] == want["count"]
            if want["count"] == 0:
                assert all(got[k] is None for k in ("median", "mean", "p5", "p95", "min", "max"))
                continue
            assert got["infinite"] == want["infinite"]
            assert got["missing"] == want["missing"]
            for k in ("median", "mean", "p5", "p95", "min", "max"):
                assert got[k] == pytest.approx(want[k], rel=1e-12, abs=1e-15), (m, k)
    # the random data puts infinities where the statistics must skip them
    assert sum(g["metrics"]["adjusting_time"]["infinite"] for g in summary["groups"]) > 0
    totals = summary["totals"]
    assert totals["runs"] == len(table)
    assert totals["statuses"] == {s: int(np.sum(status == s)) for s in (
        "ok", "lost_tracking", "diverged", "failed")}
    assert totals["statuses"]["lost_tracking"] > 0  # the data has every outcome
    assert totals["wall_time_s"] == pytest.approx(math.fsum(table["wall_time_s"]), rel=1e-12)
    # plain JSON: no NaN or infinity anywhere (the group that never finished gives None)
    text = json.dumps(summary, allow_nan=False)
    assert json.loads(text) == summary
    spc = next(g for g in summary["groups"] if g["key"]["controller"] == "spc_ffc")
    assert spc["statuses"]["ok"] == 0 and spc["metrics"]["rms_e"]["median"] is None


def test_summary_by_two_columns_and_per_link_metric(table):
    summary = summarise(table, metrics=["rms_e[1]"], by=("controller", "Ts"))
    assert summary["metrics"] == ["rms_e[1]"]
    assert len(summary["groups"]) == len(CONTROLLERS) * len(TS)
    assert sum(g["runs"] for g in summary["groups"]) == len(table)
    g = next(g for g in summary["groups"] if g["key"] == {"controller": "smc_rbf", "Ts": 1e-4})
    mine = ((table["controller"] == "smc_rbf") & (table["Ts"] == 1e-4)
            & table["status"].isin(FINISHED))
    assert g["metrics"]["rms_e[1]"]["median"] == pytest.approx(
        float(np.median(table.loc[mine, "rms_e[1]"])), rel=1e-12)


def test_summary_group_without_value_is_null(table):
    # a parameter that some runs lack (NaN) forms its own group, keyed None in the JSON
    odd = table.copy()
    odd.loc[odd["controller"] == "smc", "Ts"] = np.nan
    summary = summarise(odd, metrics="rms_e", by=("controller", "Ts"))
    json.dumps(summary, allow_nan=False)
    keys = [g["key"] for g in summary["groups"]]
    assert {"controller": "smc", "Ts": None} in keys
    assert sum(g["runs"] for g in summary["groups"]) == len(odd)


def test_summary_bad_input(table):
    with pytest.raises(ValueError, match="'no_such_metric'"):
        summarise(table, metrics=["no_such_metric"])
    with pytest.raises(ValueError, match="empty"):
        summarise(table.iloc[:0])
    with pytest.raises(ValueError, match="'payload'"):
        summarise(table, by="payload")
    with pytest.raises(ValueError, match="'wall_time_s'"):
        summarise(table.drop(columns="wall_time_s"))
    with pytest.raises(TypeError, match="'solver'"):
        summarise(table, metrics="solver")
    with pytest.raises(TypeError, match="DataFrame"):
        summarise(table.to_dict())
    odd = table.copy()
    odd.loc[3, "status"] = "done"
    with pytest.raises(ValueError, match="'done'"):
        summarise(odd)


# --------------------------------------------------------------------------- files


def test_parquet_and_json_round_trip_exact(table, tmp_path):
    summary = summarise(table)
    paths = write_results(table, summary, tmp_path / "study" / "results")
    assert paths["runs"].name == "runs.parquet" and paths["summary"].name == "summary.json"
    text = paths["summary"].read_text()
    assert text.startswith('{\n  "by"')  # indent 2, keys sorted
    back, summary_back = read_results(tmp_path / "study" / "results")
    assert list(back.columns) == list(table.columns)
    assert back.dtypes.to_dict() == table.dtypes.to_dict()
    pd.testing.assert_frame_equal(back, table, check_exact=True)
    for c in table.columns:  # NaN and inf in the same places, floats bit for bit
        a, b = table[c].to_numpy(), back[c].to_numpy()
        if a.dtype.kind == "f":
            assert np.array_equal(a.view(np.int64), b.view(np.int64)), c
    assert summary_back == summary
    # the index is not written: a filtered table comes back numbered 0..N-1
    part = table[table["status"] == "ok"]
    write_results(part, summarise(part), tmp_path / "part")
    back, _ = read_results(tmp_path / "part")
    assert list(back.columns) == list(part.columns)
    assert back.index.equals(pd.RangeIndex(len(part)))
    pd.testing.assert_frame_equal(back, part.reset_index(drop=True), check_exact=True)


def test_files_bad_input(table, tmp_path):
    summary = summarise(table)
    a_file = tmp_path / "a_file"
    a_file.write_text("")
    with pytest.raises(ValueError, match="not a directory"):
        write_results(table, summary, a_file)
    with pytest.raises(ValueError, match="not a directory"):
        read_results(a_file)
    with pytest.raises(ValueError, match="'worker'"):
        write_results(table.drop(columns="worker"), summary, tmp_path / "x")
    with pytest.raises(ValueError, match="NaN"):
        write_results(table, {"median": float("nan")}, tmp_path / "x")
    with pytest.raises(FileNotFoundError, match="summary.json"):
        write_results(table, summary, tmp_path / "y")
        (tmp_path / "y" / "summary.json").unlink()
        read_results(tmp_path / "y")
    with pytest.raises(FileNotFoundError, match="no such"):
        read_results(tmp_path / "nowhere")


# --------------------------------------------------------------------------- Pareto


def brute_force_front(x: np.ndarray, y: np.ndarray) -> list[int]:
    front = []
    for i in range(x.size):
        if np.isnan(x[i]) or np.isnan(y[i]):
            continue
        dominated = any(
            not (np.isnan(x[j]) or np.isnan(y[j]))
            and x[j] <= x[i] and y[j] <= y[i] and (x[j] < x[i] or y[j] < y[i])
            for j in range(x.size))
        if not dominated:
            front.append(i)
    return front


@pytest.mark.parametrize("seed", range(12))
def test_pareto_indices_against_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 60))
    # small integer ranges give many ties in x, in y and of whole points
    x = rng.integers(0, 8, size=n).astype(float)
    y = rng.integers(0, 8, size=n).astype(float)
    for arr in (x, y):
        arr[rng.random(n) < 0.1] = np.nan
        arr[rng.random(n) < 0.05] = np.inf
    got = pareto_indices(x, y)
    assert got.dtype == np.intp
    assert got.tolist() == brute_force_front(x, y)


def test_pareto_indices_edge_cases():
    assert pareto_indices([np.inf, np.inf], [np.inf, 1.0]).tolist() == [1]
    assert pareto_indices([np.inf], [np.inf]).tolist() == [0]
    assert pareto_indices([2.0, 2.0], [1.0, 1.0]).tolist() == [0, 1]
    assert pareto_indices([np.nan], [1.0]).tolist() == []
    with pytest.raises(ValueError, match="same length"):
        pareto_indices([1.0, 2.0], [1.0])
    with pytest.raises(ValueError, match="1-D"):
        pareto_indices([[1.0]], [[1.0]])


# --------------------------------------------------------------------------- plots


def _text(fig: Figure) -> list[str]:
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def test_distributions_box_and_violin(table):
    fig = metric_distributions(table, "rms_e")
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    ax = fig.axes[0]
    with_data = [c for c in CONTROLLERS
                 if ((table["controller"] == c) & table["status"].isin(FINISHED)).any()]
    assert len([p for p in ax.patches if isinstance(p, PathPatch)]) == len(with_data)
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert len(labels) == len(CONTROLLERS)
    for c, label in zip(CONTROLLERS, labels, strict=True):
        assert label.split("\n")[0] == CONTROLLER_LABELS[c]
        for status in ("lost_tracking", "diverged", "failed"):
            n = int(((table["controller"] == c) & (table["status"] == status)).sum())
            assert (f"{n} {status.replace('_', ' ')}" in label.split("\n")) == (n > 0)
    assert "lost tracking" in "".join(labels)
    assert ax.get_yscale() == "linear"

    fig = metric_distributions(table, "tv_u", kind="violin", log=True)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    assert len([c for c in ax.collections if isinstance(c, PolyCollection)]) == len(with_data)

    given = Figure()
    axes = given.subplots(1, 2)
    assert metric_distributions(table, "hf_u", ax=axes[1]) is given


def test_distributions_bad_input(table):
    with pytest.raises(ValueError, match="'rms'"):
        metric_distributions(table, "rms")
    with pytest.raises(ValueError, match="empty"):
        metric_distributions(table.iloc[:0], "rms_e")
    with pytest.raises(ValueError, match="kind"):
        metric_distributions(table, "rms_e", kind="bar")
    with pytest.raises(ValueError, match="'margin_51'"):  # negative margins on a log scale
        metric_distributions(table, "margin_51", log=True)


def test_heatmap_panels_values_and_diverged_cells(table):
    fig = metric_heatmap(table, "rms_e")
    panels = [ax for ax in fig.axes if ax.images]
    assert len(panels) == len(CONTROLLERS)
    assert [ax.get_title() for ax in panels] == [CONTROLLER_LABELS[c] for c in CONTROLLERS]
    by_title = {ax.get_title(): ax for ax in panels}
    ok = table["status"].isin(FINISHED)
    for c in ("smc", "smc_do"):
        ax = by_title[controller_label(c)]
        grid = ax.images[0].get_array()
        assert grid.shape == (len(TS), len(EPS))
        for i, ts in enumerate(TS):
            for j, e in enumerate(EPS):
                cell = (table["controller"] == c) & (table["eps_s"] == e) & (table["Ts"] == ts)
                v = table.loc[cell & ok, "rms_e"].to_numpy()
                v = v[np.isfinite(v)]
                if v.size:
                    assert grid[i, j] == pytest.approx(float(np.median(v)), rel=1e-12)
                else:
                    assert np.ma.is_masked(grid[i, j]) or np.isnan(grid[i, j])
    # smc_do's cell (eps_s = 0.1, Ts = 1e-3) diverged in every run: hatched and marked
    ax = by_title["SMC+DO"]
    marked = [(t.get_position(), t.get_text()) for t in ax.texts if t.get_text() == "diverged"]
    assert (EPS.index(0.1), TS.index(1e-3)) in [tuple(p) for p, _ in marked]
    assert any(isinstance(p, Rectangle) and p.get_hatch() for p in ax.patches)
    # spc_ffc never finished: all of its cells are marked
    assert sum(t.get_text() == "diverged" for t in by_title["SPC+FFC"].texts) == len(EPS) * len(TS)

    one = metric_heatmap(table, "tv_u", controller="smc_rbf", agg="mean", log=True)
    assert len([ax for ax in one.axes if ax.images]) == 1


def test_heatmap_counts_the_runs_that_lost_tracking(table):
    fig = metric_heatmap(table, "rms_e", controller="smc")
    ax = next(a for a in fig.axes if a.images)
    lost = table["status"] == "lost_tracking"
    for i, ts in enumerate(TS):
        for j, e in enumerate(EPS):
            cell = (table["controller"] == "smc") & (table["eps_s"] == e) & (table["Ts"] == ts)
            n = int((cell & lost).sum())
            texts = [t.get_text() for t in ax.texts if tuple(t.get_position()) == (j, i)]
            assert any(f"{n} lost" in t for t in texts) == (n > 0), (e, ts, texts)


def test_outcome_counts_stack_every_status_per_controller(table):
    fig = outcome_counts(table)
    ax = fig.axes[0]
    bars = [p for p in ax.patches if isinstance(p, Rectangle)]
    # one bar per controller and status, in the order of the statuses (zero-height included)
    statuses = ("ok", "lost_tracking", "diverged", "failed")
    assert len(bars) == len(CONTROLLERS) * len(statuses)
    for k, status in enumerate(statuses):
        for i, c in enumerate(CONTROLLERS):
            n = int(((table["controller"] == c) & (table["status"] == status)).sum())
            assert bars[k * len(CONTROLLERS) + i].get_height() == n
    # the stacks add up to each controller's runs
    for i, c in enumerate(CONTROLLERS):
        total = sum(bars[k * len(CONTROLLERS) + i].get_height() for k in range(len(statuses)))
        assert total == int((table["controller"] == c).sum())
    assert [t.get_text() for t in ax.get_legend().get_texts()] == [
        "ok", "lost tracking", "diverged", "failed"]
    assert ax.get_title() == f"Outcomes of {len(table)} runs"
    with pytest.raises(ValueError, match="'payload'"):
        outcome_counts(table, by="payload")


def test_heatmap_bad_input(table):
    with pytest.raises(ValueError, match="'sat_width'"):
        metric_heatmap(table, "rms_e", x="sat_width")
    with pytest.raises(ValueError, match="different"):
        metric_heatmap(table, "rms_e", x="Ts", y="Ts")
    with pytest.raises(ValueError, match="agg"):
        metric_heatmap(table, "rms_e", agg="mode")
    with pytest.raises(ValueError, match="'smc_x'"):
        metric_heatmap(table, "rms_e", controller="smc_x")
    with pytest.raises(ValueError, match="controllers"):
        metric_heatmap(table, "rms_e", ax=Figure().add_subplot())


def test_pareto_front_plot(table):
    fig = pareto_front(table, log=True)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log" and ax.get_yscale() == "log"
    with_data = [c for c in CONTROLLERS
                 if ((table["controller"] == c) & table["status"].isin(FINISHED)).any()]
    scatters = [c for c in ax.collections if isinstance(c, PathCollection)]
    lines = [ln for ln in ax.lines if isinstance(ln, Line2D)]
    assert len(scatters) == len(lines) == len(with_data)
    for c, line in zip(with_data, lines, strict=True):
        mine = table[(table["controller"] == c) & table["status"].isin(FINISHED)]
        x, y = mine["rms_e"].to_numpy(), mine["tv_u"].to_numpy()
        front = brute_force_front(x, y)
        order = sorted(front, key=lambda i: (x[i], y[i]))
        assert np.array_equal(line.get_xdata(), x[order])
        assert np.array_equal(line.get_ydata(), y[order])
        assert np.all(np.diff(y[order]) <= 0)  # a front descends
    with pytest.raises(ValueError, match="'tv'"):
        pareto_front(table, chattering="tv")


def test_study_figures_written(table, tmp_path):
    paths = study_figures(table, tmp_path, metrics=["rms_e", "tv_u", "margin_57"])
    names = [p.name for p in paths]
    assert names == ["outcomes.png", "distribution_rms_e.png", "distribution_tv_u.png",
                     "distribution_margin_57.png", "heatmap_rms_e.png", "heatmap_tv_u.png",
                     "pareto_front.png"]
    for p in paths:
        assert p.parent == tmp_path / "figures"
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # one Ts only: no heatmaps
    flat = table[table["Ts"] == 0.0]
    names = [p.name for p in study_figures(flat, tmp_path / "flat", metrics=["rms_e[0]"])]
    assert names == ["outcomes.png", "distribution_rms_e_0.png", "pareto_front.png"]
    with pytest.raises(ValueError, match="'nope'"):
        study_figures(table, tmp_path, metrics=["nope"])


def test_study_figures_facet_other_grid_parameters(table, tmp_path, monkeypatch):
    # a second grid parameter (a width of 1 or 0.001, alternating by run): one set of
    # heatmaps per width, each the median over that width's runs only
    wide = table.assign(sat_width=np.where(table["run"] % 2 == 0, 1.0, 1e-3))
    seen = []
    real = plots.metric_heatmap

    def spy(part, metric, **kwargs):
        seen.append((sorted(part["sat_width"].unique()), metric))
        return real(part, metric, **kwargs)

    monkeypatch.setattr(plots, "metric_heatmap", spy)
    names = [p.name for p in study_figures(wide, tmp_path, metrics=["rms_e"],
                                            facets=["sat_width", "eps_s"])]
    assert names == ["outcomes.png", "distribution_rms_e.png",
                     "heatmap_rms_e_sat_width=0.001.png",
                     "heatmap_rms_e_sat_width=1.png", "pareto_front.png"]
    assert seen == [([1e-3], "rms_e"), ([1.0], "rms_e")]
    with pytest.raises(ValueError, match="facet 'nope'"):
        study_figures(wide, tmp_path, metrics=["rms_e"], facets=["nope"])


def test_controller_labels():
    assert [controller_label(c) for c in CONTROLLERS] == ["SMC", "SMC+RBF", "SMC+RBF+EKF",
                                                         "SMC+DO", "SPC+FFC"]
    assert controller_label("my_law") == "my_law"
