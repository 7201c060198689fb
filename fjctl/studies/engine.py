r"""Run a study on Dask: chunks of runs on worker processes, resumable, reproducible.

:func:`run_study` splits a study's runs (:meth:`fjctl.studies.space.Space.runs`)
into chunks of ``spec.chunk_size`` runs and sends each chunk to a Dask
worker as one task: tasks of a few seconds keep the scheduler's share of
the time small, where one task per run would not.  By default the workers
are a :class:`dask.distributed.LocalCluster` started for the study, one
single-threaded worker process per core; ``scheduler="tcp://host:8786"``
(or ``client=``) runs on a cluster started elsewhere (``dask scheduler``,
``dask worker``; see the docs' guide to studies).

**Compiled code.**  A worker process keeps what it compiles: the C library
of each of the study's loops is compiled (or loaded from fjctl's on-disk
cache) by the first run that needs it, and every later run on that worker
reuses it.  The on-disk cache (``FJCTL_CACHE_DIR``) is what carries
compiled code from one process to the next: the workers of a local cluster
share this machine's; on a cluster, point the variable at a shared
directory, or let each machine compile once.

**Reproducible.**  Every run's parameters, its noise seed included, are
drawn on the client before any work starts, from per-sample seeds
(``SeedSequence(seed).spawn(samples)``); a run's result depends on its
parameters only, so the table is bit-identical for any number of workers
and any order of completion (apart from the wall times and the worker
names).

**Failures.**  A run that diverges or raises is a row with its status and
reason (:func:`fjctl.studies.scenario.run_one`); a chunk whose task is lost
(a worker that dies) gives rows with status ``"failed"``.  Nothing stops
the study.

**Nominal runs.**  For the ``"tracking"`` scenario the engine also runs each
controller once with every parameter at its default (the nominal arm, the
settings' ``Ts`` and ``t_on``): one more chunk, index :data:`NOMINAL_CHUNK`,
sent to the workers first.  Once every run is in, a finished run is marked
``"lost_tracking"`` when its tracking error after the settle time is beyond
the limits relative to its controller's nominal run
(:func:`fjctl.studies.scenario.classify`); each row of the table has its
``rms_limit`` and ``peak_limit``.  The nominal rows are not in the table:
they are in ``StudyResult.nominal`` and the summary's ``"nominal"``,
judged against the floors alone (``lost_rms``, ``lost_peak``: by default
the reference's own RMS and peak).  A nominal run marked
``"lost_tracking"`` there still sets its controller's relative limits: the
study asks what the plant errors do to each controller, and that controller
does not track even on the nominal arm (the paper's SMC on the Panda, with
no gravity model beyond its RBF network), which the summary and the
command's closing line say.  A nominal run that did not finish leaves its
controller's runs with the floors alone as the limits.

**Resume.**  With an output directory every finished chunk is written to
``<out>/chunks/<digest>/`` as soon as it arrives (``chunk-<index>.parquet``,
and ``nominal.parquet`` for the nominal runs), as the scenario returned
it, before any classification; a second call with the same spec (the
digest covers all of it) and directory reads those back and runs only the
rest.
"""

from __future__ import annotations

import math
import os
import resource
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .scenario import (
    STATUSES,
    TRACKING_COLUMNS,
    classify,
    failure_fields,
    joint_count,
    parameter_value,
    prepare,
    run_one,
)
from .space import PARAMETERS, Run
from .spec import StudySpec

__all__ = ["NOMINAL_CHUNK", "VOLATILE_COLUMNS", "StudyResult", "chunk_runs", "classify_rows",
           "connect", "nominal_runs", "run_chunk", "run_study", "study_runs"]

#: Columns of the table that differ between two executions of the same study.
VOLATILE_COLUMNS = ("wall_time_s", "worker")


@dataclass
class StudyResult:
    """What :func:`run_study` returns.

    Attributes
    ----------
    spec : StudySpec
        The study.
    table : pandas.DataFrame
        One row per run, in the study's order (module
        :mod:`fjctl.studies.results` lists the columns).
    summary : dict
        :func:`fjctl.studies.results.summarise` of the table, with the
        study's record (``"study"``), the nominal runs' status, reason and
        tracking record per controller (``"nominal"``, tracking scenario
        only) and the execution's record (``"execution"``: workers, wall
        time, chunks run and resumed, the nominal chunk included, peak
        memory per worker).
    out : pathlib.Path or None
        Where the table, summary and figures were written.
    nominal : dict of str to dict
        The nominal run of each controller, against which the runs were
        classified, itself judged against the floors alone; empty for a
        custom scenario.
    """

    spec: StudySpec
    table: Any
    summary: dict[str, Any]
    out: Path | None
    nominal: dict[str, dict[str, Any]] = field(default_factory=dict)


def chunk_runs(runs: Sequence[Run], size: int) -> list[list[Run]]:
    """``runs`` in consecutive chunks of ``size`` (the last may be shorter).

    Parameters
    ----------
    runs : sequence of Run
        The study's runs, in order.
    size : int
        Runs per chunk.

    Returns
    -------
    list of list of Run
    """
    return [list(runs[i:i + size]) for i in range(0, len(runs), size)]


def _worker_name() -> str:
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return f"pid {os.getpid()}"


def _row_head(spec: StudySpec, chunk: int, run: Run) -> dict[str, Any]:
    """A row's identification, and every parameter's value in the run."""
    row: dict[str, Any] = {"run": run.index, "controller": run.controller, "cell": run.cell,
                           "sample": run.sample, "chunk": chunk}
    row.update({name: parameter_value(run.values, name, spec.settings) for name in PARAMETERS})
    return row


def run_chunk(spec: StudySpec, chunk: int, runs: Sequence[Run]) -> list[dict[str, Any]]:
    """Run one chunk (in a worker, or in this process): one row per run.

    Parameters
    ----------
    spec : StudySpec
        The study.
    chunk : int
        The chunk's index (recorded in its rows).
    runs : sequence of Run
        Its runs.

    Returns
    -------
    list of dict
        Rows: identification, inputs, metrics and outcome columns.
    """
    scenario: Any = run_one if spec.scenario == "tracking" else spec.scenario
    worker = _worker_name()
    rows = []
    for run in runs:
        row = _row_head(spec, chunk, run)
        try:
            row.update(scenario(run.controller, run.values, spec.settings, spec.metrics))
        except Exception as exc:  # noqa: BLE001 - a custom scenario's failure is a result
            row.update(failure_fields(spec.metrics, "failed", f"{type(exc).__name__}: {exc}",
                                      joint_count(spec.settings)),
                       wall_time_s=math.nan)
        row["worker"] = worker
        rows.append(row)
    return rows


#: Chunk index of the nominal runs (:func:`nominal_runs`) in their rows and on disk.
NOMINAL_CHUNK = -1


def nominal_runs(spec: StudySpec) -> list[Run]:
    """The nominal run of each controller: every parameter at its default.

    Parameters
    ----------
    spec : StudySpec
        The study.

    Returns
    -------
    list of Run
        One per controller, with ``index = -1 - k`` (outside the study's
        order), ``cell = sample = -1`` and no varied values.
    """
    return [Run(-1 - k, c, -1, -1, {}) for k, c in enumerate(spec.controllers)]


def classify_rows(spec: StudySpec, rows: Sequence[dict[str, Any]],
                  nominal: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """The rows with ``"lost_tracking"`` marked against each controller's nominal run.

    Parameters
    ----------
    spec : StudySpec
        The study (its settings hold the limits).
    rows : sequence of dict
        Its rows, as the scenario returned them (not changed).
    nominal : dict
        The nominal row of each controller.

    Returns
    -------
    list of dict
        New rows, each with ``rms_limit`` and ``peak_limit``
        (:func:`fjctl.studies.scenario.classify`).
    """
    return [classify(dict(r), nominal.get(str(r["controller"])), spec.settings) for r in rows]


def _lost_rows(spec: StudySpec, chunk: int, runs: Sequence[Run], reason: str) -> list[dict]:
    """Rows of a chunk whose task did not come back (a worker died, say)."""
    rows = []
    n = joint_count(spec.settings)
    for run in runs:
        row = _row_head(spec, chunk, run)
        row.update(failure_fields(spec.metrics, "failed", reason, n), wall_time_s=math.nan,
                   worker="")
        rows.append(row)
    return rows


def _first_chunks(chunks: Sequence[Sequence[Run]]) -> set[int]:
    """The first chunk of each controller: scheduled before the others.

    Runs are ordered by controller, so without priorities every worker
    would start on the first controller's chunks and compile its loop at
    the same time; the first chunk of each controller first spreads the
    first compilations of different loops over the workers.
    """
    seen: dict[str, int] = {}
    for c, chunk in enumerate(chunks):
        for run in chunk:
            seen.setdefault(run.controller, c)
    return set(seen.values())


def connect(scheduler: str, timeout: float = 10.0) -> Any:
    """A :class:`distributed.Client` of the scheduler at ``scheduler``, or a clear error.

    Parameters
    ----------
    scheduler : str
        Address of the scheduler, ``"tcp://host:8786"``.
    timeout : float
        Seconds to wait for it.

    Returns
    -------
    distributed.Client

    Raises
    ------
    TypeError
        For an address that is not a string.
    ConnectionError
        When no scheduler answers at ``scheduler`` within ``timeout`` seconds.
    """
    if not isinstance(scheduler, str) or not scheduler:
        raise TypeError(f"scheduler must be an address such as 'tcp://host:8786', got "
                        f"{scheduler!r}")
    from distributed import Client

    try:
        return Client(scheduler, timeout=f"{timeout}s")
    except (OSError, TimeoutError) as exc:
        raise ConnectionError(f"no Dask scheduler answers at {scheduler!r} within {timeout:g} s "
                              f"({type(exc).__name__}: {exc}); start one with `dask scheduler` "
                              "and workers with `dask worker <address>`") from None


def _chunk_dir(out: Path, spec: StudySpec) -> Path:
    return out / "chunks" / spec.digest()


def _chunk_file(directory: Path, chunk: int) -> Path:
    if chunk == NOMINAL_CHUNK:
        return directory / "nominal.parquet"
    return directory / f"chunk-{chunk:06d}.parquet"


def _write_chunk(directory: Path, chunk: int, rows: list[dict[str, Any]]) -> None:
    import pandas as pd

    directory.mkdir(parents=True, exist_ok=True)
    target = _chunk_file(directory, chunk)
    partial = target.with_suffix(".partial")
    pd.DataFrame(rows).to_parquet(partial, engine="pyarrow", index=False)
    partial.replace(target)  # a chunk file is complete or absent


def _read_chunk(directory: Path, chunk: int) -> list[dict[str, Any]] | None:
    import pandas as pd

    path = _chunk_file(directory, chunk)
    if not path.is_file():
        return None
    return pd.read_parquet(path, engine="pyarrow").to_dict("records")


def _peak_rss_mb() -> float:
    """Peak resident memory of this process (MB)."""
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return float(peak) / 1024.0  # kilobytes on Linux


def _progress_bar(total: int, enabled: bool, name: str) -> Any:
    from tqdm.auto import tqdm

    return tqdm(total=total, desc=f"study {name}", unit="run", disable=not enabled,
                dynamic_ncols=True)


def _check_workers(workers: Any) -> int:
    if workers is None:
        return max(1, os.cpu_count() or 1)
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers must be a positive integer or None (one per core), got "
                         f"{workers!r}")
    return workers


def study_runs(spec: StudySpec) -> list[Run]:
    """Every run of ``spec``, in order (drawn before any work starts).

    Parameters
    ----------
    spec : StudySpec
        The study.

    Returns
    -------
    list of Run
        :meth:`fjctl.studies.space.Space.runs` of its controllers, samples and seed.
    """
    return list(spec.space.runs(spec.controllers, spec.samples, spec.seed))


def run_study(
    spec: StudySpec,
    out: str | Path | None = None,
    *,
    workers: int | None = None,
    scheduler: str | None = None,
    client: Any = None,
    resume: bool = True,
    progress: bool = True,
    figures: bool = True,
) -> StudyResult:
    """Run every run of a study on Dask workers and collect the table.

    Parameters
    ----------
    spec : StudySpec
        The study.
    out : str or Path, optional
        Output directory: ``runs.parquet``, ``summary.json``, ``spec.json``,
        the finished chunks (for resuming) and ``figures/``.  None: nothing
        is written, and nothing can be resumed.
    workers : int, optional
        Worker processes of the local cluster started for the study
        (default: one per core).  Ignored with ``scheduler`` or ``client``.
    scheduler : str, optional
        Address of a running Dask scheduler (``"tcp://host:8786"``).
    client : distributed.Client, optional
        A client to use (it is not closed).
    resume : bool
        Read back the chunks a previous call with the same spec and ``out``
        finished, and run only the rest.
    progress : bool
        A progress bar (tqdm) on standard error.
    figures : bool
        Write the standard figures (:func:`fjctl.studies.plots.study_figures`)
        with ``out``.

    Returns
    -------
    StudyResult

    Raises
    ------
    TypeError
        For a spec that is not a :class:`StudySpec`.
    ValueError
        For a non-positive ``workers``, or an ``out`` that is a file.
    ConnectionError
        When ``scheduler`` does not answer; raised before any run starts.
    """
    if not isinstance(spec, StudySpec):
        raise TypeError(f"spec must be a fjctl.studies.StudySpec, got {type(spec).__name__}")
    n_workers = _check_workers(workers)
    out_dir = None if out is None else Path(out)
    if out_dir is not None and out_dir.exists() and not out_dir.is_dir():
        raise ValueError(f"out must be a directory, but {str(out_dir)!r} is a file")
    runs = study_runs(spec)
    chunks = chunk_runs(runs, spec.chunk_size)
    # the nominal runs go last in the list and first to the workers
    tracking = spec.scenario == "tracking"
    if tracking:
        chunks.append(nominal_runs(spec))
    nominal_index = len(chunks) - 1 if tracking else None
    if tracking:
        prepare(spec.settings, runs)
    own_client = own_cluster = None
    if client is None:
        if scheduler is not None:
            client = own_client = connect(scheduler)
        else:
            import logging

            from distributed import Client, LocalCluster

            own_cluster = LocalCluster(n_workers=n_workers, threads_per_worker=1,
                                       processes=True, dashboard_address=":0",
                                       silence_logs=logging.ERROR)
            client = own_client = Client(own_cluster)
    start = time.perf_counter()
    rows: dict[int, list[dict[str, Any]]] = {}
    chunk_dir = None if out_dir is None else _chunk_dir(out_dir, spec)
    if out_dir is not None:
        import json

        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "spec.json").write_text(json.dumps(spec.record(), indent=2, sort_keys=True))
        if resume and chunk_dir is not None:
            for c in range(len(chunks)):
                done = _read_chunk(chunk_dir, _chunk_id(c, nominal_index))
                if done is not None and len(done) == len(chunks[c]):
                    rows[c] = done
    resumed = len(rows)
    bar = _progress_bar(sum(len(c) for c in chunks), progress, spec.name)
    bar.update(sum(len(r) for r in rows.values()))
    try:
        from distributed import as_completed

        first = _first_chunks(chunks)
        futures = {client.submit(run_chunk, spec, _chunk_id(c, nominal_index), chunks[c],
                                 pure=False,
                                 priority=2 if c == nominal_index else 1 if c in first else 0): c
                   for c in range(len(chunks)) if c not in rows}
        for future in as_completed(futures):
            c = futures[future]
            try:
                result = future.result()
            except Exception as exc:  # noqa: BLE001 - a lost task is recorded, not raised
                result = _lost_rows(spec, _chunk_id(c, nominal_index), chunks[c],
                                    f"task lost: {type(exc).__name__}: {exc}")
            rows[c] = result
            future.release()  # the worker may drop its copy of the rows
            if chunk_dir is not None:
                _write_chunk(chunk_dir, _chunk_id(c, nominal_index), result)
            bar.update(len(result))
            # lost tracking is known only against the nominal runs, at the end
            bad = sum(1 for rs in rows.values() for r in rs if r["status"] != STATUSES[0])
            bar.set_postfix_str(f"{bad} not ok" if bad else "", refresh=False)
        memory = client.run(_peak_rss_mb) if futures else {}
    finally:
        bar.close()
        if own_client is not None:
            own_client.close()
        if own_cluster is not None:
            own_cluster.close()
    wall = time.perf_counter() - start
    study_rows = [r for c in range(len(chunks)) if c != nominal_index for r in rows[c]]
    nominal: dict[str, dict[str, Any]] = {}
    if nominal_index is not None:
        # the nominal runs judged against the floors alone: does the controller
        # track at all, before any plant error
        nominal = {str(r["controller"]): classify(dict(r), None, spec.settings)
                   for r in rows[nominal_index]}
        study_rows = classify_rows(spec, study_rows, nominal)
    table = _table(study_rows)
    from .results import summarise, write_results

    summary = summarise(table)
    summary["study"] = spec.record()
    if nominal:
        summary["nominal"] = {c: _nominal_record(r) for c, r in nominal.items()}
    summary["execution"] = {
        "workers": len(memory) if memory else (n_workers if own_cluster else None),
        "scheduler": scheduler or ("local cluster" if own_cluster else "given client"),
        "wall_time_s": wall, "chunks": len(chunks), "chunks_resumed": resumed,
        "peak_rss_mb_per_worker": {str(k): float(v) for k, v in memory.items()},
    }
    if out_dir is not None:
        write_results(table, summary, out_dir)
        if figures:
            from .plots import study_figures

            # grid parameters besides the heatmaps' axes get a set of heatmaps each
            facets = [name for name, grid in spec.space.grids.items() if len(grid.values) > 1]
            study_figures(table, out_dir, facets=facets)
    return StudyResult(spec, table, summary, out_dir, nominal)


def _chunk_id(c: int, nominal_index: int | None) -> int:
    """The chunk index recorded in rows and file names: :data:`NOMINAL_CHUNK` for the nominal."""
    return NOMINAL_CHUNK if c == nominal_index else c


def _nominal_record(row: dict[str, Any]) -> dict[str, Any]:
    """A nominal row's outcome and tracking record, in JSON types (None for NaN)."""
    out: dict[str, Any] = {"status": str(row["status"]), "reason": str(row.get("reason", ""))}
    for key in TRACKING_COLUMNS:
        value = float(row.get(key, math.nan))
        out[key] = value if math.isfinite(value) else None
    return out


def _table(rows: list[dict[str, Any]]) -> Any:
    """The rows as a DataFrame in the study's order, with stable dtypes."""
    import pandas as pd

    table = pd.DataFrame(rows).sort_values("run", kind="stable").reset_index(drop=True)
    if {"reference_peak", "rms_limit", "peak_limit"} <= set(table.columns):
        # the limits a run was judged against beside its tracking record
        columns = [c for c in table.columns if c not in ("rms_limit", "peak_limit")]
        at = columns.index("reference_peak") + 1
        table = table[[*columns[:at], "rms_limit", "peak_limit", *columns[at:]]]
    for col in ("run", "cell", "sample", "chunk", "evaluations", "noise_seed"):
        if col in table:
            table[col] = table[col].astype("int64")
    for col in ("controller", "status", "reason", "solver", "worker"):
        if col in table:
            table[col] = table[col].astype(str)
    return table
