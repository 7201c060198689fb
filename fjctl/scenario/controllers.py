"""The controllers of the tracking scenario: the paper's SMC family and its baselines.

:class:`ControllerSpec` names one of them (SMC, SMC+RBF, SMC+DO, SPC+FFC)
with its switching gain and its gains, and builds its block for a nominal
robot in either reading (continuous, or discrete at ``Ts``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..baselines import smc_do_controller, spc_ffc_controller, spc_ffc_default_gains
from ..blocks import KernelSystem
from ..gains import PAPER_GAINS, PaperGains, gain_names
from ..robot import FlexibleJointRobot
from ..smc import smc_controller

__all__ = ["ControllerSpec"]


def _jsonable(value: Any) -> Any:
    arr = np.asarray(value)
    if arr.dtype.kind in "fiu":
        return arr.tolist() if arr.ndim else float(arr)
    return value


@dataclass(frozen=True)
class ControllerSpec:
    """One controller of Section 7.

    Parameters
    ----------
    kind : {"smc", "smc_do", "spc_ffc"}
        The paper's SMC / SMC+RBF (:func:`fjctl.smc.smc_controller`), SMC+DO
        (:func:`fjctl.baselines.smc_do_controller`) or SPC+FFC
        (:func:`fjctl.baselines.spc_ffc_controller`).
    rbf : bool
        RBF compensation (SMC only).
    eps_s : float
        Switching gain ``eps_s`` (SMC and SMC+DO); it replaces that of
        ``gains``.
    gains : PaperGains
        Gains of the SMC-type controllers; default the paper's Section 7
        gains (for another arm, :func:`fjctl.gain_design.design_gains`).
    observer_gain : float
        SMC+DO's observer bandwidth (rad/s); default that of
        :func:`fjctl.baselines.smc_do_controller`.
    """

    kind: str
    rbf: bool = False
    eps_s: float = 10.0
    gains: PaperGains = field(default=PAPER_GAINS, compare=False)
    observer_gain: float = 50.0

    @property
    def key(self) -> str:
        """Run key, e.g. ``"smc_eps40"``, ``"smc_rbf"``."""
        if self.kind == "smc":
            return "smc_rbf" if self.rbf else f"smc_eps{self.eps_s:g}"
        return self.kind

    @property
    def label(self) -> str:
        """Legend label in the paper's names."""
        if self.kind == "smc":
            return "SMC+RBF" if self.rbf else f"SMC, eps_s = {self.eps_s:g}"
        return {"smc_do": "SMC+DO", "spc_ffc": "SPC+FFC"}[self.kind]

    def build(
        self, robot: FlexibleJointRobot, *, dt: float = 0.0, saturation_factor: float = 1.0
    ) -> KernelSystem:
        """The controller block for the nominal ``robot``.

        Parameters
        ----------
        robot : FlexibleJointRobot
            The nominal robot.
        dt : float
            0: the continuous block (as in the paper's continuous reading);
            ``Ts > 0``: the discrete block at ``Ts``.
        saturation_factor : float
            Factor of ``sat`` in (21) and (25) of the SMC-type controllers
            of a discrete block (``1 / width``); the continuous block keeps
            the paper's gains.
        """
        gains = self.gains
        if dt:
            if self.kind == "smc":
                return smc_controller(robot, gains, rbf=self.rbf, deta="filtered",
                                      eps_s=self.eps_s, saturation_factor=saturation_factor,
                                      dt=dt)
            if self.kind == "smc_do":
                return smc_do_controller(robot, gains, eps_s=self.eps_s, deta="filtered",
                                         observer_gain=self.observer_gain,
                                         saturation_factor=saturation_factor, dt=dt)
            if self.kind == "spc_ffc":  # no sat: nothing to widen
                return spc_ffc_controller(robot, dt=dt)
            raise ValueError(f"unknown controller kind {self.kind!r}")
        if self.kind == "smc":
            # deta="filtered": the "dZ" mode makes u_f carry K_d dh_s/dt and
            # the loop oscillates with the paper's K_d (see fjctl.smc).
            return smc_controller(robot, gains, rbf=self.rbf, deta="filtered", eps_s=self.eps_s)
        if self.kind == "smc_do":
            # The SMC it extends, with the same filtered deta.
            return smc_do_controller(robot, gains, eps_s=self.eps_s, deta="filtered",
                                     observer_gain=self.observer_gain)
        if self.kind == "spc_ffc":
            return spc_ffc_controller(robot)
        raise ValueError(f"unknown controller kind {self.kind!r}")

    def record(
        self, robot: FlexibleJointRobot, saturation_factor: float | None = None
    ) -> dict[str, Any]:
        """JSON description (gains included; ``saturation_factor`` that of a sampled block)."""
        if self.kind == "spc_ffc":
            gains = {k: _jsonable(v) for k, v in spc_ffc_default_gains(robot).items()}
            return {"kind": self.kind, "label": self.label, "gains": gains,
                    "source": "fjctl.baselines.spc_ffc_controller (defaults)"}
        paper = self.gains.replace(eps_s=self.eps_s)
        gains = {k: _jsonable(getattr(paper, k)) for k in gain_names() if k != "saturation"}
        gains["saturation"] = paper.saturation
        if saturation_factor is not None:
            gains["saturation_factor"] = float(saturation_factor)
        out: dict[str, Any] = {"kind": self.kind, "label": self.label, "gains": gains}
        if self.kind == "smc":
            out.update(rbf=self.rbf, deta="filtered", filter_time_constant_s=1.0e-3,
                       source="fjctl.smc.smc_controller")
        else:
            out.update(observer_gain_rad_s=self.observer_gain, rbf=False, deta="filtered",
                       filter_time_constant_s=1.0e-3,
                       source="fjctl.baselines.smc_do_controller (generalised-momentum "
                       "disturbance observer on the paper's SMC)")
        return out
