"""The results table of a study: its JSON summary, and both written to (and read from) disk.

A study produces one :class:`pandas.DataFrame` with one row per run:

* identification: ``run`` (the study order), ``controller``, ``cell`` (grid cell), ``sample``
  (random sample within the cell), ``chunk``;
* inputs: one column per study parameter (``scale_M``, ``payload``, ``eps_s``, ``Ts`` ...);
* metrics, NaN for a run that did not finish: per-link columns ``<name>[i]`` and the worst link
  as ``<name>`` for the tracking and chattering criteria of :mod:`fjctl.metrics`, and the margins
  ``margin_51``, ``margin_57``, ``margin_58``, ``margin_59`` of the stability conditions (51) and
  (57)-(59) (:mod:`fjctl.gains`; positive when the condition holds);
* outcome: ``status`` (:data:`STATUSES`: ``"ok"``, ``"lost_tracking"``, ``"diverged"``,
  ``"failed"``), ``reason``, ``wall_time_s``, ``evaluations``, ``solver``, ``worker``;
* the tracking record of the tracking scenario (:data:`TRACKING_COLUMNS`, NaN for a run that
  did not finish): ``tracking_rms`` and ``tracking_peak`` after the settle time,
  ``reference_rms`` and ``reference_peak``, and the limits the run was classified against,
  ``rms_limit`` and ``peak_limit`` (:func:`fjctl.studies.scenario.classify`).

Statistics (:func:`summarise`, the plots of :mod:`fjctl.studies.plots`) are over the
*finished* runs, :data:`FINISHED_STATUSES`: a run that lost tracking has real metrics, and
leaving them out would hide the damage; every status is counted beside them.

:func:`summarise` condenses the table per controller (or any grouping) into plain JSON types;
:func:`write_results` writes ``runs.parquet`` and ``summary.json``; :func:`read_results` reads
both back unchanged.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

# the controllers a study compares, in the order tables and plots list them
from .scenario import CONTROLLERS, FINISHED_STATUSES, STATUSES, TRACKING_COLUMNS

__all__ = [
    "FINISHED_STATUSES",
    "IDENTIFICATION_COLUMNS",
    "MARGIN_METRICS",
    "OUTCOME_COLUMNS",
    "PER_LINK_METRICS",
    "RUNS_FILE",
    "SCALAR_METRICS",
    "STATUSES",
    "SUMMARY_FILE",
    "TRACKING_COLUMNS",
    "check_table",
    "group_order_key",
    "metric_columns",
    "read_results",
    "summarise",
    "write_results",
]

#: Metrics with one column per link (``rms_e[0]`` ...) and the worst link (``rms_e``).
PER_LINK_METRICS: tuple[str, ...] = (
    "rms_e", "max_deviation", "adjusting_time", "recovery_time", "tv_u", "hf_u",
)
#: Margins of the stability conditions (51), (57), (58) and (59); positive = the condition holds.
MARGIN_METRICS: tuple[str, ...] = ("margin_51", "margin_57", "margin_58", "margin_59")
#: Every scalar metric column a study may produce, in display order.
SCALAR_METRICS: tuple[str, ...] = PER_LINK_METRICS + MARGIN_METRICS
#: Columns that identify a run.
IDENTIFICATION_COLUMNS: tuple[str, ...] = ("run", "controller", "cell", "sample", "chunk")
#: Columns that record how a run ended.
OUTCOME_COLUMNS: tuple[str, ...] = (
    "status", "reason", "wall_time_s", "evaluations", "solver", "worker",
)
#: File name of the table in a results directory.
RUNS_FILE = "runs.parquet"
#: File name of the summary in a results directory.
SUMMARY_FILE = "summary.json"

_PER_LINK = re.compile(r"^(?P<name>.+)\[(?P<link>\d+)\]$")
_PERCENTILES = (5.0, 95.0)


def check_table(table: Any, required: Iterable[str] = (), *, name: str = "table") -> pd.DataFrame:
    """Validate a results table: a non-empty DataFrame with the columns asked for.

    Parameters
    ----------
    table : pandas.DataFrame
        The table, one row per run.
    required : iterable of str
        Columns that must be present.
    name : str
        How to call the table in error messages.

    Returns
    -------
    pandas.DataFrame
        ``table`` itself (not copied).

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame.
    ValueError
        If it has no rows, lacks a required column (all missing ones are named), or has a
        ``status`` other than those of :data:`STATUSES`.
    """
    if not isinstance(table, pd.DataFrame):
        raise TypeError(f"{name} must be a pandas DataFrame, got {type(table).__name__}")
    if len(table) == 0:
        raise ValueError(f"{name} is empty: a study table needs at least one run")
    missing = [c for c in required if c not in table.columns]
    if missing:
        raise ValueError(f"{name} lacks the column(s) {', '.join(map(repr, missing))}")
    if "status" in table.columns:
        unknown = sorted(set(map(str, table["status"].unique())) - set(STATUSES))
        if unknown:
            raise ValueError(f"{name} has status value(s) {unknown}; expected one of "
                             f"{list(STATUSES)}")
    return table


def metric_columns(table: pd.DataFrame, *, per_link: bool = False) -> list[str]:
    """The metric columns present in a table, in the order of :data:`SCALAR_METRICS`.

    Parameters
    ----------
    table : pandas.DataFrame
        A results table.
    per_link : bool
        Also list the per-link columns (``rms_e[0]``, ``rms_e[1]`` ...), each after its scalar.

    Returns
    -------
    list of str
        Column names.
    """
    names = [m for m in SCALAR_METRICS if m in table.columns]
    if not per_link:
        return names
    links: dict[str, list[tuple[int, str]]] = {}
    for column in map(str, table.columns):
        match = _PER_LINK.match(column)
        if match and match["name"] in PER_LINK_METRICS:
            links.setdefault(match["name"], []).append((int(match["link"]), column))
    out: list[str] = []
    for base in PER_LINK_METRICS:
        if base in table.columns:
            out.append(base)
        out.extend(c for _, c in sorted(links.get(base, [])))
    return out + [m for m in MARGIN_METRICS if m in table.columns]


def _resolve_metrics(table: pd.DataFrame, metrics: str | Iterable[str] | None) -> list[str]:
    if metrics is None:
        names = metric_columns(table)
        if not names:
            raise ValueError(f"table has none of the metric columns {list(SCALAR_METRICS)}")
        return names
    names = [metrics] if isinstance(metrics, str) else list(metrics)
    for m in names:
        if not isinstance(m, str):
            raise TypeError(f"metrics must be column names (str), got {m!r}")
        if m not in table.columns:
            raise ValueError(f"metric {m!r} is not a column of the table; metric columns present: "
                             f"{metric_columns(table, per_link=True)}")
        if not pd.api.types.is_numeric_dtype(table[m]) or pd.api.types.is_bool_dtype(table[m]):
            raise TypeError(f"metric {m!r} must be a numeric column, got dtype {table[m].dtype}")
    if not names:
        raise ValueError("metrics is empty: name at least one metric column")
    return names


def _resolve_by(table: pd.DataFrame, by: str | Sequence[str]) -> list[str]:
    names = [by] if isinstance(by, str) else list(by)
    if not names:
        raise ValueError("by is empty: name at least one column to group by")
    for b in names:
        if not isinstance(b, str):
            raise TypeError(f"by must be column names (str), got {b!r}")
        if b not in table.columns:
            raise ValueError(f"by column {b!r} is not a column of the table")
    if len(set(names)) != len(names):
        raise ValueError(f"by names a column twice: {names}")
    return names


def _plain(value: Any) -> Any:
    """A numpy/pandas scalar as the JSON type it stands for (NaN as None)."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        v = float(value)
        return v if math.isfinite(v) else None
    if value is None or value is pd.NA or value is pd.NaT:
        return None
    return str(value)


def group_order_key(column: str, value: Any) -> tuple[int, Any]:
    """Sort key of a group value: known controllers in :data:`CONTROLLERS` order, then the rest.

    Parameters
    ----------
    column : str
        The grouping column.
    value : object
        One of its values.

    Returns
    -------
    tuple
        ``(rank, value)``, comparable among the values of one column.
    """
    if column == "controller" and value in CONTROLLERS:
        return (0, CONTROLLERS.index(value))
    if isinstance(value, (float, np.floating)) and math.isnan(value):
        return (3, 0)  # missing values last
    if isinstance(value, (int, float, np.integer, np.floating)):
        return (1, float(value))
    return (2, str(value))


def _statistics(values: np.ndarray) -> dict[str, Any]:
    """Statistics of one metric over the finished runs of a group.

    The order statistics are those of the finite values: a criterion that is infinite for a
    run (a link that never settles, :func:`fjctl.metrics.adjusting_time`) has no place on a
    linear scale, and numpy's interpolated percentiles of infinities are NaN. Such runs are
    counted in ``infinite``; runs without a value (NaN) in ``missing``.
    """
    finite = values[np.isfinite(values)]
    stats: dict[str, Any] = {
        "count": int(finite.size),
        "infinite": int(np.count_nonzero(np.isinf(values))),
        "missing": int(np.count_nonzero(np.isnan(values))),
    }
    if finite.size == 0:
        stats.update(median=None, mean=None, p5=None, p95=None, min=None, max=None)
        return stats
    p5, p95 = np.percentile(finite, _PERCENTILES)
    stats.update(median=float(np.median(finite)), mean=float(np.mean(finite)), p5=float(p5),
                 p95=float(p95), min=float(np.min(finite)), max=float(np.max(finite)))
    return stats


def _status_counts(status: pd.Series) -> dict[str, int]:
    counts = status.astype(str).value_counts()
    return {s: int(counts.get(s, 0)) for s in STATUSES}


def summarise(
    table: pd.DataFrame,
    metrics: str | Iterable[str] | None = None,
    by: str | Sequence[str] = ("controller",),
) -> dict[str, Any]:
    """Summarise a results table per group, in JSON types only (no NaN: None instead).

    Parameters
    ----------
    table : pandas.DataFrame
        One row per run, with ``status``, ``wall_time_s``, the ``by`` columns and the metrics.
    metrics : str or iterable of str, optional
        Metric columns to summarise (any numeric column, e.g. ``"rms_e[0]"``); default every
        scalar metric of :data:`SCALAR_METRICS` present.
    by : str or sequence of str
        Columns to group by. Groups are listed with the known controllers in the order of
        :data:`CONTROLLERS`, other values sorted.

    Returns
    -------
    dict
        ``{"by": [...], "metrics": [...], "totals": {"runs", "statuses", "wall_time_s"},
        "groups": [{"key": {column: value}, "runs", "statuses", "metrics": {name: stats}}]}``
        where ``statuses`` counts every status of :data:`STATUSES` (zeros included) and
        ``stats`` has, over the group's finished runs (:data:`FINISHED_STATUSES`: ``"ok"``
        and ``"lost_tracking"``): ``count`` (finite values), ``infinite``
        and ``missing`` (NaN) counts, and the ``median``, ``mean``, 5th and 95th percentile
        (``p5``, ``p95``, numpy's linear interpolation), ``min`` and ``max`` of the finite
        values, each None when there are none.

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame or a metric column is not numeric.
    ValueError
        If the table is empty, lacks ``status``, ``wall_time_s``, a ``by`` column or a named
        metric (named in the message), or has an unknown status.
    """
    check_table(table, ("status", "wall_time_s"))
    by_cols = _resolve_by(table, by)
    names = _resolve_metrics(table, metrics)
    # grouping by a list gives tuple keys, one value per column
    parts = sorted(table.groupby(by_cols, sort=False, dropna=False),
                   key=lambda kp: tuple(group_order_key(c, v)
                                        for c, v in zip(by_cols, kp[0], strict=True)))
    groups = []
    for values, part in parts:
        ok = part[part["status"].astype(str).isin(FINISHED_STATUSES)]
        groups.append({
            "key": {c: _plain(v) for c, v in zip(by_cols, values, strict=True)},
            "runs": int(len(part)),
            "statuses": _status_counts(part["status"]),
            "metrics": {m: _statistics(ok[m].to_numpy(dtype=np.float64)) for m in names},
        })
    wall = table["wall_time_s"].to_numpy(dtype=np.float64)
    return {
        "by": by_cols,
        "metrics": names,
        "totals": {
            "runs": int(len(table)),
            "statuses": _status_counts(table["status"]),
            # a run that never started has no wall time: NaN adds nothing
            "wall_time_s": float(np.nansum(wall)),
        },
        "groups": groups,
    }


def _results_dir(out: Any, *, create: bool) -> Path:
    if not isinstance(out, (str, Path)):
        raise TypeError(f"out must be a path (str or pathlib.Path), got {type(out).__name__}")
    path = Path(out)
    if path.exists() and not path.is_dir():
        raise ValueError(f"out {str(path)!r} exists and is not a directory")
    if create:
        path.mkdir(parents=True, exist_ok=True)
    elif not path.exists():
        raise FileNotFoundError(f"out {str(path)!r}: no such results directory")
    return path


def write_results(table: pd.DataFrame, summary: Mapping[str, Any], out: str | Path
                  ) -> dict[str, Path]:
    """Write a study's table as ``runs.parquet`` and its summary as ``summary.json``.

    Parameters
    ----------
    table : pandas.DataFrame
        One row per run with at least the identification and outcome columns
        (:data:`IDENTIFICATION_COLUMNS`, :data:`OUTCOME_COLUMNS`). Written with the pyarrow
        engine, without the index.
    summary : mapping
        From :func:`summarise`; written with indent 2 and sorted keys. Must be plain JSON:
        NaN or infinity is refused.
    out : str or pathlib.Path
        Results directory, created with its parents.

    Returns
    -------
    dict of str to Path
        ``{"runs": .../runs.parquet, "summary": .../summary.json}``.

    Raises
    ------
    TypeError
        If ``table`` is not a DataFrame, ``summary`` not a mapping, ``out`` not a path.
    ValueError
        If the table is empty or lacks a column (named), ``summary`` is not JSON-serialisable
        or holds NaN, or ``out`` is an existing file.
    """
    check_table(table, IDENTIFICATION_COLUMNS + OUTCOME_COLUMNS)
    if not isinstance(summary, Mapping):
        raise TypeError(f"summary must be a mapping (from summarise), got {type(summary).__name__}")
    try:
        text = json.dumps(summary, indent=2, sort_keys=True, allow_nan=False)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"summary must hold plain JSON values without NaN: {exc}") from exc
    directory = _results_dir(out, create=True)
    paths = {"runs": directory / RUNS_FILE, "summary": directory / SUMMARY_FILE}
    table.to_parquet(paths["runs"], engine="pyarrow", index=False)
    paths["summary"].write_text(text + "\n", encoding="utf-8")
    return paths


def read_results(out: str | Path) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read the table and summary written by :func:`write_results`.

    Parameters
    ----------
    out : str or pathlib.Path
        Results directory.

    Returns
    -------
    table : pandas.DataFrame
        The runs, with the dtypes and values written (index 0..N-1).
    summary : dict
        The summary.

    Raises
    ------
    TypeError
        If ``out`` is not a path.
    ValueError
        If ``out`` is a file, or ``summary.json`` is not a JSON object.
    FileNotFoundError
        If the directory or one of its two files does not exist.
    """
    directory = _results_dir(out, create=False)
    paths = {"runs": directory / RUNS_FILE, "summary": directory / SUMMARY_FILE}
    for p in paths.values():
        if not p.is_file():
            raise FileNotFoundError(f"{str(p)!r}: missing from the results directory "
                                    f"{str(directory)!r}")
    table = pd.read_parquet(paths["runs"], engine="pyarrow")
    try:
        summary = json.loads(paths["summary"].read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"{str(paths['summary'])!r} is not valid JSON: {exc}") from exc
    if not isinstance(summary, dict):
        raise ValueError(f"{str(paths['summary'])!r} must hold a JSON object, got "
                         f"{type(summary).__name__}")
    return table, summary
