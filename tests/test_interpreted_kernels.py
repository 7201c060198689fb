"""Interpreted kernels are built once per block type: building blocks does not grow the process."""

from __future__ import annotations

import numpy as np
import pytest

import fjctl
from fjctl.baselines import smc_do_controller, spc_ffc_controller
from fjctl.blocks import kernel_block_of
from fjctl.signals import disturbance_pulse

ROBOT = fjctl.models.paper_two_link()

FACTORIES = {
    "smc": lambda: fjctl.smc_controller(ROBOT, rbf=True),
    "smc_sampled": lambda: fjctl.smc_controller(ROBOT, rbf=True, dt=1e-4),
    "smc_do": lambda: smc_do_controller(ROBOT),
    "spc_ffc": lambda: spc_ffc_controller(ROBOT),
    "ekf": lambda: fjctl.ekf(ROBOT, "new", "paper", Q=np.eye(8), R=np.eye(4)),
    "ekf_sampled": lambda: fjctl.ekf(ROBOT, "new", "paper", dt=1e-4, Q=np.eye(8), R=np.eye(4)),
    "plant": lambda: fjctl.plant(ROBOT.perturbed(1.2, 1.2, 1.2)),
    "plant_sampled": lambda: fjctl.plant(ROBOT, dt=1e-4, disturbance=disturbance_pulse(2, dt=1e-4)),
}


@pytest.mark.parametrize("kind", sorted(FACTORIES))
def test_a_second_block_of_the_same_type_reuses_the_interpreted_kernels(kind):
    # A study builds blocks for every run: rebuilding the kernels' closures
    # each time would grow its memory.
    first, second = kernel_block_of(FACTORIES[kind]()), kernel_block_of(FACTORIES[kind]())
    assert second.raw_output is first.raw_output
    assert second.raw_update is first.raw_update


def test_blocks_of_other_structure_get_their_own_kernels():
    plain = kernel_block_of(fjctl.smc_controller(ROBOT, rbf=False))
    rbf = kernel_block_of(fjctl.smc_controller(ROBOT, rbf=True))
    assert plain.raw_output is not rbf.raw_output
    other_arm = fjctl.models.paper_two_link_payload(1.0)
    assert kernel_block_of(fjctl.plant(other_arm)).raw_update is not \
        kernel_block_of(fjctl.plant(ROBOT)).raw_update
