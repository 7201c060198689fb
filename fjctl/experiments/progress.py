"""Progress of the Section 7 work, on stderr through tqdm.

The reproduction reports two things while it works: lines (a section's
header, each run's start and end with its wall times) and, on a terminal, a
bar over the runs planned.  Both go to standard error, so that standard
output stays free for whatever a caller pipes, and a log that is not a
terminal (CI) gets the lines without the bar's carriage returns.

A *progress* argument of the experiment functions is any callable taking one
line (``lambda line: None`` silences them); the default, :func:`write_line`,
writes it to stderr through :func:`tqdm.tqdm.write`, which keeps an active
bar intact.  :class:`ProgressReport` is such a callable that also owns the
bar: :func:`fjctl.experiments.plan.execute` advances it by one as each run
finishes.  A worker process reports through a :class:`QueueProgress`, whose
lines and finished runs the parent passes on with :func:`relay`.
"""

from __future__ import annotations

import queue
import sys
from collections.abc import Callable
from typing import IO, Any

from tqdm import tqdm

__all__ = ["Progress", "ProgressReport", "QueueProgress", "advance", "relay", "write_line"]

#: Receives progress lines (any callable of one string).
Progress = Callable[[str], None]


def write_line(line: str) -> None:
    """Write one progress line to standard error (through tqdm, so a bar stays intact).

    Parameters
    ----------
    line : str
        The line, without its newline.
    """
    # sys.stderr is looked up on every call: a caller (or a test) that
    # redirects it after import gets the lines.
    tqdm.write(line, file=sys.stderr)


class _CountsRuns:
    """Base of the progress callables that also count finished runs."""

    def __call__(self, line: str) -> None:
        raise NotImplementedError

    def advance(self, runs: int = 1) -> None:
        raise NotImplementedError


def advance(progress: Progress, runs: int = 1) -> None:
    """Count finished runs on ``progress`` if it counts them.

    Parameters
    ----------
    progress : callable
        Any progress callable; a :class:`ProgressReport` or
        :class:`QueueProgress` counts the runs, a plain function only takes
        lines and is left alone.
    runs : int
        Number of runs that finished.
    """
    if isinstance(progress, _CountsRuns):
        progress.advance(runs)


class QueueProgress(_CountsRuns):
    """Progress of a worker process: lines and finished runs put on a queue.

    The parent process drains the queue with :func:`relay` into its own
    :class:`ProgressReport`, so that one process writes to stderr and the
    workers' lines do not break its bar.

    Parameters
    ----------
    progress_queue : multiprocessing.Queue
        Shared with the parent (passed to the worker when it starts).
    prefix : str
        Put before each line (the task's name, for example ``"[SMC] "``).
    """

    def __init__(self, progress_queue: Any, prefix: str = "") -> None:
        self.progress_queue = progress_queue
        self.prefix = prefix

    def __call__(self, line: str) -> None:
        """Queue one line (stripped of its indentation, behind the prefix)."""
        self.progress_queue.put(("line", self.prefix + line.strip()))

    def advance(self, runs: int = 1) -> None:
        """Queue ``runs`` finished runs.

        Parameters
        ----------
        runs : int
            Number of runs that finished.
        """
        self.progress_queue.put(("advance", runs))


def relay(progress_queue: Any, progress: Progress) -> int:
    """Pass what :class:`QueueProgress` objects queued on to ``progress``; do not wait.

    Parameters
    ----------
    progress_queue : multiprocessing.Queue
        The workers' queue.
    progress : callable
        Receives the lines; finished runs are counted on it with
        :func:`advance`.

    Returns
    -------
    int
        Number of queued items passed on.
    """
    count = 0
    while True:
        try:
            kind, value = progress_queue.get_nowait()
        except queue.Empty:
            return count
        count += 1
        if kind == "line":
            progress(value)
        else:
            advance(progress, value)


class ProgressReport(_CountsRuns):
    """Progress lines and a bar over the planned runs, on standard error through tqdm.

    Parameters
    ----------
    total : int
        Runs planned (the bar's length); 0 for a bar without a known end.
    quiet : bool
        Report nothing: no lines, no bar.
    bar : bool, optional
        Draw the bar (True) or not (False).  Default: only when the bar's
        stream is a terminal (tqdm's ``disable=None``), so a log file or a
        CI log gets the lines alone.
    sink : callable, optional
        Where lines go instead of stderr (the bar stays on stderr).
    desc : str
        The bar's label.
    file : file-like, optional
        Stream of the bar and of the lines (default ``sys.stderr`` at
        construction).

    Raises
    ------
    TypeError
        If ``quiet`` is not a bool, ``bar`` not a bool or None, ``sink`` not
        callable, or ``total`` not an integer.
    ValueError
        If ``total`` is negative.

    Notes
    -----
    Close it (or use it as a context manager) to remove the bar before
    further output; the lines written meanwhile stay.
    """

    def __init__(
        self,
        total: int = 0,
        *,
        quiet: bool = False,
        bar: bool | None = None,
        sink: Progress | None = None,
        desc: str = "runs",
        file: IO[str] | None = None,
    ) -> None:
        if not isinstance(quiet, bool):
            raise TypeError(f"quiet must be a bool, got {type(quiet).__name__}")
        if bar is not None and not isinstance(bar, bool):
            raise TypeError(f"bar must be True, False or None, got {bar!r}")
        if sink is not None and not callable(sink):
            raise TypeError(f"sink must be a callable taking one line, got {type(sink).__name__}")
        if isinstance(total, bool) or not isinstance(total, int):
            raise TypeError(f"total must be an integer >= 0, got {total!r}")
        if total < 0:
            raise ValueError(f"total must be an integer >= 0, got {total}")
        self.quiet = quiet
        self._sink = sink
        # a disabled tqdm bar ignores update(): the count is kept here
        self._done = 0
        self._file = sys.stderr if file is None else file
        disable: bool | None = True if quiet else (None if bar is None else not bar)
        # mininterval=0: a run takes seconds, so every finished run is drawn
        # (tqdm's default skips updates within 0.1 s of the last drawing).
        self._bar = tqdm(total=total or None, desc=desc, unit="run", file=self._file,
                         disable=disable, leave=False, dynamic_ncols=True, mininterval=0)
        self._shows_bar = not self._bar.disable

    @property
    def shows_bar(self) -> bool:
        """Whether a bar is drawn (decided at construction)."""
        return self._shows_bar

    @property
    def done(self) -> int:
        """Runs counted so far."""
        return self._done

    def __call__(self, line: str) -> None:
        """Report one line (nothing when quiet)."""
        if self.quiet:
            return
        if self._sink is not None:
            self._sink(line)
        else:
            # tqdm.write clears the bar, writes the line and redraws the bar
            self._bar.write(line, file=self._file)

    def advance(self, runs: int = 1) -> None:
        """Count ``runs`` finished runs on the bar.

        Parameters
        ----------
        runs : int
            Number of runs that finished.
        """
        self._done += runs
        self._bar.update(runs)

    def close(self) -> None:
        """Remove the bar (lines already written stay)."""
        self._bar.close()

    def __enter__(self) -> ProgressReport:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()
