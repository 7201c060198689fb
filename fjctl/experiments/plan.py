"""Which runs a reproduction needs, grouped for compilation, optionally in parallel.

Runs of the same diagram structure share one compiled C library within a
process (and on disk, across processes).  The
runs are therefore grouped into :class:`Task` objects by structure (the
three plain-SMC gains together, the EKF comparison runs with the EKF
timing, ...).  :func:`execute` runs the tasks in this process or in worker
processes (``jobs > 1``, one task per worker at a time, longest first) and
returns one :class:`~fjctl.experiments.runner.RunCache` with every result;
the scenario functions then find their runs there.  Worker processes send
their progress lines, and each finished run, back to this process through a
queue, so that one :class:`~fjctl.experiments.progress.ProgressReport` shows
the whole reproduction.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass
from typing import Any

from ..models import paper_two_link
from .config import Section7Config
from .progress import Progress, QueueProgress, advance, relay, write_line
from .runner import RunCache, RunResult
from .runs import ControllerSpec, ekf_comparison_run, tracking_run
from .scenarios import ekf_timing

__all__ = ["RunRequest", "SECTIONS", "Task", "execute", "plan"]

#: Section names accepted by ``--only``.
SECTIONS = ("7.1", "7.2", "7.3")


@dataclass(frozen=True)
class RunRequest:
    """One run to simulate (see :mod:`fjctl.experiments.runs`).

    Parameters
    ----------
    kind : {"tracking", "ekf_comparison"}
        :func:`~fjctl.experiments.runs.tracking_run` or
        :func:`~fjctl.experiments.runs.ekf_comparison_run`.
    spec : ControllerSpec, optional
        The controller of a tracking run.
    with_ekf : bool
        Tracking run with the EKF in the loop.
    reading : {"printed", "per_sample"}
        Covariance reading of the EKFs.
    plant_scale : float, optional
        Plant factor of an EKF comparison run (default the uncertainty).
    sampled : bool
        The sampled reading (every block discrete at ``cfg.Ts``).
    """

    kind: str
    spec: ControllerSpec | None = None
    with_ekf: bool = False
    reading: str = "printed"
    plant_scale: float | None = None
    sampled: bool = False

    def execute(self, cache: RunCache, cfg: Section7Config, progress: Progress) -> RunResult:
        """Simulate (or fetch from ``cache``) this run."""
        robot = paper_two_link()
        if self.kind == "ekf_comparison":
            return ekf_comparison_run(cache, cfg, robot, plant_scale=self.plant_scale,
                                      reading=self.reading, progress=progress,
                                      sampled=self.sampled)
        if self.spec is None:
            raise ValueError("a tracking run needs a controller spec")
        return tracking_run(cache, cfg, robot, self.spec, with_ekf=self.with_ekf,
                            reading=self.reading, progress=progress, sampled=self.sampled)


@dataclass(frozen=True)
class Task:
    """Runs of one diagram structure (one compilation), simulated in order.

    Parameters
    ----------
    name : str
        For progress lines.
    requests : tuple of RunRequest
        The runs.
    timing : bool
        Measure the EKF computation period afterwards (needs the EKF
        comparison run, whose compiled filters it reuses).
    cost : float
        Rough relative cost, to start the longest tasks first.
    sections : tuple of str
        The sections whose scenarios use these runs: a section can be
        analysed (and its figures drawn) once all its tasks are done.
    sampled : bool
        Runs of the sampled reading (the sections' sampled scenarios wait
        for these tasks, the continuous ones for the others).
    """

    name: str
    requests: tuple[RunRequest, ...]
    timing: bool = False
    cost: float = 1.0
    sections: tuple[str, ...] = ()
    sampled: bool = False

    @property
    def reading(self) -> str:
        """``"sampled"`` or ``"continuous"``."""
        return "sampled" if self.sampled else "continuous"


def plan(cfg: Section7Config, sections: Iterable[str] = SECTIONS) -> list[Task]:
    """The tasks the given sections need, longest first.

    Parameters
    ----------
    cfg : Section7Config
        Settings (``eps_s_values``, ``variants``, ``sampled``).
    sections : iterable of str
        Any of ``"7.1"``, ``"7.2"``, ``"7.3"``.

    Returns
    -------
    list of Task
        The continuous reading's tasks, and with ``cfg.sampled`` those of
        the sampled reading (same grouping by structure, names prefixed
        ``"sampled "``; no per-sample variants, the sampled EKFs already
        read ``Q = R = I`` per sample).
    """
    wanted = set(sections)
    unknown = wanted - set(SECTIONS)
    if unknown:
        raise ValueError(f"unknown sections {sorted(unknown)}; choose from {SECTIONS}")
    rbf = ControllerSpec("smc", rbf=True)
    tasks: list[Task] = []
    if "7.2" in wanted or "7.3" in wanted:
        # One task for both 10 s EKF loops (one structure): split over two
        # workers, a cold run would compile the same loop twice at once.
        reqs = [RunRequest("tracking", rbf, with_ekf=True)]
        if cfg.variants:
            reqs.append(RunRequest("tracking", rbf, with_ekf=True, reading="per_sample"))
        tasks.append(Task("SMC+RBF+EKF", tuple(reqs), cost=4.0 + 3.0 * cfg.variants,
                          sections=_among(wanted, "7.2", "7.3")))
    if "7.2" in wanted:
        reqs = [RunRequest("ekf_comparison"), RunRequest("ekf_comparison", plant_scale=1.0)]
        if cfg.variants:
            reqs.append(RunRequest("ekf_comparison", reading="per_sample"))
        tasks.append(Task("EKF comparison", tuple(reqs), timing=True, cost=3.0,
                          sections=("7.2",)))
    if "7.1" in wanted:
        plain = tuple(RunRequest("tracking", ControllerSpec("smc", eps_s=e))
                      for e in cfg.eps_s_values)
        tasks.append(Task("SMC", plain, cost=2.0, sections=("7.1",)))
    if wanted & {"7.1", "7.2"}:
        tasks.append(Task("SMC+RBF", (RunRequest("tracking", rbf),), cost=1.5,
                          sections=_among(wanted, "7.1", "7.2")))
    if "7.3" in wanted:
        tasks.append(Task("SMC+DO", (RunRequest("tracking", ControllerSpec("smc_do")),),
                          cost=1.2, sections=("7.3",)))
        tasks.append(Task("SPC+FFC", (RunRequest("tracking", ControllerSpec("spc_ffc")),),
                          cost=1.0, sections=("7.3",)))
    if cfg.sampled:
        tasks += _sampled_tasks(cfg, wanted)
    return sorted(tasks, key=lambda t: -t.cost)


def _sampled_tasks(cfg: Section7Config, wanted: set[str]) -> list[Task]:
    """The tasks of the sampled reading (one per loop structure, as in :func:`plan`)."""
    rbf = ControllerSpec("smc", rbf=True)
    # Stepping sample by sample costs about the same for every loop
    # structure; the loops with EKFs carry the most states.
    tasks: list[Task] = []
    if "7.2" in wanted or "7.3" in wanted:
        tasks.append(Task("sampled SMC+RBF+EKF",
                          (RunRequest("tracking", rbf, with_ekf=True, sampled=True),),
                          cost=2.5, sections=_among(wanted, "7.2", "7.3"), sampled=True))
    if "7.2" in wanted:
        tasks.append(Task("sampled EKF comparison",
                          (RunRequest("ekf_comparison", sampled=True),
                           RunRequest("ekf_comparison", plant_scale=1.0, sampled=True)),
                          timing=True, cost=2.0, sections=("7.2",), sampled=True))
    if "7.1" in wanted:
        plain = tuple(RunRequest("tracking", ControllerSpec("smc", eps_s=e), sampled=True)
                      for e in cfg.eps_s_values)
        tasks.append(Task("sampled SMC", plain, cost=1.8, sections=("7.1",), sampled=True))
    if wanted & {"7.1", "7.2"}:
        tasks.append(Task("sampled SMC+RBF", (RunRequest("tracking", rbf, sampled=True),),
                          cost=1.4, sections=_among(wanted, "7.1", "7.2"), sampled=True))
    if "7.3" in wanted:
        tasks.append(Task("sampled SMC+DO",
                          (RunRequest("tracking", ControllerSpec("smc_do"), sampled=True),),
                          cost=1.1, sections=("7.3",), sampled=True))
        tasks.append(Task("sampled SPC+FFC",
                          (RunRequest("tracking", ControllerSpec("spc_ffc"), sampled=True),),
                          cost=0.9, sections=("7.3",), sampled=True))
    return tasks


def _among(wanted: set[str], *sections: str) -> tuple[str, ...]:
    return tuple(s for s in sections if s in wanted)


#: A worker process's end of the progress queue (set by _init_worker).
_WORKER_QUEUE: Any = None


def _init_worker(progress_queue: Any) -> None:
    global _WORKER_QUEUE
    _WORKER_QUEUE = progress_queue


def _run_task(task: Task, cfg: Section7Config, progress: Progress | None = None) -> RunCache:
    """Execute one task; in a worker process (no ``progress``), progress goes to the parent."""
    say: Progress
    if progress is not None:
        say = progress
    elif _WORKER_QUEUE is not None:
        say = QueueProgress(_WORKER_QUEUE, prefix=f"[{task.name}] ")
    else:  # a process started without the queue: lines straight to stderr
        def say(line: str) -> None:
            write_line(f"[{task.name}] {line.strip()}")
    cache = RunCache()
    for request in task.requests:
        request.execute(cache, cfg, say)
        advance(say)
    if task.timing:
        ekf_timing(cache, cfg, paper_two_link(), say, sampled=task.sampled)
    return cache


def execute(
    tasks: Sequence[Task],
    cfg: Section7Config,
    *,
    jobs: int = 1,
    progress: Progress = write_line,
    task_done: Callable[[Task, RunCache], None] | None = None,
) -> RunCache:
    """Simulate every run of ``tasks``; return them in one cache.

    Parameters
    ----------
    tasks : sequence of Task
        From :func:`plan`.
    cfg : Section7Config
        Settings.
    jobs : int
        Worker processes; 1 runs everything in this process (compiled
        kernels then stay available to later calls in the process).
    progress : callable
        Progress lines (default: standard error), those of worker processes
        prefixed with the task name.  A
        :class:`~fjctl.experiments.progress.ProgressReport` also counts each
        finished run on its bar.
    task_done : callable, optional
        ``task_done(task, cache)`` is called in this process as each task
        finishes (in the order they finish), with the cache of every run
        done so far: a caller can analyse a section while the workers
        simulate the next.

    Returns
    -------
    RunCache
    """
    cache = RunCache()
    if jobs <= 1 or len(tasks) <= 1:
        for task in tasks:
            progress(f"[{task.name}]")
            cache.update(_run_task(task, cfg, progress))
            if task_done is not None:
                task_done(task, cache)
        return cache
    return _execute_in_pool(tasks, cfg, jobs, cache, progress, task_done)


def _execute_in_pool(
    tasks: Sequence[Task],
    cfg: Section7Config,
    jobs: int,
    cache: RunCache,
    progress: Progress,
    task_done: Callable[[Task, RunCache], None] | None = None,
) -> RunCache:
    # "spawn": a fresh interpreter per worker; forking a process whose
    # threads (a compiler's, matplotlib's) hold locks is not safe.
    context = multiprocessing.get_context("spawn")
    # The workers' progress comes back through a queue that this process
    # drains between waits: one writer to stderr, so the bar and the lines
    # of several workers do not overwrite each other.
    progress_queue = context.Queue()
    with ProcessPoolExecutor(max_workers=jobs, mp_context=context,
                             initializer=_init_worker, initargs=(progress_queue,)) as pool:
        futures = {pool.submit(_run_task, task, cfg): task for task in tasks}
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
            relay(progress_queue, progress)
            for future in finished:
                cache.update(future.result())
                if task_done is not None:
                    task_done(futures[future], cache)
    # the workers have exited and flushed the queue: its last lines
    relay(progress_queue, progress)
    progress_queue.close()
    return cache
