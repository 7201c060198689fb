"""Numbers of Section 7 from simulated runs: RMS, chattering, Table 2 criteria.

Every function returns plain dicts of floats and lists (JSON-ready) with the
window it used; units are rad for errors, s for times, N m/s for total
variation rates and 1 for power shares.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .. import metrics
from .._validate import as_float_array
from ..robot import FlexibleJointRobot
from .config import Section7Config
from .runner import RunResult

__all__ = [
    "chattering",
    "estimation_rms",
    "lumped_model_error",
    "post_hoc_surfaces",
    "table2_criteria",
    "tracking_rms",
]


def _floats(values: Any) -> list[float]:
    return [float(v) for v in np.atleast_1d(values)]


def tracking_rms(run: RunResult, window: tuple[float, float] | None = None) -> dict[str, Any]:
    """RMS of the tracking error ``e = q_d - q`` (18) per link and of its norm.

    Parameters
    ----------
    run : RunResult
        A tracking run.
    window : (float, float), optional
        Window (s); default the whole run.

    Returns
    -------
    dict
        ``per_link`` (rad), ``norm`` (rad), ``window_s``.
    """
    t, e = run.time, run.error()
    start, stop = window if window is not None else (float(t[0]), float(t[-1]))
    return {
        "per_link": _floats(metrics.rms(t, e, start, stop)),
        "norm": float(metrics.rms_norm(t, e, start, stop)),
        "window_s": [start, stop],
    }


def chattering(
    run: RunResult, signal: str, window: tuple[float, float], cutoff_hz: float
) -> dict[str, Any]:
    """Total variation rate and high-frequency power share of a torque signal.

    Parameters
    ----------
    run : RunResult
        A run.
    signal : str
        Torque signal (``"u"``, ``"u_s"``, ``"u_f"``).
    window : (float, float)
        Window (s).
    cutoff_hz : float
        Cutoff of the power share (Hz).

    Returns
    -------
    dict
        ``total_variation_rate`` (N m/s per joint), ``hf_power_share``
        (per joint), ``window_s``, ``cutoff_hz``, ``signal``.
    """
    measures = metrics.chattering_measures(
        run.time, run[signal].T, cutoff_hz, t_start=window[0], t_stop=window[1]
    )
    return {
        "signal": signal,
        "total_variation_rate": _floats(measures.total_variation_rate),
        "hf_power_share": _floats(measures.high_frequency_power_share),
        "window_s": [float(window[0]), float(window[1])],
        "cutoff_hz": float(cutoff_hz),
    }


def estimation_rms(run: RunResult, q_hat: str, window: tuple[float, float]) -> dict[str, Any]:
    """RMS of the link-position estimation error ``q - q_hat`` of one EKF (Table 1).

    Parameters
    ----------
    run : RunResult
        A run with an EKF.
    q_hat : str
        The estimate's signal name (``"ekf_new_q_hat"`` in the EKF comparison
        run, where names carry the EKF's block name; ``"q_hat"`` in a
        single-estimator loop).
    window : (float, float)
        Window (s): the "trip of time T = 0.6 s" of Table 1.

    Returns
    -------
    dict
        ``per_link``, ``norm`` (rad), ``max_abs`` (rad, per link), ``window_s``.
    """
    t = run.time
    err = (run["q"] - run[q_hat]).T
    return {
        "per_link": _floats(metrics.rms(t, err, *window)),
        "norm": float(metrics.rms_norm(t, err, *window)),
        "max_abs": _floats(metrics.maximum_deviation(t, err, *window)),
        "window_s": [float(window[0]), float(window[1])],
    }


def table2_criteria(run: RunResult, cfg: Section7Config) -> dict[str, Any]:
    """The five criteria of Table 2 for one run, with their bands and windows.

    Parameters
    ----------
    run : RunResult
        A tracking run with disturbances.
    cfg : Section7Config
        Gives the disturbance window, horizon and :class:`Table2Criteria`.

    Returns
    -------
    dict
        ``adjusting_time_s``, ``recovery_time_s``,
        ``recovery_time_after_removal_s``, ``steady_state_error_rad``,
        ``maximum_deviation_rad``, ``rms_rad`` (per link), ``rms_norm_rad``;
        ``inf`` (JSON ``Infinity``) marks a link that did not settle.
    """
    t, e = run.time, run.error()
    crit = cfg.criteria
    win = crit.windows(cfg.t_on, cfg.t_off, run.horizon)
    summary = metrics.summarize(
        t,
        e,
        band=crit.band,
        t0=win["adjusting_time"][0],
        t_disturbance=cfg.t_on,
        recovery_stop=win["recovery_time"][1],
        deviation_window=tuple(win["maximum_deviation"]),
        steady_window=crit.steady_window,
        steady_stop=win["steady_state_error"][1],
        rms_window=tuple(win["rms"]),
    )
    after = metrics.recovery_time(t, e, cfg.t_off, crit.band, t_stop=run.horizon)
    return {
        "adjusting_time_s": _floats(summary.adjusting_time),
        "recovery_time_s": _floats(summary.recovery_time),
        "recovery_time_after_removal_s": _floats(after),
        "steady_state_error_rad": _floats(summary.steady_state_error),
        "maximum_deviation_rad": _floats(summary.maximum_deviation),
        "rms_rad": _floats(summary.rms),
        "rms_norm_rad": float(summary.rms_norm),
        "windows": win,
    }


def post_hoc_surfaces(
    run: RunResult, robot: FlexibleJointRobot, A_s: float = 7.0, A_f: float = 400.0
) -> dict[str, np.ndarray]:
    """The SMC's sliding variables evaluated on a run of a controller without them.

    SPC+FFC has no sliding surfaces; for Figures 13 and 14 the paper's
    ``s_s = A_s e + de`` (19) and ``s_f = A_f eta + deta`` (23) are evaluated
    on its true states, with ``eta = Z - h_s(q, dq, u_s)`` (13), (11) from
    the nominal model and SPC+FFC's own slow torque, and ``deta`` by central
    differences on the output grid.

    Parameters
    ----------
    run : RunResult
        Run with signals ``qd, dqd, q, dq, theta, u_s``.
    robot : FlexibleJointRobot
        Nominal robot (``K``, ``h_s``).
    A_s, A_f : float
        Surface gains (Section 7: 7 and 400).

    Returns
    -------
    dict
        ``"s_s"`` and ``"s_f"``, shape (n, N).
    """
    e = run["qd"] - run["q"]
    de = run["dqd"] - run["dq"]
    q, dq, u_s = run["q"], run["dq"], run["u_s"]
    z = robot.K[:, None] * (q - run["theta"])
    # the raw kernel per sample (robot.slow_manifold checks its arguments at
    # every call); the arrays are checked once here
    q, dq, u_s = (as_float_array(a, name, shape=(robot.n, run.time.size))
                  for a, name in ((q, "q"), (dq, "dq"), (u_s, "u_s")))
    slow_manifold = robot.kernels().slow_manifold
    p, _, j, scale = robot.kernel_args
    hs = np.column_stack([slow_manifold(q[:, k], dq[:, k], u_s[:, k], p, j, scale)
                          for k in range(run.time.size)])
    eta = z - hs
    deta = np.gradient(eta, run.time, axis=1)
    return {"s_s": A_s * e + de, "s_f": A_f * eta + deta}


def lumped_model_error(run: RunResult, robot: FlexibleJointRobot, factor: float) -> np.ndarray:
    """The torque the slow RBF compensation would have to supply for the model error.

    With the plant's ``M, C, G`` scaled by ``factor`` and ``J`` exact, the
    slow model (28) differs from the nominal (12) by ``(factor - 1) (M ddq
    + C dq + G)`` along the true motion; the compensation ``(M + J)
    delta_hat_s`` of (36) is meant to supply it (plus ``-(d1 + d2)`` while
    the disturbances act).  ``ddq`` by central differences of ``dq``.

    Parameters
    ----------
    run : RunResult
        A run with signals ``q``, ``dq``.
    robot : FlexibleJointRobot
        Nominal robot.
    factor : float
        The plant's factor on ``M, C, G`` (1.2).

    Returns
    -------
    ndarray, shape (n, N)
        In N m.
    """
    q, dq = (as_float_array(run[name], name, shape=(robot.n, run.time.size))
             for name in ("q", "dq"))
    ddq = np.gradient(dq, run.time, axis=1)
    out = np.empty_like(q)
    # the raw kernels per sample (robot.M, C, G check their arguments at
    # every call); M ddq + (C dq + G)
    kernels = robot.kernels()
    p, _, _, scale = robot.kernel_args
    for k in range(run.time.size):
        qk, dqk = q[:, k], dq[:, k]
        out[:, k] = kernels.scaled_mass_matrix(qk, p, scale) @ ddq[:, k] + kernels.bias(
            qk, dqk, p, scale)
    return (factor - 1.0) * out
