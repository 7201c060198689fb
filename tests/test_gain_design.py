"""The gain design helper (fjctl.gain_design): conditions (51), (57)-(59) with a margin."""

from __future__ import annotations

import numpy as np
import pytest

import fjctl
from fjctl.digital.stability import sampling_limit
from fjctl.gain_design import FAST_RATIO, MAX_CONDITION_MARGIN, design_gains
from fjctl.gains import (
    PAPER_GAINS,
    condition_51,
    condition_57,
    condition_58,
    condition_59,
    inverse_mass_bound,
)
from fjctl.reference import sinusoid
from fjctl.smc import smc_controller


def test_the_ratio_balances_58_and_59():
    # (58) b > a/2 and (59) b < 3a/4 for scalar gains; at b = x a their
    # relative margins 1 - 1/(4 x^2) and 1 - 4x/3 are equal.
    x = FAST_RATIO
    assert np.isclose(1 - 1 / (4 * x**2), 1 - 4 * x / 3, rtol=1e-12)
    assert np.isclose(MAX_CONDITION_MARGIN, 1 - 4 * x / 3, rtol=1e-12)
    a = 400.0
    assert condition_58(a, x * a) > 0 and condition_59(a, x * a) > 0
    assert condition_58(a, 0.49 * a) < 0 and condition_59(a, 0.76 * a) < 0


@pytest.mark.parametrize("margin", [0.05, 0.2])
def test_designed_gains_hold_their_margins(margin):
    robot = fjctl.models.paper_two_link()
    design = design_gains(robot, 1e-4, margin=margin)
    sigma = inverse_mass_bound(robot)
    g = design.gains
    # each condition from fjctl.gains, independently of the helper's arithmetic
    positive = {"51": 2 * g.B_f * g.A_f, "57": g.B_s * g.B_f * g.A_f**2, "58": g.B_f**2,
                "59": 0.75 * g.B_f * g.A_f**3}
    margins = {"51": condition_51(g.A_f, g.B_f), "57": condition_57(g.B_s, g.B_f, g.A_f, sigma),
               "58": condition_58(g.A_f, g.B_f), "59": condition_59(g.A_f, g.B_f)}
    for key in margins:
        assert margins[key] / float(positive[key]) >= margin * (1 - 1e-12), key
        assert np.isclose(design.relative_margins[key], margins[key] / float(positive[key]))
    assert design.report.all_hold
    assert design.sampling_limit >= 1e-4 * (1 + margin)


def test_three_link_arm_at_0_1_ms():
    # The paper's gains leave the three-link arm's sampled loop unstable at
    # 0.1 ms (limit about 0.077 ms); the helper lowers K_d until it is stable
    # with the margin, and the loop then tracks.
    robot = fjctl.models.three_link_arm()
    assert sampling_limit(smc_controller(robot)).Ts_max < 1e-4
    design = design_gains(robot, 1e-4, margin=0.2)
    assert "K_d" in design.changed and design.changed["K_d"][1] < PAPER_GAINS.K_d
    limit = sampling_limit(smc_controller(robot, gains=design.gains)).Ts_max
    assert limit >= 1.2e-4
    reference = sinusoid([0.3, 0.4, 0.5], frequency_hz=0.5, phase=0.0)
    loop = fjctl.closed_loop(robot, smc_controller(robot, gains=design.gains, dt=1e-4),
                             plant=robot, reference=reference, dt=1e-4)
    resp = fjctl.simulate(loop, 2.0)
    labels = list(loop.output_labels)
    e = np.asarray(resp.outputs)[[labels.index(f"e[{i}]") for i in range(3)]]
    assert np.sqrt(np.mean(e[:, resp.time > 0.5] ** 2)) < 1e-2


def test_bad_requests():
    robot = fjctl.models.paper_two_link()
    with pytest.raises(ValueError, match="margin must be in"):
        design_gains(robot, 1e-4, margin=0.3)
    with pytest.raises(ValueError, match="ts"):
        design_gains(robot, 0.0)
    with pytest.raises(TypeError, match="FlexibleJointRobot"):
        design_gains("robot", 1e-4)
