"""Settings of the Section 7 reproduction: every choice the paper leaves open.

:class:`Section7Config` gathers the scenario settings (horizon, disturbance
window and amplitudes, model uncertainty, noise, seed, solvers, output rate)
and :class:`Table2Criteria` the bands and windows of the five criteria of
Table 2, which the paper takes from its reference [39] without definitions.
Both are frozen dataclasses recorded in ``results.json``;
:meth:`Section7Config.quick` is the shortened variant used by tests and
``fjctl reproduce --quick``.  The sampled setting (``sampled``, ``Ts``,
``sat_width``) defines the second reading of every claim, the loop run in
sampled data (:mod:`fjctl.digital`); its two numbers are the class
defaults :data:`SAMPLED_TS` and :data:`SAMPLED_SAT_WIDTH`, which the full
and the quick reproduction both use.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._validate import as_float, as_period, as_window, as_window_pair
from ..closedloop import SolverSettings

__all__ = [
    "SAMPLED_SAT_WIDTH",
    "SAMPLED_TS",
    "Section7Config",
    "Table2Criteria",
    "TRAJECTORY_74_AMPLITUDE",
]

#: Amplitude of trajectory (74), ``1 / (5 pi)`` rad.
TRAJECTORY_74_AMPLITUDE = 1.0 / (5.0 * np.pi)

#: Sampling period (s) of the sampled reading (``Section7Config.Ts``).
SAMPLED_TS = 1.0e-4
#: Boundary-layer width of ``sat`` in the sampled reading
#: (``Section7Config.sat_width``; 1 is the paper's ``atan``).
SAMPLED_SAT_WIDTH = 1.0


@dataclass(frozen=True)
class Table2Criteria:
    """Bands and windows of the Table 2 criteria (our definitions; [39] gives none).

    Parameters
    ----------
    band : float
        Half-width (rad) of the band of the adjusting and recovery times.
        Default: 2 % of the amplitude of trajectory (74), ``0.02 / (5 pi)``
        = 1.27e-3 rad, the classical 2 % settling criterion applied to the
        size of the motion.
    steady_window : float
        Length (s) of the final window of the steady-state error (mean
        ``|e|``, :func:`fjctl.metrics.steady_state_error`), ending at the
        horizon; default 1 s (the last 2.5 periods of (74)).
    deviation_after : float
        The maximum deviation is the peak ``|e|`` from the disturbance onset
        to ``deviation_after`` seconds after its removal (the removal
        transient counts); default 1 s.

    Notes
    -----
    With a disturbance applied during ``[t_on, t_off)`` and horizon ``T``:

    * adjusting time: :func:`fjctl.metrics.adjusting_time` on ``[0, t_on]``
      (the initial transient from the arm at rest, ended by the disturbance);
    * recovery time: :func:`fjctl.metrics.recovery_time` from ``t_on`` to
      ``t_off`` (recovery while the disturbance acts; ``inf`` if the error
      is still outside the band at ``t_off``); the recovery after the
      removal, from ``t_off`` to ``T``, is recorded too;
    * steady-state error: mean ``|e|`` on ``(T - steady_window, T]``;
    * maximum deviation: peak ``|e|`` on ``[t_on, t_off + deviation_after]``;
    * RMS (rows e1, e2, e): :func:`fjctl.metrics.rms` and
      :func:`fjctl.metrics.rms_norm` on the whole run ``[0, T]``.
    """

    band: float = 0.02 * TRAJECTORY_74_AMPLITUDE
    steady_window: float = 1.0
    deviation_after: float = 1.0

    def windows(self, t_on: float, t_off: float, horizon: float) -> dict[str, Any]:
        """The windows (s) of every criterion for a run.

        Parameters
        ----------
        t_on, t_off : float
            Disturbance window (s), ``t_on < t_off``.
        horizon : float
            Simulated time (s).

        Returns
        -------
        dict
            ``band`` (rad) and one ``[start, stop]`` per criterion.

        Raises
        ------
        ValueError
            For a reversed or empty disturbance window.
        """
        t_on, t_off = as_window(t_on, t_off, what="Table2Criteria.windows: disturbance window")
        return {
            "band_rad": self.band,
            "adjusting_time": [0.0, t_on],
            "recovery_time": [t_on, t_off],
            "recovery_time_after_removal": [t_off, horizon],
            "steady_state_error": [horizon - self.steady_window, horizon],
            "maximum_deviation": [t_on, min(t_off + self.deviation_after, horizon)],
            "rms": [0.0, horizon],
        }


@dataclass(frozen=True)
class Section7Config:
    """Scenario settings of Section 7 (the defaults reproduce the paper's setup).

    Parameters
    ----------
    horizon : float
        Simulated time (s) of the tracking scenarios (Figures 4-7, 10-15);
        the paper's figures span 10 s.
    disturbance_window : (float, float)
        ``[t_on, t_off)`` of the disturbance torques (s): 5.5-6.5 s.
        ``t_on < t_off`` (a reversed or empty window is refused) and
        ``t_on`` before the horizon.
    d_link, d_motor : float
        ``d1`` (slow subsystem, applied on the link side of (1)) and ``d2``
        (fast subsystem, motor side of (2)) in N m: 15 and 5.
    uncertainty : float
        Factor on ``M``, ``C`` and ``G`` of the plant (1.2: the 20 % of
        Section 7); controllers and EKFs keep the nominal model.
    eps_s_values : tuple of float
        Switching gains of the plain SMC in Section 7.1: 10, 40, 50.
    noise_amplitude : float
        Uniform noise amplitude (rad) on the measured motor positions
        (Section 7.2: 0.001 rad), seeded by ``seed``.
    seed : int
        Seed of the measurement noise.
    ekf_horizon : float
        Length (s) of the EKF comparison of Section 7.2 (a), the "trip of
        time T = 0.6 s" of Table 1; the RMS values use the whole trip.
    rate : float
        Output sample rate (Hz), positive; chattering measures are computed
        on this grid.
    settle_time : float
        End (s) of the initial transient from the arm at rest: the measures
        "before the disturbance" (the tracking RMS, the statistics of the
        RBF compensation of Figure 7, and the default chattering window)
        use ``[settle_time, t_on]`` (:attr:`before_disturbance`); default
        1 s, 2.5 periods of (74).  Non-negative and before ``t_on``.
    chattering_window : (float, float) or None
        Window (s) of the chattering measures: after the initial transient,
        before the disturbance; None means ``[settle_time, t_on]``.
    hf_cutoff_hz : float
        Cutoff of the high-frequency power share (Hz): 10 times the
        2.5 Hz of trajectory (74).
    solver : SolverSettings
        Integrator of the loops without estimators (few states, stiff:
        BDF with the compiled Jacobian).
    solver_ekf : SolverSettings
        Integrator of the loops with EKFs, which carry the sampled
        measurement noise: RK45 (BDF drops to first order at each of its
        1000 kinks per second and took 3-5 times longer here; see
        :class:`fjctl.closedloop.SolverSettings`).
    ekf_sample_time : float
        Sampling period ``Ts`` (s) of the "per-sample" reading of the
        paper's ``Q = R = I``: a filter run once per closed-loop cycle with
        those covariances per sample is, in continuous time, the filter with
        ``Q / Ts`` and ``R Ts`` (the paper does not state its period; 1 ms).
        Positive and finite.
    variants : bool
        Also simulate the per-sample reading (EKF comparison and
        SMC+RBF+EKF), besides the covariances as printed.
    interpreted : tuple of str
        Controllers (``ControllerSpec.kind``) whose full-state runs are
        simulated as the plain interconnected diagram instead of the fused,
        compiled loop.  Same equations and solver; only the speed differs.
        None by default: the compiled loops are cached on disk, so their
        compilation is paid once per machine, and the interpreted baselines
        are many times slower.
        The shortened variant (:meth:`quick`) keeps the default too, so
        that it exercises the path of the full reproduction.
    timing_repeats : int
        Repeats of the EKF evaluation timing (medians reported).
    criteria : Table2Criteria
        Bands and windows of Table 2.
    quick_mode : bool
        Whether this is the shortened variant (:meth:`quick`).
    sampled : bool
        Also evaluate every claim in the sampled reading: each run of
        Sections 7.1-7.3 built again with every block discrete at ``Ts``
        (:func:`fjctl.closed_loop` with ``dt=Ts``).  On by default, in the
        full and in the quick reproduction.
    Ts : float
        Sampling period (s) of the sampled reading, positive and finite;
        default :data:`SAMPLED_TS`.
    sat_width : float
        Boundary-layer width of ``sat`` in (21) and (25) of every SMC-type
        controller of the sampled reading (SMC, SMC+RBF, SMC+DO): the
        saturation factor is ``1 / sat_width``; 1 is the paper's ``atan``
        (default :data:`SAMPLED_SAT_WIDTH`).  The continuous reading keeps
        the paper's factor 1 whatever this says (it is today's loop).

    Raises
    ------
    TypeError, ValueError
        For a ``Ts``, ``ekf_sample_time``, ``rate``, ``horizon`` or
        ``sat_width`` that is not a positive finite number, a reversed or
        empty ``disturbance_window`` or ``chattering_window``, a
        ``settle_time`` that is negative or not before the disturbance
        onset, or a ``sampled`` that is not a bool.
    """

    horizon: float = 10.0
    disturbance_window: tuple[float, float] = (5.5, 6.5)
    d_link: float = 15.0
    d_motor: float = 5.0
    uncertainty: float = 1.2
    eps_s_values: tuple[float, ...] = (10.0, 40.0, 50.0)
    noise_amplitude: float = 1.0e-3
    seed: int = 20220
    ekf_horizon: float = 0.6
    rate: float = 1000.0
    settle_time: float = 1.0
    chattering_window: tuple[float, float] | None = None
    hf_cutoff_hz: float = 25.0
    solver: SolverSettings = field(default_factory=lambda: SolverSettings("BDF"))
    solver_ekf: SolverSettings = field(default_factory=lambda: SolverSettings("RK45"))
    ekf_sample_time: float = 1.0e-3
    variants: bool = True
    interpreted: tuple[str, ...] = ()
    timing_repeats: int = 31
    criteria: Table2Criteria = field(default_factory=Table2Criteria)
    quick_mode: bool = False
    sampled: bool = True
    Ts: float = SAMPLED_TS
    sat_width: float = SAMPLED_SAT_WIDTH

    def __post_init__(self) -> None:
        # Checked here: a bad period or window would otherwise surface only
        # when the first loop is built, minutes into a reproduction.
        as_period(self.Ts, "Ts")
        as_period(self.ekf_sample_time, "ekf_sample_time")
        as_float(self.rate, "rate", positive=True)
        horizon = as_float(self.horizon, "horizon", positive=True)
        t_on, _ = as_window_pair(self.disturbance_window, "disturbance_window")
        if not t_on < horizon:
            raise ValueError(f"disturbance_window must start before the horizon = {horizon:g} s, "
                             f"got t_on = {t_on:g} s")
        if self.chattering_window is not None:
            as_window_pair(self.chattering_window, "chattering_window", ends=("start", "stop"))
        as_float(self.sat_width, "sat_width", positive=True)
        settle = as_float(self.settle_time, "settle_time", nonnegative=True)
        if not settle < self.t_on:
            raise ValueError(f"settle_time must be before the disturbance onset t_on = "
                             f"{self.t_on:g} s, got {settle:g} s")
        if not isinstance(self.sampled, bool):
            raise TypeError(f"sampled must be a bool, got {self.sampled!r}")

    @property
    def saturation_factor(self) -> float:
        """Saturation factor of the sampled reading's SMC-type controllers, ``1 / sat_width``."""
        return 1.0 / float(self.sat_width)

    @property
    def noise_rate(self) -> float:
        """Rate (Hz) of the measurement noise in the sampled reading: ``1 / Ts``.

        A sampled sensor delivers one reading per period, each with its own
        error: one independent draw per sample (the continuous reading's
        1 kHz sequence, linearly interpolated, would repeat correlated
        values between its draws when ``Ts`` is shorter than 1 ms).  At
        ``Ts = 1 ms`` the draws are those of the continuous reading (same
        seed and rate).
        """
        return 1.0 / float(self.Ts)

    def sampled_record(self) -> dict[str, Any]:
        """The setting of the sampled reading, for ``results.json``."""
        return {
            "enabled": self.sampled,
            "Ts_s": float(self.Ts),
            "sat_width": float(self.sat_width),
            "saturation_factor": self.saturation_factor,
            "saturation_factor_applies_to": ["smc", "smc_rbf", "smc_do"],
            "blocks": "every block discrete at Ts: ZOH-sampled plant with the disturbance "
            "evaluated inside each period, control laws evaluated once per period, reference "
            "sampled at t_k, discrete EKFs (fjctl.closed_loop(..., dt=Ts))",
            "ekf_covariances": "Q = R = P(0) = I per sample (the filter runs once per period)",
            "noise_rate_hz": self.noise_rate,
            "measures": "computed from the samples t_k = k Ts (every sample recorded); u is "
            "held over each period, so its total variation over the samples is exact",
        }

    @classmethod
    def quick(cls) -> Section7Config:
        """The shortened variant: 3 s runs with the disturbance at 1.5-2.0 s.

        Same controllers, plant, gains and noise; the disturbance is moved
        to 1.5-2.0 s so that it and the recovery from its removal fall
        inside the shorter run, the steady-state window shortens to the
        last 0.5 s, the chattering window is ``[1, 1.5]`` s, the per-sample
        variants are skipped and the timing has fewer repeats.  Every run
        takes the path of the full reproduction: the same diagrams, fused
        and compiled, with the same solvers.

        Returns
        -------
        Section7Config
        """
        return cls(
            horizon=3.0,
            disturbance_window=(1.5, 2.0),
            variants=False,
            timing_repeats=9,
            criteria=Table2Criteria(steady_window=0.5, deviation_after=0.5),
            quick_mode=True,
        )

    @property
    def t_on(self) -> float:
        """Disturbance onset (s)."""
        return float(self.disturbance_window[0])

    @property
    def t_off(self) -> float:
        """Disturbance removal (s)."""
        return float(self.disturbance_window[1])

    @property
    def before_disturbance(self) -> tuple[float, float]:
        """``[settle_time, t_on]`` (s): after the initial transient, before the disturbance."""
        return (float(self.settle_time), self.t_on)

    @property
    def chattering(self) -> tuple[float, float]:
        """The chattering window (s)."""
        if self.chattering_window is not None:
            return (float(self.chattering_window[0]), float(self.chattering_window[1]))
        return self.before_disturbance

    def record(self) -> dict[str, Any]:
        """JSON-serialisable description of these settings."""
        out = dataclasses.asdict(self)
        out["sampled_reading"] = self.sampled_record()
        out["chattering_window"] = list(self.chattering)
        out["solver"] = dataclasses.asdict(self.solver)
        out["solver_ekf"] = dataclasses.asdict(self.solver_ekf)
        out["criteria"] = self.criteria.windows(self.t_on, self.t_off, self.horizon)
        for key, value in out.items():
            if isinstance(value, tuple):
                out[key] = list(value)
        for solver in ("solver", "solver_ekf"):
            if not np.isfinite(out[solver]["max_step"]):
                out[solver]["max_step"] = None
        return out
