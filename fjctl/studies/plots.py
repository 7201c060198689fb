"""Plots of a study's results table: distributions, (eps_s, Ts) heatmaps, the Pareto front.

Every function draws on a :class:`matplotlib.figure.Figure` built directly (rendered by the
Agg canvas on save), so nothing here touches pyplot's global state or the user's backend and
nothing is shown. Each takes an optional ``ax`` to draw into an existing figure and returns
the figure. Statistics are over the finished runs (status ``"ok"`` or ``"lost_tracking"``:
a run that lost tracking has real metrics, the damage); the runs that lost tracking,
diverged or failed are counted on the plot rather than dropped silently, and
:func:`outcome_counts` draws every status per group.

The table is the one described in :mod:`fjctl.studies.results`.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pandas as pd
from matplotlib.axes import Axes
from matplotlib.colors import LogNorm, Normalize
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from numpy.typing import ArrayLike, NDArray

from .results import (
    FINISHED_STATUSES,
    MARGIN_METRICS,
    check_table,
    group_order_key,
    metric_columns,
)

# the controllers' names in the paper; a name not listed is shown as is
from .scenario import CONTROLLER_LABELS, STATUSES

__all__ = [
    "controller_label",
    "metric_distributions",
    "metric_heatmap",
    "outcome_counts",
    "pareto_front",
    "pareto_indices",
    "study_figures",
]

#: Axis labels of the metrics, with their units.
_METRIC_LABELS = {
    "rms_e": "RMS tracking error (rad)",
    "max_deviation": "maximum deviation (rad)",
    "adjusting_time": "adjusting time (s)",
    "recovery_time": "recovery time (s)",
    "tv_u": "total variation rate of u (N m/s)",
    "hf_u": "power share of u above the cutoff",
    "margin_51": "margin of (51)",
    "margin_57": "margin of (57)",
    "margin_58": "margin of (58)",
    "margin_59": "margin of (59)",
}
_PARAMETER_LABELS = {"eps_s": r"$\epsilon_s$", "Ts": "Ts (s)", "sat_width": "width of sat"}
_AGGREGATES: dict[str, Callable[[NDArray[np.float64]], Any]] = {
    "median": np.median, "mean": np.mean, "min": np.min, "max": np.max,
}
_PER_LINK = re.compile(r"^(?P<name>.+)\[(?P<link>\d+)\]$")


def controller_label(name: Any) -> str:
    """Display name of a controller (``"smc_rbf"`` -> ``"SMC+RBF"``); unknown names as is.

    The names are those of :data:`fjctl.studies.CONTROLLER_LABELS`.

    Parameters
    ----------
    name : object
        The controller's name in the table.

    Returns
    -------
    str
        Its label.
    """
    return CONTROLLER_LABELS.get(str(name), str(name))


def _metric_label(metric: str) -> str:
    match = _PER_LINK.match(metric)
    if match and match["name"] in _METRIC_LABELS:
        return f"{_METRIC_LABELS[match['name']]}, link {int(match['link']) + 1}"
    label = _METRIC_LABELS.get(metric, metric)
    return label + ", worst link" if metric in _METRIC_LABELS and metric not in MARGIN_METRICS \
        else label


def _group_label(column: str, value: Any) -> str:
    if column == "controller":
        return controller_label(value)
    return f"{column} = {value:g}" if isinstance(value, (float, np.floating)) else \
        f"{column} = {value}"


def _check_metric(table: pd.DataFrame, metric: Any, name: str = "metric") -> str:
    if not isinstance(metric, str):
        raise TypeError(f"{name} must be a column name (str), got {metric!r}")
    if metric not in table.columns:
        raise ValueError(f"{name} {metric!r} is not a column of the table; metric columns "
                         f"present: {metric_columns(table, per_link=True)}")
    column = table[metric]
    if not pd.api.types.is_numeric_dtype(column) or pd.api.types.is_bool_dtype(column):
        raise TypeError(f"{name} {metric!r} must be a numeric column, got dtype {column.dtype}")
    return metric


def _check_column(table: pd.DataFrame, column: Any, name: str) -> str:
    if not isinstance(column, str):
        raise TypeError(f"{name} must be a column name (str), got {column!r}")
    if column not in table.columns:
        raise ValueError(f"{name} {column!r} is not a column of the table")
    return column


def _ordered(table: pd.DataFrame, column: str) -> list[Any]:
    values = list(pd.unique(table[column]))
    return sorted(values, key=lambda v: group_order_key(column, v))


def _figure_and_axes(ax: Axes | None, figsize: tuple[float, float]) -> tuple[Figure, Axes]:
    if ax is None:
        fig = Figure(figsize=figsize, layout="constrained")
        return fig, fig.add_subplot()
    if not isinstance(ax, Axes):
        raise TypeError(f"ax must be a matplotlib Axes or None, got {type(ax).__name__}")
    # the root figure: an Axes of a sub-figure draws there, the whole figure is returned
    root = ax.get_figure(root=True)
    if not isinstance(root, Figure):
        raise ValueError("ax must belong to a figure")
    return root, ax


def _ok(table: pd.DataFrame) -> pd.Series:
    """The finished runs: those with measured metrics (``"ok"`` or ``"lost_tracking"``)."""
    return table["status"].astype(str).isin(FINISHED_STATUSES)


#: Colours of the statuses in :func:`outcome_counts`.
_STATUS_COLOURS = {"ok": "tab:green", "lost_tracking": "tab:orange", "diverged": "tab:red",
                   "failed": "0.45"}


def outcome_counts(table: pd.DataFrame, *, by: str = "controller",
                   ax: Axes | None = None) -> Figure:
    """Stacked bars of the runs of each status (:data:`~fjctl.studies.scenario.STATUSES`) per group.

    Parameters
    ----------
    table : pandas.DataFrame
        Results table with ``status`` and ``by``.
    by : str
        Grouping column; controllers are labelled with :data:`CONTROLLER_LABELS`.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        One bar segment (a Rectangle) per status and group, the statuses in the order of
        :data:`~fjctl.studies.scenario.STATUSES` stacked from the bottom (zero height for a
        status a group has no run of); each segment with runs is labelled with its count,
        and the legend lists every status.

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame or ``ax`` is not an Axes.
    ValueError
        If the table is empty, ``by`` is not a column, or a status is unknown.
    """
    check_table(table, ("status",))
    by = _check_column(table, by, "by")
    groups = _ordered(table, by)
    fig, axes = _figure_and_axes(ax, (max(4.0, 1.3 * len(groups) + 2.5), 4.0))
    bottom = np.zeros(len(groups))
    status = table["status"].astype(str)
    for s in STATUSES:
        counts = np.array([int(np.count_nonzero((table[by] == g) & (status == s)))
                           for g in groups], dtype=float)
        bars = axes.bar(range(len(groups)), counts, bottom=bottom, color=_STATUS_COLOURS[s],
                        label=s.replace("_", " "), width=0.6)
        for rect, n in zip(bars, counts, strict=True):
            if n:
                axes.text(rect.get_x() + rect.get_width() / 2, rect.get_y() + n / 2,
                          f"{int(n)}", ha="center", va="center", fontsize=7)
        bottom += counts
    axes.set_xticks(range(len(groups)), [_group_label(by, g) for g in groups], fontsize=8)
    axes.set_ylabel("runs")
    axes.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    axes.set_title(f"Outcomes of {len(table)} run{'s' if len(table) != 1 else ''}",
                   fontsize=10)
    return fig


def _positive_or_raise(values: NDArray[np.float64], metric: str) -> None:
    if values.size and np.min(values) <= 0.0:
        raise ValueError(f"log=True needs positive values of {metric!r}; its smallest value "
                         f"is {np.min(values):g}")


def _check_flag(value: Any, name: str) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a bool, got {value!r}")
    return bool(value)


def metric_distributions(
    table: pd.DataFrame,
    metric: str,
    *,
    by: str = "controller",
    kind: Literal["box", "violin"] = "box",
    log: bool = False,
    ax: Axes | None = None,
) -> Figure:
    """Box or violin plot of a metric per group (per controller) over the finished runs.

    The finished runs are those ``"ok"`` and those that lost tracking (their metrics are
    measured). Under each group's label the runs that lost tracking are counted, the runs
    that did not give a value (those that diverged or failed) and finished runs whose value
    is infinite (a link that never settles) or missing. A group without a single finite
    value keeps its label and draws nothing.

    Parameters
    ----------
    table : pandas.DataFrame
        Results table with ``status``, ``by`` and ``metric``.
    metric : str
        Metric column (``"rms_e"``, ``"tv_u[1]"``, ``"margin_57"`` ...).
    by : str
        Grouping column; controllers are labelled with :data:`CONTROLLER_LABELS`.
    kind : {"box", "violin"}
        Kind of plot. Boxes show the median, quartiles and whiskers at 1.5 IQR; violins a
        kernel density estimate with the median marked.
    log : bool
        Logarithmic value axis (needs positive values).
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        The figure holding the plot: one box (a PathPatch) per group with at least one
        finite value, or one violin body per group whose values are not all equal.

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame, ``metric`` is not numeric, ``log`` is not a bool or
        ``ax`` is not an Axes.
    ValueError
        If the table is empty, ``metric`` or ``by`` is not a column (named), ``kind`` is
        unknown, or ``log`` is set and a value is not positive.
    """
    check_table(table, ("status",))
    metric = _check_metric(table, metric)
    by = _check_column(table, by, "by")
    if kind not in ("box", "violin"):
        raise ValueError(f"kind must be 'box' or 'violin', got {kind!r}")
    log = _check_flag(log, "log")
    groups = _ordered(table, by)
    fig, axes = _figure_and_axes(ax, (max(4.0, 1.3 * len(groups) + 1.5), 4.0))
    ok = _ok(table)
    data, positions, labels = [], [], []
    for i, g in enumerate(groups):
        part = table[table[by] == g]
        part_ok = ok[part.index]
        values = part.loc[part_ok, metric].to_numpy(dtype=np.float64)
        finite = values[np.isfinite(values)]
        notes = [f"{n} {s.replace('_', ' ')}" for s in STATUSES[1:]
                 if (n := int(np.count_nonzero(part["status"].astype(str) == s)))]
        if n_inf := int(np.count_nonzero(np.isinf(values))):
            notes.append(f"{n_inf} infinite")
        if n_nan := int(np.count_nonzero(np.isnan(values))):
            notes.append(f"{n_nan} without value")
        labels.append("\n".join([_group_label(by, g), *notes]))
        if finite.size:
            data.append(finite)
            positions.append(i)
    if log:
        _positive_or_raise(np.concatenate(data) if data else np.empty(0), metric)
    if data:
        if kind == "box":
            axes.boxplot(data, positions=positions, widths=0.6, patch_artist=True,
                         boxprops={"facecolor": "tab:blue", "alpha": 0.35},
                         medianprops={"color": "k"}, flierprops={"markersize": 3})
        else:
            # equal values have no density to estimate: a group without spread is drawn as
            # a line at its value instead of a violin
            spread = [k for k, d in enumerate(data) if np.ptp(d) > 0]
            if spread:
                axes.violinplot([data[k] for k in spread], positions=[positions[k] for k in spread],
                                widths=0.8, showmedians=True, showextrema=False)
            for k in sorted(set(range(len(data))) - set(spread)):
                axes.hlines(data[k][0], positions[k] - 0.3, positions[k] + 0.3, color="tab:blue")
    axes.set_xticks(range(len(groups)), labels, fontsize=8)
    axes.set_xlim(-0.6, len(groups) - 0.4)
    if log:
        axes.set_yscale("log")
    axes.set_ylabel(_metric_label(metric))
    axes.grid(True, axis="y", alpha=0.3)
    n_ok = int(ok.sum())
    axes.set_title(f"{_metric_label(metric)} over {n_ok} finished "
                   f"run{'s' if n_ok != 1 else ''}", fontsize=10)
    return fig


def _tick(column: str, value: float) -> str:
    if column == "Ts" and value == 0.0:
        return "cont."  # Ts = 0 marks a continuous-time loop
    return f"{value:g}"


def metric_heatmap(
    table: pd.DataFrame,
    metric: str,
    *,
    x: str = "eps_s",
    y: str = "Ts",
    controller: str | None = None,
    agg: Literal["median", "mean", "min", "max"] = "median",
    log: bool = False,
    ax: Axes | None = None,
) -> Figure:
    """Annotated heatmap of a metric's aggregate per ``(x, y)`` cell, one panel per controller.

    Each cell shows the aggregate of the metric over the cell's finished runs with a finite
    value, and "<k> lost" under it when k of its runs lost tracking. A cell with none is
    hatched and marked "diverged" when its runs diverged or failed, "no value" when its
    finished runs gave no finite value, and "no run" when the study
    has no run there. All panels share the grid (the values of ``x`` and ``y`` in the whole
    table) and the colour scale. ``Ts = 0`` (a continuous-time loop) is labelled "cont.".

    Parameters
    ----------
    table : pandas.DataFrame
        Results table with ``status``, ``controller``, ``x``, ``y`` and ``metric``.
    metric : str
        Metric column.
    x, y : str
        Numeric parameter columns of the two axes (default the switching gain ``eps_s`` of
        the slow law (22) and the sampling period ``Ts``).
    controller : str, optional
        One controller's panel; default one panel per controller in the table.
    agg : {"median", "mean", "min", "max"}
        Aggregate over a cell's runs.
    log : bool
        Logarithmic colour scale (needs positive values).
    ax : matplotlib.axes.Axes, optional
        Axes to draw a single panel into (with ``controller``, or a table of one controller).

    Returns
    -------
    matplotlib.figure.Figure
        One image per panel and a shared colour bar.

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame, ``metric``, ``x`` or ``y`` is not numeric, or ``ax``
        is not an Axes.
    ValueError
        If the table is empty, a column is missing (named), ``x`` equals ``y``, ``x`` or
        ``y`` has NaN, ``agg`` is unknown, ``controller`` has no run, several panels are
        asked for with one ``ax``, or ``log`` is set and a value is not positive.
    """
    check_table(table, ("status", "controller"))
    metric = _check_metric(table, metric)
    x = _check_metric(table, x, "x")
    y = _check_metric(table, y, "y")
    if x == y:
        raise ValueError(f"x and y must be different columns, both are {x!r}")
    for name, column in (("x", x), ("y", y)):
        if table[column].isna().any():
            raise ValueError(f"{name} column {column!r} has NaN: every run needs a value")
    if agg not in _AGGREGATES:
        raise ValueError(f"agg must be one of {sorted(_AGGREGATES)}, got {agg!r}")
    log = _check_flag(log, "log")
    controllers = _ordered(table, "controller")
    if controller is not None:
        if controller not in controllers:
            raise ValueError(f"controller {controller!r} has no run in the table; present: "
                             f"{[str(c) for c in controllers]}")
        controllers = [controller]
    if ax is not None and len(controllers) > 1:
        raise ValueError(f"ax holds one panel but the table has {len(controllers)} "
                         "controllers: pass controller=, or ax=None for one panel each")
    xs = np.sort(pd.unique(table[x]).astype(np.float64))
    ys = np.sort(pd.unique(table[y]).astype(np.float64))
    reduce = _AGGREGATES[agg]
    ok = _ok(table)
    values = np.full((len(controllers), ys.size, xs.size), np.nan)
    marks: dict[tuple[int, int, int], str] = {}
    for p, c in enumerate(controllers):
        mine = table["controller"] == c
        for i, yv in enumerate(ys):
            for j, xv in enumerate(xs):
                cell = mine & (table[x] == xv) & (table[y] == yv)
                v = table.loc[cell & ok, metric].to_numpy(dtype=np.float64)
                v = v[np.isfinite(v)]
                if v.size:
                    values[p, i, j] = float(reduce(v))
                    lost = int(np.count_nonzero(cell & (table["status"].astype(str)
                                                        == "lost_tracking")))
                    if lost:
                        marks[p, i, j] = f"{lost} lost"
                elif not cell.any():
                    marks[p, i, j] = "no run"
                elif (cell & ok).any():
                    marks[p, i, j] = "no value"
                else:
                    marks[p, i, j] = "diverged"
    finite = values[np.isfinite(values)]
    if log:
        _positive_or_raise(finite, metric)
    if finite.size == 0:
        norm: Normalize = Normalize(0.0, 1.0)
    elif log:
        norm = LogNorm(finite.min(), finite.max() if finite.max() > finite.min()
                       else finite.min() * 10.0)
    else:
        lo, hi = finite.min(), finite.max()
        norm = Normalize(lo, hi if hi > lo else lo + max(abs(lo), 1.0))
    if ax is None:
        # at most three panels a row, so that five controllers still fit a page
        ncol = min(3, len(controllers))
        nrow = -(-len(controllers) // ncol)
        fig = Figure(figsize=(ncol * (0.75 * xs.size + 1.6) + 1.2, nrow * (0.45 * ys.size + 2.0)),
                     layout="constrained")
        grid = fig.subplots(nrow, ncol, squeeze=False).ravel()
        for extra in grid[len(controllers):]:
            extra.remove()
        panels = list(grid[:len(controllers)])
    else:
        fig, single = _figure_and_axes(ax, (4.0, 3.0))
        panels = [single]
    image = None
    for p, (c, axes) in enumerate(zip(controllers, panels, strict=True)):
        image = axes.imshow(values[p], origin="lower", aspect="auto", norm=norm, cmap="viridis")
        for i in range(ys.size):
            for j in range(xs.size):
                v = values[p, i, j]
                if np.isfinite(v):
                    # dark text on the bright end of viridis, light on the dark end
                    shade = float(norm(v))
                    note = f"\n{marks[p, i, j]}" if (p, i, j) in marks else ""
                    axes.text(j, i, f"{v:.3g}{note}", ha="center", va="center", fontsize=7,
                              color="k" if shade > 0.6 else "w")
                else:
                    axes.add_patch(Rectangle((j - 0.5, i - 0.5), 1.0, 1.0, fill=False,
                                             hatch="///", edgecolor="0.5", lw=0.0))
                    axes.text(j, i, marks[p, i, j], ha="center", va="center", fontsize=7,
                              color="crimson")
        axes.set_xticks(range(xs.size), [_tick(x, v) for v in xs], fontsize=8)
        axes.set_yticks(range(ys.size), [_tick(y, v) for v in ys], fontsize=8)
        axes.set_xlabel(_PARAMETER_LABELS.get(x, x))
        axes.set_ylabel(_PARAMETER_LABELS.get(y, y))
        axes.set_title(controller_label(c), fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=panels, label=f"{agg} of {_metric_label(metric)}")
    return fig


def pareto_indices(x: ArrayLike, y: ArrayLike) -> NDArray[np.intp]:
    """Indices of the non-dominated points when both coordinates are minimised.

    Point ``i`` is dominated when some ``j`` has ``x[j] <= x[i]`` and ``y[j] <= y[i]`` with
    at least one inequality strict. Equal points do not dominate each other: all copies of a
    point on the front are returned. Points with a NaN coordinate are ignored (neither on the
    front nor dominating); infinities compare as usual.

    Parameters
    ----------
    x, y : array_like, shape (n,)
        The two criteria, e.g. tracking error and chattering.

    Returns
    -------
    numpy.ndarray of intp
        Indices into ``x`` of the front, ascending.

    Raises
    ------
    ValueError
        If ``x`` or ``y`` is not 1-D or not real numbers, or their lengths differ.

    Examples
    --------
    >>> pareto_indices([1.0, 2.0, 2.0, 3.0, 1.0], [3.0, 1.0, 2.0, 0.5, 3.0]).tolist()
    [0, 1, 3, 4]
    """
    try:
        xa = np.asarray(x, dtype=np.float64)
        ya = np.asarray(y, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"x and y must be real numbers: {exc}") from exc
    if xa.ndim != 1 or ya.ndim != 1:
        raise ValueError(f"x and y must be 1-D, got shapes {xa.shape} and {ya.shape}")
    if xa.size != ya.size:
        raise ValueError(f"x and y must have the same length, got {xa.size} and {ya.size}")
    valid = np.flatnonzero(~(np.isnan(xa) | np.isnan(ya)))
    if valid.size == 0:
        return np.empty(0, dtype=np.intp)
    # Sweep in increasing x (y breaking ties): within a block of equal x only the points of
    # the block's least y can survive, and they do when that y is below every y of strictly
    # smaller x (a point of smaller x and equal y dominates them).
    order = valid[np.lexsort((ya[valid], xa[valid]))]
    xs, ys = xa[order], ya[order]
    starts = np.flatnonzero(np.r_[True, xs[1:] != xs[:-1]])
    stops = np.r_[starts[1:], xs.size]
    front: list[NDArray[np.intp]] = []
    best = np.inf
    first = True
    for a, b in zip(starts, stops, strict=True):
        low = ys[a]  # the block is sorted by y
        if first or low < best:
            front.append(order[a:b][ys[a:b] == low])
            best = low
        first = False
    return np.sort(np.concatenate(front)).astype(np.intp)


def pareto_front(
    table: pd.DataFrame,
    *,
    tracking: str = "rms_e",
    chattering: str = "tv_u",
    by: str = "controller",
    log: bool = False,
    ax: Axes | None = None,
) -> Figure:
    """Tracking against chattering: every finished run, and each group's Pareto front.

    Each finished run with finite values of both criteria is a point coloured by its group
    (controller); the group's non-dominated runs (:func:`pareto_indices`, both criteria
    minimised) are joined by a step line, the boundary of the region they dominate.

    Parameters
    ----------
    table : pandas.DataFrame
        Results table with ``status``, ``by``, ``tracking`` and ``chattering``.
    tracking : str
        Metric on the horizontal axis.
    chattering : str
        Metric on the vertical axis.
    by : str
        Grouping column.
    log : bool
        Logarithmic axes (needs positive values).
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; default a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        One scatter (PathCollection) and one front (Line2D) per group with points.

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame, a metric is not numeric, or ``ax`` is not an Axes.
    ValueError
        If the table is empty, a column is missing (named), or ``log`` is set and a value
        is not positive.
    """
    check_table(table, ("status",))
    tracking = _check_metric(table, tracking, "tracking")
    chattering = _check_metric(table, chattering, "chattering")
    by = _check_column(table, by, "by")
    log = _check_flag(log, "log")
    fig, axes = _figure_and_axes(ax, (6.0, 4.5))
    ok = table[_ok(table)]
    tx = ok[tracking].to_numpy(dtype=np.float64)
    cy = ok[chattering].to_numpy(dtype=np.float64)
    usable = np.isfinite(tx) & np.isfinite(cy)
    if log:
        _positive_or_raise(tx[usable], tracking)
        _positive_or_raise(cy[usable], chattering)
    colours = [f"C{i % 10}" for i in range(len(_ordered(table, by)))]
    for colour, g in zip(colours, _ordered(table, by), strict=True):
        mine = (ok[by] == g).to_numpy() & usable
        if not mine.any():
            continue
        gx, gy = tx[mine], cy[mine]
        label = _group_label(by, g)
        axes.scatter(gx, gy, s=9, alpha=0.45, color=colour, edgecolors="none",
                     label=f"{label} ({gx.size})")
        idx = pareto_indices(gx, gy)
        order = idx[np.lexsort((gy[idx], gx[idx]))]
        # markers: a front of a single run is a point, which a step line alone would not show
        axes.step(gx[order], gy[order], where="post", color=colour, lw=1.4, marker="o",
                  markersize=3.5)
    if log:
        axes.set_xscale("log")
        axes.set_yscale("log")
    axes.set_xlabel(_metric_label(tracking))
    axes.set_ylabel(_metric_label(chattering))
    axes.grid(True, alpha=0.3)
    if axes.collections:
        axes.legend(fontsize=8, title="finished runs; line: Pareto front", title_fontsize=8)
    axes.set_title("Tracking against chattering", fontsize=10)
    return fig


def _file_stem(metric: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "_", metric).strip("_")


def _wants_log(table: pd.DataFrame, metric: str) -> bool:
    """Log scale for a positive metric spanning more than two decades over the finished runs."""
    v = table.loc[_ok(table), metric].to_numpy(dtype=np.float64)
    v = v[np.isfinite(v)]
    return bool(v.size and v.min() > 0.0 and v.max() > 100.0 * v.min())


def study_figures(
    table: pd.DataFrame,
    out: str | Path,
    *,
    metrics: Iterable[str] | None = None,
    kind: Literal["box", "violin"] = "box",
    dpi: int = 120,
    facets: Sequence[str] = (),
) -> list[Path]:
    """Write a study's standard figures as PNG files into ``out/figures/``.

    The set: ``outcomes.png``, the runs of each status per controller
    (:func:`outcome_counts`); ``distribution_<metric>.png`` for every metric
    (:func:`metric_distributions`,
    log scale when a positive metric spans more than two decades); when the table has more
    than one value of both ``eps_s`` and ``Ts``, ``heatmap_<metric>.png`` of the median over
    (eps_s, Ts) for every metric except the stability margins, which do not depend on either
    (:func:`metric_heatmap`); and ``pareto_front.png`` when ``rms_e`` and ``tv_u`` are present
    (:func:`pareto_front`).

    Parameters
    ----------
    table : pandas.DataFrame
        Results table.
    out : str or pathlib.Path
        Results directory; ``figures/`` is created in it.
    metrics : iterable of str, optional
        Metric columns; default every scalar metric present
        (:func:`fjctl.studies.results.metric_columns`).
    kind : {"box", "violin"}
        Kind of the distribution plots.
    dpi : int
        Resolution of the PNG files.
    facets : sequence of str
        Other grid parameters of the study (a boundary-layer width, say): one
        set of heatmaps per combination of their values,
        ``heatmap_<metric>_<name>=<value>.png``, since a median over cells of
        different widths would mix regimes.

    Returns
    -------
    list of Path
        The files written, in the order above.

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame, ``out`` not a path or ``dpi`` not an int.
    ValueError
        If the table is empty, lacks ``status``, ``controller`` or a named metric, has no
        metric column at all, ``dpi`` is not positive, or ``out`` (or ``out/figures``) is
        an existing file.
    """
    check_table(table, ("status", "controller"))
    if metrics is None:
        names = metric_columns(table)
        if not names:
            raise ValueError("table has no metric column to plot")
    else:
        names = [metrics] if isinstance(metrics, str) else list(metrics)
        if not names:
            raise ValueError("metrics is empty: name at least one metric column")
        for m in names:
            _check_metric(table, m)
    if kind not in ("box", "violin"):
        raise ValueError(f"kind must be 'box' or 'violin', got {kind!r}")
    if isinstance(dpi, bool) or not isinstance(dpi, (int, np.integer)):
        raise TypeError(f"dpi must be an int, got {dpi!r}")
    if dpi <= 0:
        raise ValueError(f"dpi must be positive, got {dpi}")
    if not isinstance(out, (str, Path)):
        raise TypeError(f"out must be a path (str or pathlib.Path), got {type(out).__name__}")
    directory = Path(out) / "figures"
    for p in (Path(out), directory):
        if p.exists() and not p.is_dir():
            raise ValueError(f"out {str(p)!r} exists and is not a directory")
    directory.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []

    def save(fig: Figure, stem: str) -> None:
        path = directory / f"{stem}.png"
        fig.savefig(path, dpi=dpi)
        written.append(path)

    save(outcome_counts(table), "outcomes")
    for m in names:
        save(metric_distributions(table, m, kind=kind, log=_wants_log(table, m)),
             f"distribution_{_file_stem(m)}")
    grid = all(c in table.columns and table[c].nunique(dropna=True) > 1 for c in ("eps_s", "Ts"))
    facet_names = [f for f in facets if f not in ("eps_s", "Ts")]
    for f in facet_names:
        if f not in table.columns:
            raise ValueError(f"facet {f!r} is not a column of the table")
    if grid:
        groups = (table.groupby(facet_names, sort=True, dropna=False) if facet_names
                  else [((), table)])
        for key, part in groups:
            values = key if isinstance(key, tuple) else (key,)
            label = ", ".join(f"{f} = {v:g}" for f, v in zip(facet_names, values, strict=True))
            suffix = "".join(f"_{f}={v:g}" for f, v in zip(facet_names, values, strict=True))
            for m in names:
                if m in MARGIN_METRICS:
                    continue
                fig = metric_heatmap(part, m, log=_wants_log(part, m))
                if label:
                    fig.suptitle(label)
                save(fig, f"heatmap_{_file_stem(m)}{suffix}")
    if "rms_e" in table.columns and "tv_u" in table.columns:
        log = _wants_log(table, "rms_e") and _wants_log(table, "tv_u")
        save(pareto_front(table, log=log), "pareto_front")
    return written
