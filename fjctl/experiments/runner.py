"""Simulation runs of Section 7: build, compile, simulate, keep the signals.

A :class:`RunResult` is what every scenario of :mod:`fjctl.experiments.scenarios`
works with: the sampled output signals of one closed-loop simulation (plain
arrays, keyed by signal name), the solver settings, the number of right-hand
side calls and the wall times of compilation and integration.  Results are
computed once and shared between scenarios through an explicit
:class:`RunCache` (Section 7.2 (b) reuses the SMC+RBF run of Section 7.1, and
Section 7.3 the SMC+RBF+EKF run of Section 7.2 (b)).
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import control as ct
import numpy as np

from ..closedloop import SolverSettings, simulate
from .progress import Progress, write_line

__all__ = ["Progress", "RunCache", "RunResult", "run_loop"]

def _base(label: str) -> str:
    return label.split("[", 1)[0]


@dataclass
class RunResult:
    """Sampled signals and bookkeeping of one closed-loop simulation.

    Attributes
    ----------
    key : str
        Identifier, e.g. ``"smc_eps10"``.
    label : str
        Legend label, e.g. ``"SMC (eps_s = 10)"``.
    time : ndarray, shape (N,)
        Output times (s).
    signals : dict of str to ndarray, shape (n, N)
        Every output of the diagram, keyed by its base name (``"q"``, ``"u"``,
        ``"s_s"``, ``"ekf_new_q_hat"`` ...).
    horizon : float
        Simulated time (s).
    solver : dict
        Integrator settings as recorded by :func:`fjctl.closedloop.simulate`.
    rhs_calls : int
        Right-hand-side evaluations of the integration (a discrete loop: the
        samples stepped, one evaluation each).
    compile_time : float
        Wall time (s) of fusing the diagram and compiling (or fetching) its
        kernels; zero-ish when a diagram of the same structure was compiled
        before in this process.
    wall_time : float
        Wall time (s) of the integration and output reconstruction.
    settings : dict
        Everything that defines the run (controller, plant, estimator,
        trajectory, disturbance, noise, initial states), JSON-serialisable.
    final_states : dict of str to ndarray
        Each block's state at the end of the run, by block name (an EKF's
        ``[xhat, P]`` for instance).
    fused : bool
        Whether the fused, compiled loop was simulated (else the
        interconnected diagram, interpreted).
    """

    key: str
    label: str
    time: np.ndarray
    signals: dict[str, np.ndarray]
    horizon: float
    solver: dict[str, Any]
    rhs_calls: int
    compile_time: float
    wall_time: float
    settings: dict[str, Any] = field(default_factory=dict)
    final_states: dict[str, np.ndarray] = field(default_factory=dict)
    fused: bool = True

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def error(self) -> np.ndarray:
        """Tracking error ``e = q_d - q`` (18) of the true links, shape (N, n)."""
        return (self.signals["qd"] - self.signals["q"]).T

    def record(self) -> dict[str, Any]:
        """The bookkeeping of this run, for ``results.json`` (no signals)."""
        return {
            "label": self.label,
            "simulated_time_s": self.horizon,
            "output_samples": int(self.time.size),
            "solver": self.solver,
            "rhs_calls": self.rhs_calls,
            "fused": self.fused,
            "compile_wall_time_s": self.compile_time,
            "simulation_wall_time_s": self.wall_time,
            "settings": self.settings,
        }


class RunCache:
    """Runs by key, shared between scenarios of one reproduction.

    An explicit object (not module state): create one per reproduction and
    pass it to every scenario function so that shared runs are simulated
    once.

    Attributes
    ----------
    extras : dict
        Other shared results by name (the EKF timing of Table 1 is stored
        as ``"ekf_timing"``).
    """

    def __init__(self) -> None:
        self._runs: dict[str, RunResult] = {}
        self.extras: dict[str, Any] = {}

    def get(self, key: str) -> RunResult | None:
        """The run stored under ``key``, or None."""
        return self._runs.get(key)

    def put(self, run: RunResult) -> RunResult:
        """Store ``run`` under its key and return it."""
        self._runs[run.key] = run
        return run

    def runs(self) -> dict[str, RunResult]:
        """All stored runs, in the order they were stored."""
        return dict(self._runs)

    def update(self, other: RunCache) -> None:
        """Take over the runs and extras of ``other``."""
        self._runs.update(other._runs)
        self.extras.update(other.extras)


def _runs_in_c(loop: ct.InputOutputSystem) -> bool:
    """Whether :func:`fjctl.simulate` can run ``loop`` in C (a compiler, no obstacle)."""
    from ..closedloop.compiled import c_obstacle

    return c_obstacle(loop) is None


def run_loop(
    key: str,
    label: str,
    loop: ct.InterconnectedSystem,
    x0: np.ndarray,
    horizon: float,
    *,
    solver: SolverSettings,
    rate: float | None,
    settings: Mapping[str, Any],
    progress: Progress = write_line,
    params: Mapping[str, Any] | None = None,
    fused: bool = True,
) -> RunResult:
    """Fuse, compile and simulate one diagram; keep every output signal.

    Parameters
    ----------
    key, label : str
        Run identifier and legend label.
    loop : control.InterconnectedSystem
        Diagram of fjctl kernel blocks.
    x0 : ndarray
        Initial state of the diagram.
    horizon : float
        Final time (s).
    solver : SolverSettings
        Integrator settings.
    rate : float or None
        Output sample rate (Hz); for a discrete loop (``loop.dt = Ts > 0``,
        stepped sample by sample) None records every sample, a rate every
        ``1 / (rate Ts)``-th.  The solver settings then do not apply.
    settings : mapping
        Description of the run (recorded as is).
    progress : callable
        Receives one line at the start and one at the end of the run
        (default: standard error, :func:`~fjctl.experiments.progress.write_line`).
    params : mapping, optional
        Parameter overrides for the simulation.
    fused : bool
        Simulate the loop in C (default; interpreted, with a warning, on a
        machine without a C compiler) or the interconnected diagram with
        interpreted kernels (no compilation; cheaper for runs with few
        right-hand-side calls).

    Returns
    -------
    RunResult
    """
    progress(f"  {label}: simulating {horizon:g} s ...")
    start = time.perf_counter()
    discrete = bool(loop.dt) and loop.dt is not True
    if fused and _runs_in_c(loop):
        # Build (or load) the loop's C translation unit, and for a continuous
        # loop the integrators, so that compiling is reported apart from the run.
        from ..ccore.run import integrator_library
        from ..closedloop.compiled import compiled_loop

        compiled_loop(loop)
        if not discrete:
            integrator_library()
    compile_time = time.perf_counter() - start
    # A loop that loses its links (the printed covariances of Section 7.3
    # settle a link about 7 rad from its reference) is a result to record:
    # joint angles may make four revolutions instead of simulate's default
    # one, while the speed bounds and the budgets still stop a divergence.
    bounds: dict[str, float] = {}
    for sub in loop.syslist:
        declared = getattr(getattr(sub, "block", None), "state_bound", None)
        if declared is None:
            continue
        for lab, bound in zip(sub.state_labels, declared, strict=True):
            if np.isfinite(bound) and lab.split("[", 1)[0] in ("q", "theta"):
                bounds[f"{sub.name}.{lab}"] = 4.0 * float(bound)
    resp = simulate(loop, horizon, x0, params=params, rate=rate,
                    solver=None if discrete else solver,
                    # in C where it can (a machine without a compiler runs interpreted)
                    fused=None if fused else False, bounds=bounds or None)
    labels = list(resp.output_labels)
    outputs = np.asarray(resp.outputs)
    groups: dict[str, list[int]] = {}
    for i, lab in enumerate(labels):
        groups.setdefault(_base(lab), []).append(i)
    signals = {name: outputs[rows].copy() for name, rows in groups.items()}
    x_end = np.asarray(resp.states)[:, -1]
    final_states = {
        sub.name: x_end[offset : offset + sub.nstates].copy()
        for sub, offset in zip(loop.syslist, loop.state_offset, strict=True)
    }
    run = RunResult(
        key=key,
        label=label,
        time=np.asarray(resp.time, dtype=float).copy(),
        signals=signals,
        horizon=float(horizon),
        solver=dict(resp.solver),
        rhs_calls=int(resp.rhs_calls),
        compile_time=compile_time,
        wall_time=float(resp.wall_time),
        settings=dict(settings),
        final_states=final_states,
        fused=fused,
    )
    how = f"+{compile_time:.1f} s compile" if fused else "interpreted, no compilation"
    progress(
        f"  {label}: done, {horizon:g} s simulated in {run.wall_time:.1f} s wall "
        f"({how}), {run.rhs_calls} rhs calls"
    )
    return run
