r"""Where chattering appears: a map over eps_s, the sampling period and the boundary layer.

In continuous time the paper's torques are smooth at every switching gain:
``sat = atan`` of unit width leaves no chattering to speak of, and the
chattering claims of Section 7.1 are read as "partly" or "not reproduced".
A digital implementation changes that, through two choices the paper
leaves open: the sampling period ``Ts`` and the width of the boundary layer
of ``sat`` (the saturation factor of (21) and (25) is its inverse).  This
module maps chattering over

* ``eps_s`` in {10, 40, 50} (Section 7.1),
* ``Ts`` from 0.05 ms up to and beyond the stability limit of the sampled
  loop (:func:`fjctl.digital.stability.sampling_limit`),
* the width of ``sat``: 1 (the paper's ``atan``), 0.1, 0.01, 0.001,
* SMC and SMC+RBF, with and without measurement noise,

on the 20 %-perturbed arm of Section 7.1, every loop sampled (the plant by a
zero-order hold, the controllers of :mod:`fjctl.digital` evaluated once per
period).  Each cell records the chattering measures of the torque (total
variation rate and the power share above the cutoff, as in the continuous
reading), the total variation rate of the sliding variables ``s_s`` and
``s_f``, the RMS tracking error, and the status of the run (a run that
diverges is a result of the map, not an error).  :func:`claims_by_cell`
then says, cell by cell, where the chattering claims 7.1-b, 7.1-c and 7.1-f
hold, with the thresholds of :mod:`fjctl.experiments.claims`.
"""

from __future__ import annotations

import csv
import json
import math
import time
from collections.abc import Iterable, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .._validate import as_float, as_int, as_period, as_window_pair
from ..scenario import RobotSpec, TrackingScenario
from .claims import CHATTER_MIN_CHANGE, TRACKING_MIN_GAIN
from .progress import Progress, ProgressReport, advance, write_line

__all__ = [
    "CONTROLLERS",
    "Cell",
    "ChatteringMapSpec",
    "QUICK_SPEC",
    "add_command",
    "claims_by_cell",
    "map_figure",
    "robot_option",
    "run_cell",
    "run_map",
    "write_map",
]

#: Controllers of the map: the paper's SMC (22)+(27) and SMC+RBF (36)+(37).
CONTROLLERS = ("smc", "smc_rbf")


@dataclass(frozen=True)
class Cell:
    """One run of the map: a controller, a switching gain, a period, a width, noise or not.

    Attributes
    ----------
    controller : {"smc", "smc_rbf"}
        The controller.
    eps_s : float
        Slow switching gain.
    Ts : float
        Sampling period (s).
    width : float
        Boundary-layer width of ``sat`` (the saturation factor is its inverse).
    noise : bool
        With measurement noise.
    """

    controller: str
    eps_s: float
    Ts: float
    width: float
    noise: bool


@dataclass(frozen=True)
class ChatteringMapSpec:
    """The grid of the map and the settings every run shares.

    Parameters
    ----------
    eps_s : sequence of float
        Slow switching gains (Section 7.1: 10, 40, 50).
    periods : sequence of float
        Sampling periods (s).
    widths : sequence of float
        Boundary-layer widths of ``sat`` (the saturation factor is ``1 /
        width``; 1 is the paper's ``atan``).
    controllers : sequence of {"smc", "smc_rbf"}
        Controllers.
    noise : sequence of bool
        Without and/or with measurement noise.
    horizon : float
        Simulated time of each run (s).
    window : (float, float)
        Window of the measures (s): after the initial transient.
    cutoff_hz : float
        Cutoff of the high-frequency power share (Hz); the continuous
        reading's 25 Hz, ten times the 2.5 Hz of trajectory (74).
    noise_amplitude : float
        Amplitude (rad) of the uniform noise on the measured motor angles,
        drawn afresh at every sample (:func:`fjctl.signals.measurement_noise`);
        the 1e-3 rad of the reproduction's EKF runs by default.
    velocity_noise : float
        Amplitude (rad/s) of the noise on the measured motor speeds (none by
        default: the paper adds noise to positions only).
    uncertainty : float
        Factor on ``M``, ``C`` and ``G`` of the true arm (Section 7.1: 1.2).
    seed : int
        Seed of the noise.
    compiled : bool
        Step the loops in C (interpreted, with a warning, on a machine
        without a C compiler); False steps the interpreted diagrams (no
        compilation: for a few short runs).
    robot : fjctl.scenario.RobotSpec
        The arm (default the paper's).  On another arm the gains are
        designed for each period (:func:`fjctl.scenario.scenario_gains`)
        and the trajectory is (74)'s form on every joint
        (:class:`fjctl.scenario.TrackingScenario`).
    offset : float or tuple of float
        The configuration (rad) the trajectory moves about, and the arm's
        start (at rest, springs unloaded); 0 on the paper's arm.
    """

    eps_s: tuple[float, ...] = (10.0, 40.0, 50.0)
    periods: tuple[float, ...] = (5e-5, 1e-4, 2e-4, 2.5e-4, 3e-4, 4e-4)
    widths: tuple[float, ...] = (1.0, 1e-1, 1e-2, 1e-3)
    controllers: tuple[str, ...] = CONTROLLERS
    noise: tuple[bool, ...] = (False, True)
    horizon: float = 3.0
    window: tuple[float, float] = (1.0, 3.0)
    cutoff_hz: float = 25.0
    noise_amplitude: float = 1e-3
    velocity_noise: float = 0.0
    uncertainty: float = 1.2
    seed: int = 0
    compiled: bool = True
    robot: RobotSpec = field(default_factory=RobotSpec)
    offset: float | tuple[float, ...] = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.robot, RobotSpec):
            raise ValueError(f"ChatteringMapSpec.robot must be a fjctl.scenario.RobotSpec, got "
                             f"{type(self.robot).__name__}")
        if isinstance(self.offset, (list, tuple)):
            object.__setattr__(self, "offset", tuple(
                as_float(v, "ChatteringMapSpec.offset") for v in self.offset))
        else:
            object.__setattr__(self, "offset", as_float(self.offset, "ChatteringMapSpec.offset"))
        for name in ("eps_s", "periods", "widths"):
            check = as_period if name == "periods" else as_float
            values = tuple(check(v, f"ChatteringMapSpec.{name}") for v in getattr(self, name))
            if not values or any(v <= 0 for v in values):
                raise ValueError(f"ChatteringMapSpec.{name} must be non-empty and positive, "
                                 f"got {getattr(self, name)!r}")
            object.__setattr__(self, name, values)
        unknown = [c for c in self.controllers if c not in CONTROLLERS]
        if not self.controllers or unknown:
            raise ValueError(f"ChatteringMapSpec.controllers must be among {CONTROLLERS}, "
                             f"got {self.controllers!r}")
        if not self.noise or any(not isinstance(v, bool) for v in self.noise):
            raise ValueError(f"ChatteringMapSpec.noise must be bools, got {self.noise!r}")
        horizon = as_float(self.horizon, "ChatteringMapSpec.horizon")
        start, stop = as_window_pair(self.window, "ChatteringMapSpec.window",
                                     ends=("start", "stop"))
        if not 0 <= start < stop <= horizon:
            raise ValueError(f"ChatteringMapSpec.window must lie in [0, horizon = {horizon}] "
                             f"with start < stop, got {self.window!r}")
        as_int(self.seed, "ChatteringMapSpec.seed", minimum=0)

    def cells(self) -> list[Cell]:
        """Every run of the map, in a fixed order (controller, noise, width, eps_s, Ts)."""
        return [Cell(c, e, T, w, n) for c in self.controllers for n in self.noise
                for w in self.widths for e in self.eps_s for T in self.periods]

    def record(self) -> dict[str, Any]:
        """The spec as JSON-serialisable data."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "robot"}
        out = {k: list(v) if isinstance(v, tuple) else v for k, v in out.items()}
        out["robot"] = self.robot.record()
        return out

    def scenario(self, cell: Cell) -> TrackingScenario:
        """The cell's run as a scenario description.

        The map's loop is the tracking scenario without the disturbance
        pulse, the controller fed back the measured states, with noise on
        them in a noisy cell.
        """
        return TrackingScenario(robot=self.robot, controller=cell.controller, Ts=cell.Ts,
                                horizon=self.horizon, eps_s=cell.eps_s, sat_width=cell.width,
                                offset=self.offset, scale_M=self.uncertainty,
                                scale_C=self.uncertainty, scale_G=self.uncertainty,
                                disturbance_scale=0.0, noise_amplitude=self.noise_amplitude,
                                noise_seed=self.seed, feedback_noise=cell.noise,
                                velocity_noise=self.velocity_noise)


def _tv_rate(t: np.ndarray, x: np.ndarray, window: tuple[float, float]) -> list[float]:
    from fjctl import metrics

    return [float(v) for v in np.atleast_1d(metrics.total_variation_rate(t, x.T, *window))]


def run_cell(cell: Cell, spec: ChatteringMapSpec) -> dict[str, Any]:
    """Simulate one cell and measure it.

    Parameters
    ----------
    cell : Cell
        The run.
    spec : ChatteringMapSpec
        Shared settings.

    Returns
    -------
    dict
        The cell's fields, ``status`` (``"ok"``; ``"diverged"`` for a state
        beyond its bound or not finite, ``"failed"`` for a budget exhausted:
        :func:`fjctl.scenario.run_status`), ``reason`` (the
        :class:`fjctl.SimulationError` message of a stopped run),
        ``tv_u`` and ``hf_u`` (per link), ``tv_s_s``, ``tv_s_f``,
        ``rms_e`` (per link, rad), ``max_abs_u`` (N m), ``wall_time_s``
        and ``steps``.
    """
    import fjctl
    from fjctl import metrics
    from fjctl.scenario import run_status

    row: dict[str, Any] = asdict(cell)
    start = time.perf_counter()
    try:
        resp, _, _ = spec.scenario(cell).simulate(fused=None if spec.compiled else False,
                                                  quiet=False)
    except fjctl.SimulationError as exc:
        # a state beyond its bound is a divergence; a budget exhausted is a failure
        row.update(status=run_status(exc), reason=str(exc),
                   wall_time_s=time.perf_counter() - start)
        return row
    t = np.asarray(resp.time)
    u = fjctl.signal(resp, "u")
    e = fjctl.signal(resp, "qd") - fjctl.signal(resp, "q")
    w0, w1 = spec.window
    measures = metrics.chattering_measures(t, u.T, spec.cutoff_hz, t_start=w0, t_stop=w1)
    inside = (t >= w0) & (t <= w1)
    row.update(
        status="ok", reason="",
        tv_u=[float(v) for v in measures.total_variation_rate],
        hf_u=[float(v) for v in measures.high_frequency_power_share],
        tv_s_s=_tv_rate(t, fjctl.signal(resp, "s_s"), spec.window),
        tv_s_f=_tv_rate(t, fjctl.signal(resp, "s_f"), spec.window),
        rms_e=[float(v) for v in np.atleast_1d(metrics.rms(t, e.T, w0, w1))],
        max_abs_u=float(np.abs(u[:, inside]).max()),
        wall_time_s=time.perf_counter() - start, steps=int(resp.rhs_calls),
    )
    return row


def run_map(
    spec: ChatteringMapSpec, *, workers: int = 1, progress: Progress = write_line,
) -> list[dict[str, Any]]:
    """Run every cell of the map.

    Parameters
    ----------
    spec : ChatteringMapSpec
        The grid.
    workers : int
        Worker processes (1: this process).  Each worker compiles the
        sampled loops' kernels once (or loads them from the on-disk cache).
    progress : callable
        Progress lines; a :class:`~fjctl.experiments.progress.ProgressReport`
        also counts the cells on its bar.

    Returns
    -------
    list of dict
        One row per cell (:func:`run_cell`), in the order of
        :meth:`ChatteringMapSpec.cells`.
    """
    workers = as_int(workers, "workers", minimum=1)
    cells = spec.cells()
    rows: dict[int, dict[str, Any]] = {}

    def done(i: int, row: dict[str, Any]) -> None:
        rows[i] = row
        advance(progress, 1)
        what = row["status"] if row["status"] != "ok" else \
            f"TV(u) {', '.join(f'{v:.3g}' for v in row['tv_u'])} N m/s"
        progress(f"  {row['controller']} eps_s={row['eps_s']:g} Ts={row['Ts'] * 1e3:g} ms "
                 f"width={row['width']:g} noise={row['noise']}: {what} "
                 f"({row['wall_time_s']:.1f} s)")

    if workers == 1:
        for i, cell in enumerate(cells):
            done(i, run_cell(cell, spec))
    else:
        import multiprocessing

        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=workers, mp_context=context) as pool:
            futures = {pool.submit(run_cell, cell, spec): i for i, cell in enumerate(cells)}
            pending = set(futures)
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    done(futures[future], future.result())
    return [rows[i] for i in range(len(cells))]


def _index(rows: Iterable[dict[str, Any]]) -> dict[tuple[Any, ...], dict[str, Any]]:
    return {(r["controller"], r["eps_s"], r["Ts"], r["width"], r["noise"]): r for r in rows}


def _rel(a: float, b: float) -> float:
    return (b - a) / a if a else math.inf


def claims_by_cell(rows: Sequence[dict[str, Any]], spec: ChatteringMapSpec) -> list[dict[str, Any]]:
    """Where the chattering claims of Section 7.1 hold, per (Ts, width, noise).

    With the thresholds of the claims of the continuous reading
    (:mod:`fjctl.experiments.claims`):

    * **7.1-b** chattering grows with ``eps_s``: the total variation rate
      and the high-frequency share of ``u`` of SMC grow from each gain to
      the next on both links, by more than ``CHATTER_MIN_CHANGE`` from the
      smallest gain to the largest;
    * **7.1-c** 40 to 50: the RMS error of SMC improves by less than
      ``TRACKING_MIN_GAIN`` and less than half the improvement 10 to 40,
      while the mean total variation grows by more than
      ``CHATTER_MIN_CHANGE`` and more than 10 to 40;
    * **7.1-f** SMC+RBF at the smallest gain has both measures more than
      ``CHATTER_MIN_CHANGE`` below SMC at the largest, on both links.

    A claim needs every run it compares to have finished (``None``
    otherwise, with the reason).

    Parameters
    ----------
    rows : sequence of dict
        From :func:`run_map`.
    spec : ChatteringMapSpec
        The map's grid (``eps_s`` must hold at least two gains; 7.1-c needs
        40 and 50, 7.1-f needs SMC+RBF).

    Returns
    -------
    list of dict
        One entry per ``(Ts, width, noise)``: ``"7.1-b"``, ``"7.1-c"``,
        ``"7.1-f"`` each True, False or None, and ``"why"``.
    """
    by = _index(rows)
    gains = sorted(spec.eps_s)
    out = []
    for noise in spec.noise:
        for width in spec.widths:
            for Ts in spec.periods:
                found = [by.get(("smc", e, Ts, width, noise)) for e in gains]
                smc = [r for r in found if r is not None and r["status"] == "ok"]
                entry: dict[str, Any] = {"Ts": Ts, "width": width, "noise": noise}
                if len(smc) < len(gains):
                    entry.update({"7.1-b": None, "7.1-c": None, "7.1-f": None,
                                  "why": "an SMC run diverged, failed or is missing"})
                    out.append(entry)
                    continue
                tv = np.array([r["tv_u"] for r in smc])  # (gains, links)
                hf = np.array([r["hf_u"] for r in smc])
                grows = all(
                    bool(np.all(np.diff(m[:, k]) > 0)) and _rel(m[0, k], m[-1, k])
                    > CHATTER_MIN_CHANGE for m in (tv, hf) for k in range(m.shape[1]))
                entry["7.1-b"] = grows
                if 40.0 in gains and 50.0 in gains and gains[0] < 40.0:
                    i10, i40, i50 = 0, gains.index(40.0), gains.index(50.0)
                    rms = [float(np.linalg.norm(r["rms_e"])) for r in smc]
                    tvm = tv.mean(axis=1)
                    gain_10_40, gain_40_50 = -_rel(rms[i10], rms[i40]), -_rel(rms[i40], rms[i50])
                    tv_10_40, tv_40_50 = _rel(tvm[i10], tvm[i40]), _rel(tvm[i40], tvm[i50])
                    entry["7.1-c"] = bool(
                        gain_40_50 < TRACKING_MIN_GAIN and gain_40_50 < 0.5 * gain_10_40
                        and tv_40_50 > CHATTER_MIN_CHANGE and tv_40_50 > tv_10_40)
                else:
                    entry["7.1-c"] = None
                rbf = by.get(("smc_rbf", gains[0], Ts, width, noise))
                if rbf is None or rbf["status"] != "ok":
                    entry["7.1-f"] = None
                else:
                    entry["7.1-f"] = bool(
                        all(a < (1 - CHATTER_MIN_CHANGE) * b
                            for a, b in zip(rbf["tv_u"], smc[-1]["tv_u"], strict=True))
                        and all(a < (1 - CHATTER_MIN_CHANGE) * b
                                for a, b in zip(rbf["hf_u"], smc[-1]["hf_u"], strict=True)))
                entry["why"] = (f"SMC TV(u) mean by eps_s {gains}: "
                                f"{', '.join(f'{v:.3g}' for v in tv.mean(axis=1))} N m/s")
                out.append(entry)
    return out


def map_figure(rows: Sequence[dict[str, Any]], spec: ChatteringMapSpec, *, noise: bool,
               measure: str = "tv_u") -> Any:
    """Heatmaps of one measure over (Ts, width): one panel per controller and ``eps_s``.

    Parameters
    ----------
    rows : sequence of dict
        From :func:`run_map`.
    spec : ChatteringMapSpec
        The grid.
    noise : bool
        Which half of the map.
    measure : {"tv_u", "hf_u", "tv_s_s", "tv_s_f"}
        The measure, averaged over the links; diverged and failed cells are
        hatched and marked "x".

    Returns
    -------
    matplotlib.figure.Figure
    """
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize

    by = _index(rows)
    periods, widths = list(spec.periods), list(spec.widths)
    panels = [(c, e) for c in spec.controllers for e in spec.eps_s]
    values = np.full((len(panels), len(widths), len(periods)), np.nan)
    for p, (c, e) in enumerate(panels):
        for i, w in enumerate(widths):
            for j, T in enumerate(periods):
                r = by.get((c, e, T, w, noise))
                if r is not None and r["status"] == "ok":
                    values[p, i, j] = float(np.mean(r[measure]))
    finite = values[np.isfinite(values)]
    positive = finite[finite > 0]
    share = measure == "hf_u"
    norm = Normalize(0.0, 1.0) if share else (
        LogNorm(positive.min(), positive.max()) if positive.size else Normalize())
    ncol = len(spec.eps_s)
    fig, axes = plt.subplots(len(spec.controllers), ncol, figsize=(3.2 * ncol + 1.2,
                                                                   2.6 * len(spec.controllers)),
                             squeeze=False, constrained_layout=True)
    image = None
    for p, (c, e) in enumerate(panels):
        ax = axes[p // ncol][p % ncol]
        image = ax.imshow(values[p], origin="lower", aspect="auto", norm=norm, cmap="viridis")
        for i in range(len(widths)):
            for j in range(len(periods)):
                if not np.isfinite(values[p, i, j]):
                    ax.text(j, i, "x", ha="center", va="center", color="crimson")
        ax.set_xticks(range(len(periods)), [f"{T * 1e3:g}" for T in periods])
        ax.set_yticks(range(len(widths)), [f"{w:g}" for w in widths])
        ax.set_title(f"{'SMC+RBF' if c == 'smc_rbf' else 'SMC'}, eps_s = {e:g}", fontsize=9)
        ax.set_xlabel("Ts (ms)")
        ax.set_ylabel("width of sat")
    label = {"tv_u": "total variation rate of u (N m/s)", "hf_u": "power share of u above "
             f"{spec.cutoff_hz:g} Hz", "tv_s_s": "total variation rate of s_s",
             "tv_s_f": "total variation rate of s_f"}[measure]
    if image is not None:
        fig.colorbar(image, ax=axes, label=label + ", mean of the links")
    fig.suptitle(f"Chattering of the sampled loop ({'with' if noise else 'without'} measurement "
                 f"noise); x: diverged or failed", fontsize=10)
    return fig


def write_map(rows: Sequence[dict[str, Any]], spec: ChatteringMapSpec, out: Path | str,
              formats: Sequence[str] = ("png",)) -> list[Path]:
    """Write the map: ``chattering_map.json``, ``chattering_map.csv``, the figures.

    Parameters
    ----------
    rows : sequence of dict
        From :func:`run_map`.
    spec : ChatteringMapSpec
        The grid.
    out : path
        Directory (created).
    formats : sequence of str
        Figure formats.

    Returns
    -------
    list of Path
        The files written.
    """
    import matplotlib.pyplot as plt

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written = []
    claims = claims_by_cell(rows, spec)
    path = out / "chattering_map.json"
    path.write_text(json.dumps({"spec": spec.record(), "cells": list(rows), "claims": claims},
                               indent=1))
    written.append(path)
    path = out / "chattering_map.csv"
    columns = ["controller", "eps_s", "Ts", "width", "noise", "status", "tv_u", "hf_u",
               "tv_s_s", "tv_s_f", "rms_e", "max_abs_u", "wall_time_s", "reason"]
    with path.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for r in rows:
            writer.writerow([";".join(f"{v:.6g}" for v in r[c]) if isinstance(r.get(c), list)
                             else r.get(c, "") for c in columns])
    written.append(path)
    for noise in spec.noise:
        for measure in ("tv_u", "hf_u"):
            fig = map_figure(rows, spec, noise=noise, measure=measure)
            for fmt in formats:
                path = out / f"chattering_map_{measure}_{'noise' if noise else 'clean'}.{fmt}"
                fig.savefig(path, dpi=120)
                written.append(path)
            plt.close(fig)
    return written


def main_map(spec: ChatteringMapSpec, out: Path | str, *, workers: int = 1,
             quiet: bool = False, bar: bool | None = None) -> list[Path]:
    """Run and write the map with a progress bar (the ``fjctl chattering-map`` command).

    Parameters
    ----------
    spec : ChatteringMapSpec
        The grid.
    out : path
        Output directory.
    workers : int
        Worker processes.
    quiet : bool
        No progress output.
    bar : bool, optional
        Draw the bar (default: on a terminal).

    Returns
    -------
    list of Path
    """
    with ProgressReport(len(spec.cells()), quiet=quiet, bar=bar, desc="cells") as progress:
        rows = run_map(spec, workers=workers, progress=progress)
    return write_map(rows, spec, out)


#: The map of ``fjctl chattering-map --quick``: 16 short runs, a smoke test of the whole path.
QUICK_SPEC = ChatteringMapSpec(eps_s=(10.0, 50.0), periods=(1e-4, 4e-4), widths=(1.0, 1e-2),
                               noise=(False,), horizon=0.5, window=(0.2, 0.5))


def robot_option(value: str) -> tuple[RobotSpec, float | tuple[float, ...]]:
    """The robot of ``--robot``: a model name, or a study spec's ``[robot]``.

    Parameters
    ----------
    value : str
        A factory of :mod:`fjctl.models` or ``module:function``; or a study
        spec (a TOML file, or a shipped spec's name) whose ``[robot]`` table
        and ``trajectory_offset`` setting are taken.

    Returns
    -------
    (RobotSpec, offset)

    Raises
    ------
    ValueError, FileNotFoundError
        For a bad name or spec.
    """
    from ..studies.spec import SPECS, StudySpec

    if value in SPECS or value.endswith(".toml"):
        settings = StudySpec.from_toml(value).settings
        return settings.robot, settings.trajectory_offset
    return RobotSpec(model=value), 0.0


def _cmd_map(args: Any) -> int:
    import dataclasses
    import sys

    import fjctl

    spec = QUICK_SPEC if args.quick else ChatteringMapSpec()
    try:
        workers = as_int(args.workers, "--workers", minimum=1)
        if args.robot is not None:
            robot, offset = robot_option(args.robot)
            spec = dataclasses.replace(spec, robot=robot, offset=offset)
    except (TypeError, ValueError, FileNotFoundError) as exc:
        print(f"fjctl chattering-map: {exc}", file=sys.stderr)
        return 2
    start = time.perf_counter()
    try:
        written = main_map(spec, args.out, workers=workers, quiet=args.quiet)
    except (fjctl.SimulationError, OSError) as exc:
        print(f"fjctl chattering-map: failed: {exc}", file=sys.stderr)
        return 1
    if not args.quiet:
        print(f"fjctl chattering-map: {len(spec.cells())} runs in "
              f"{time.perf_counter() - start:.0f} s; wrote {len(written)} files to {args.out}",
              file=sys.stderr)
    return 0


def add_command(sub: Any) -> None:
    """Register ``chattering-map`` on the ``fjctl`` sub-command parser.

    Parameters
    ----------
    sub : argparse._SubParsersAction
        The parser's sub-commands.
    """
    parser = sub.add_parser(
        "chattering-map",
        help="map chattering of the sampled loops over eps_s x Ts x boundary-layer width",
        description="Simulate SMC and SMC+RBF in sampled data over the grid of "
        "ChatteringMapSpec (eps_s, the sampling period, the width of sat, with and without "
        "noise); write chattering_map.json, chattering_map.csv and heatmaps to --out.",
        epilog="Exit status: 0 when the map was written (runs that diverged or exhausted their "
        "budgets are results of the map); 1 when a run raised another error or the output "
        "could not be written; 2 for bad arguments.")
    parser.add_argument("--out", default="chattering_map", help="output directory")
    parser.add_argument("--quick", action="store_true",
                        help="16 runs of 0.5 s (a smoke test of the whole path)")
    parser.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    parser.add_argument("--quiet", action="store_true", help="no progress output")
    parser.add_argument("--robot", default=None,
                        help="the arm: a built-in model, module:function, or a study spec "
                        "(FILE.toml or a shipped name) whose [robot] and trajectory_offset "
                        "are used; default the paper's arm")
    parser.set_defaults(func=_cmd_map)
