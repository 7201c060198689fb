"""Figures 4-15 of Section 7, drawn from scenario results.

Figures are built on :class:`matplotlib.figure.Figure` directly (rendered by
the Agg and PDF canvases on save), so nothing here touches pyplot's global
state or the user's backend.  Each ``figNN_*`` function returns a figure;
:func:`write_figures` saves all of them as PNG and PDF named with the
paper's figure numbers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from .runner import RunResult
from .runs import EKF_VARIANTS, SAMPLED_SUFFIX
from .scenarios import Scenario71, Scenario72, Scenario73

__all__ = ["FIGURE_NAMES", "check_formats", "supported_formats", "write_figures"]

#: File stems, by the paper's figure number.
FIGURE_NAMES: dict[int, str] = {
    4: "fig04_tracking_error",
    5: "fig05_slow_sliding_surface",
    6: "fig06_fast_sliding_surface",
    7: "fig07_rbf_compensation",
    8: "fig08_ekf_position_link1",
    9: "fig09_ekf_position_link2",
    10: "fig10_tracking_error_ekf",
    11: "fig11_torque_ekf",
    12: "fig12_tracking_error_comparison",
    13: "fig13_slow_sliding_surface_comparison",
    14: "fig14_fast_sliding_surface_comparison",
    15: "fig15_torque_comparison",
}

_COLORS = {
    "smc_eps10": "tab:blue",
    "smc_eps40": "tab:orange",
    "smc_eps50": "tab:green",
    "smc_rbf": "tab:red",
    "smc_rbf_ekf": "tab:purple",
    "smc_rbf_ekf_per_sample": "tab:pink",
    "smc_do": "tab:brown",
    "spc_ffc": "tab:gray",
    "ekf_conv": "tab:blue",
    "ekf_new": "tab:red",
    "ekf_new_exact": "tab:green",
}

#: Line styles: the per-sample covariance variant dashed.
_STYLES = {"smc_rbf_ekf_per_sample": "--"}

Getter = Callable[[RunResult], np.ndarray]


def _base_key(run: RunResult) -> str:
    """The run's name in its scenario (a sampled run's key without ``"_sampled"``)."""
    return run.key.removesuffix(SAMPLED_SUFFIX)


def _labels(label: str) -> str:
    return label.replace("eps_s", r"$\epsilon_s$")


def _per_link(
    runs: Sequence[RunResult],
    get: Getter,
    ylabel: str,
    title: str,
    *,
    zoom: tuple[float, float] | None = None,
    styles: dict[str, str] | None = None,
) -> Figure:
    """One row per link; with ``zoom`` a second column on that window."""
    n = get(runs[0]).shape[0]
    cols = 2 if zoom is not None else 1
    fig = Figure(figsize=(6.0 * cols, 2.6 * n + 0.6), layout="constrained")
    axes = fig.subplots(n, cols, squeeze=False, sharex="col")
    data = [get(run) for run in runs]
    # A run that diverges (peak > 20 times the median peak) would flatten all
    # others: it is drawn, but the axis limits follow the others.
    peaks = np.array([np.max(np.abs(v)) for v in data])
    off_scale = peaks > 20.0 * np.median(peaks) if len(runs) > 2 else np.zeros(len(runs), bool)
    limits = np.zeros((n, cols, 2))
    limits[..., 0], limits[..., 1] = np.inf, -np.inf
    for run, values, off in zip(runs, data, off_scale, strict=True):
        key = _base_key(run)
        style = {**_STYLES, **(styles or {})}.get(key, "-")
        label = _labels(run.label) + (" (off scale)" if off else "")
        for i in range(n):
            for c in range(cols):
                ax: Axes = axes[i, c]
                t, v = run.time, values[i]
                if c == 1 and zoom is not None:
                    mask = (t >= zoom[0]) & (t <= zoom[1])
                    t, v = t[mask], v[mask]
                ax.plot(t, v, style, lw=0.9, color=_COLORS.get(key), label=label)
                if not off and v.size:
                    limits[i, c] = (min(limits[i, c, 0], v.min()), max(limits[i, c, 1], v.max()))
    if np.any(off_scale):
        for i in range(n):
            for c in range(cols):
                lo, hi = limits[i, c]
                pad = 0.08 * max(hi - lo, 1e-12)
                axes[i, c].set_ylim(lo - pad, hi + pad)
    for i in range(n):
        axes[i, 0].set_ylabel(f"link {i + 1}: {ylabel}")
        for c in range(cols):
            axes[i, c].grid(True, alpha=0.3)
    for c in range(cols):
        axes[-1, c].set_xlabel("time (s)")
    if zoom is not None:
        axes[0, 1].set_title(f"zoom {zoom[0]:g}-{zoom[1]:g} s", fontsize=9)
    axes[0, 0].legend(fontsize=8, loc="best")
    fig.suptitle(title)
    return fig


def _zoom(cfg_t_on: float, cfg_t_off: float, horizon: float) -> tuple[float, float]:
    return (max(0.0, cfg_t_on - 0.5), min(horizon, cfg_t_off + 1.0))


def fig04(s71: Scenario71) -> Figure:
    """Figure 4: tracking error ``e = q_d - q`` of SMC (three ``eps_s``) and SMC+RBF."""
    c = s71.config
    return _per_link(list(s71.runs.values()), lambda r: r["qd"] - r["q"], "e (rad)",
                     "Figure 4. Trajectory tracking error e (Section 7.1)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon))


def fig05(s71: Scenario71) -> Figure:
    """Figure 5: slow sliding surface ``s_s`` (19)."""
    c = s71.config
    return _per_link(list(s71.runs.values()), lambda r: r["s_s"], "s_s (rad/s)",
                     "Figure 5. Slow sliding surface s_s (19)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon))


def fig06(s71: Scenario71) -> Figure:
    """Figure 6: fast sliding surface ``s_f`` (23)."""
    c = s71.config
    return _per_link(list(s71.runs.values()), lambda r: r["s_f"], "s_f (N m/s)",
                     "Figure 6. Fast sliding surface s_f (23)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon))


def fig07(s71: Scenario71) -> Figure:
    """Figure 7: RBF torque compensation ``(M + J) delta_hat_s`` of SMC+RBF (36).

    The thin black line is the 20 % model error ``0.2 (M ddq + C dq + G)``
    along the same motion, the torque the compensation has to supply (plus
    ``-(d1 + d2)`` during the disturbance).
    """
    c = s71.config
    run = s71.runs["smc_rbf"]
    fig = _per_link([run], lambda r: r["rbf_s"], "(M+J) delta_s (N m)",
                    "Figure 7. RBF compensation of the torque input (36)",
                    zoom=_zoom(c.t_on, c.t_off, c.horizon))
    if s71.model_error is not None:
        zoom = _zoom(c.t_on, c.t_off, c.horizon)
        mask = (run.time >= zoom[0]) & (run.time <= zoom[1])
        axes = fig.axes
        for i in range(s71.model_error.shape[0]):
            for c_idx, sel in ((0, slice(None)), (1, mask)):
                axes[2 * i + c_idx].plot(run.time[sel], s71.model_error[i][sel], "k-", lw=0.5,
                                         label="model error 0.2 (M ddq + C dq + G)")
        axes[0].legend(fontsize=8, loc="best")
    return fig


def _ekf_position(s72: Scenario72, link: int, number: int) -> Figure:
    run = s72.ekf_run
    fig = Figure(figsize=(7.0, 5.2), layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True)
    top.plot(run.time, run["q"][link], "k-", lw=1.6, label="true q")
    for name, _state, _jac, label in EKF_VARIANTS:
        q_hat = run[f"{name}_q_hat"][link]
        top.plot(run.time, q_hat, "--", lw=0.9, color=_COLORS[name], label=label)
        bottom.plot(run.time, run["q"][link] - q_hat, lw=0.9, color=_COLORS[name], label=label)
    top.set_ylabel(f"q{link + 1} (rad)")
    bottom.set_ylabel("q - q_hat (rad)")
    bottom.set_xlabel("time (s)")
    for ax in (top, bottom):
        ax.grid(True, alpha=0.3)
    top.legend(fontsize=8)
    fig.suptitle(f"Figure {number}. Position estimated by the EKFs, link {link + 1}\n"
                 "(trajectory (75), 20 % uncertainty, 0.001 rad noise)", fontsize=11)
    return fig


def fig08(s72: Scenario72) -> Figure:
    """Figure 8: link-1 position, true and estimated by each EKF."""
    return _ekf_position(s72, 0, 8)


def fig09(s72: Scenario72) -> Figure:
    """Figure 9: link-2 position, true and estimated by each EKF."""
    return _ekf_position(s72, 1, 9)


def fig10(s72: Scenario72) -> Figure:
    """Figure 10: tracking error of SMC+RBF+EKF and SMC+RBF."""
    c = s72.config
    return _per_link(list(s72.runs.values()), lambda r: r["qd"] - r["q"], "e (rad)",
                     "Figure 10. Trajectory tracking error e (Section 7.2)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon))


def fig11(s72: Scenario72) -> Figure:
    """Figure 11: torque input ``u`` of SMC+RBF+EKF and SMC+RBF."""
    c = s72.config
    return _per_link(list(s72.runs.values()), lambda r: r["u"], "u (N m)",
                     "Figure 11. Torque control input (Section 7.2)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon))


def _surface(s73: Scenario73, name: str) -> Getter:
    def get(run: RunResult) -> np.ndarray:
        if name in run.signals:
            return run[name]
        return s73.surfaces[_base_key(run)][name]

    return get


_POST_HOC = {"spc_ffc": ":"}


def fig12(s73: Scenario73) -> Figure:
    """Figure 12: tracking error of SMC+RBF+EKF, SMC+DO and SPC+FFC."""
    c = s73.config
    return _per_link(list(s73.runs.values()), lambda r: r["qd"] - r["q"], "e (rad)",
                     "Figure 12. Trajectory tracking error e (Section 7.3)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon))


def fig13(s73: Scenario73) -> Figure:
    """Figure 13: slow sliding surface (SPC+FFC's evaluated post hoc, dotted)."""
    c = s73.config
    return _per_link(list(s73.runs.values()), _surface(s73, "s_s"), "s_s (rad/s)",
                     "Figure 13. Slow sliding surface s_s (SPC+FFC: evaluated post hoc)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon), styles=_POST_HOC)


def fig14(s73: Scenario73) -> Figure:
    """Figure 14: fast sliding surface (SPC+FFC's evaluated post hoc, dotted)."""
    c = s73.config
    return _per_link(list(s73.runs.values()), _surface(s73, "s_f"), "s_f (N m/s)",
                     "Figure 14. Fast sliding surface s_f (SPC+FFC: evaluated post hoc)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon), styles=_POST_HOC)


def fig15(s73: Scenario73) -> Figure:
    """Figure 15: torque inputs of the three controllers."""
    c = s73.config
    return _per_link(list(s73.runs.values()), lambda r: r["u"], "u (N m)",
                     "Figure 15. Torque control inputs (Section 7.3)",
                     zoom=_zoom(c.t_on, c.t_off, c.horizon))


def supported_formats() -> tuple[str, ...]:
    """The figure file formats matplotlib can write here (``"png"``, ``"pdf"`` ...).

    Returns
    -------
    tuple of str
        Sorted extensions, as :meth:`matplotlib.figure.Figure.savefig` takes them.
    """
    return tuple(sorted(Figure().canvas.get_supported_filetypes()))


def check_formats(formats: Iterable[str]) -> tuple[str, ...]:
    """Validate figure formats before any figure is drawn.

    Parameters
    ----------
    formats : iterable of str
        Requested formats; case is ignored, repeats are dropped.

    Returns
    -------
    tuple of str
        The formats in lower case, in the order given.

    Raises
    ------
    TypeError
        If ``formats`` is a single string or holds something else than strings.
    ValueError
        If it is empty or names a format matplotlib cannot write.
    """
    if isinstance(formats, str):
        # a bare "png" would otherwise be read as the formats "p", "n", "g"
        raise TypeError(f"formats must be a sequence of format names, got the string {formats!r}")
    names = list(formats)
    bad_type = [f for f in names if not isinstance(f, str)]
    if bad_type:
        raise TypeError(f"formats must hold strings, got {bad_type!r}")
    wanted = list(dict.fromkeys(f.strip().lower() for f in names))
    if not wanted or "" in wanted:
        raise ValueError(f"formats must name at least one figure format and no empty one, "
                         f"got {names!r}")
    known = supported_formats()
    unknown = [f for f in wanted if f not in known]
    if unknown:
        raise ValueError(f"formats: unsupported figure format(s) {', '.join(unknown)}; "
                         f"supported: {', '.join(known)}")
    return tuple(wanted)


def write_figures(
    out_dir: Path,
    s71: Scenario71 | None = None,
    s72: Scenario72 | None = None,
    s73: Scenario73 | None = None,
    *,
    formats: Sequence[str] = ("png", "pdf"),
    dpi: int = 130,
    subtitle: str | None = None,
) -> list[Path]:
    """Draw and save the figures of the scenarios given.

    Parameters
    ----------
    out_dir : Path
        Output directory (created if needed).
    s71, s72, s73 : scenario results, optional
        Figures 4-7, 8-11 and 12-15 respectively.
    formats : sequence of str
        File formats (matplotlib names).
    dpi : int
        Resolution of raster formats.
    subtitle : str, optional
        A second title line (the sampled reading's figures, written to the
        ``sampled/`` subdirectory of the reproduction, say their period).

    Returns
    -------
    list of Path
        The files written.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    makers: list[tuple[int, Callable[[], Figure]]] = []
    if s71 is not None:
        makers += [(4, lambda: fig04(s71)), (5, lambda: fig05(s71)), (6, lambda: fig06(s71)),
                   (7, lambda: fig07(s71))]
    if s72 is not None:
        makers += [(8, lambda: fig08(s72)), (9, lambda: fig09(s72)), (10, lambda: fig10(s72)),
                   (11, lambda: fig11(s72))]
    if s73 is not None:
        makers += [(12, lambda: fig12(s73)), (13, lambda: fig13(s73)),
                   (14, lambda: fig14(s73)), (15, lambda: fig15(s73))]
    written = []
    for number, make in makers:
        fig = make()
        if subtitle:
            fig.suptitle(f"{fig.get_suptitle()}\n{subtitle}")
        for fmt in formats:
            path = out_dir / f"{FIGURE_NAMES[number]}.{fmt}"
            fig.savefig(path, dpi=dpi)
            written.append(path)
    return written
