"""Wiring by python-control base names: the diagrams equal Figure 2's, signal for signal.

The reference connection matrices are built here from the wiring rules of
Figure 2 (which output feeds which input, joint by joint), independently of
:func:`fjctl.closedloop.checked_connections` and of python-control's
expansion of base names.  Building diagrams compiles nothing.
"""

from __future__ import annotations

import re

import control as ct
import numpy as np
import pytest

import fjctl
from fjctl.baselines import smc_do_controller, spc_ffc_controller
from fjctl.closedloop import checked_connections, closed_loop, signal_labels
from fjctl.ekf import ekf
from fjctl.experiments.loops import full_state_loop, twin_ekf_loop
from fjctl.plant import plant
from fjctl.reference import paper_trajectory_74, paper_trajectory_75, sinusoid
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import smc_controller

ROBOT = fjctl.models.paper_two_link()
ARM3 = fjctl.models.three_link_arm()

CONTROLLERS = {
    "smc": lambda r: smc_controller(r, rbf=False),
    "smc_rbf": smc_controller,
    "smc_do": smc_do_controller,
    "spc_ffc": spc_ffc_controller,
}
EKFS = [(state, jac) for state in ("new", "conventional") for jac in ("exact", "paper")]


def _split(label):
    m = re.fullmatch(r"(\w+)\[(\d+)\]", label)
    assert m, f"unexpected label {label!r}"
    return m.group(1), int(m.group(2))


def _reference_maps(blocks, sources_of):
    """connect_map and output_map of a diagram whose outputs are every block output.

    ``sources_of(block, base, i)`` gives the ``(block, output label)`` pairs
    summed into ``block.base[i]``.
    """
    in_off = np.cumsum([0] + [b.ninputs for b in blocks])
    out_off = np.cumsum([0] + [b.noutputs for b in blocks])
    index = {b.name: k for k, b in enumerate(blocks)}
    cmap = np.zeros((in_off[-1], out_off[-1]))
    for k, blk in enumerate(blocks):
        for j, lab in enumerate(blk.input_labels):
            base, i = _split(lab)
            for src, src_label in sources_of(blk, base, i):
                s = index[src.name]
                cmap[in_off[k] + j, out_off[s] + list(src.output_labels).index(src_label)] += 1.0
    # python-control's output map reads the subsystems' outputs, then their
    # inputs (an outlist may name either); every output is listed, in order
    omap = np.hstack([np.eye(out_off[-1]), np.zeros((out_off[-1], in_off[-1]))])
    return cmap, omap


def _figure2_sources(ctrl, plant_blk, ref, est, dist, noise):
    feedback, suffix = (est, "_hat") if est is not None else (plant_blk, "")

    def sources_of(blk, base, i):
        if blk is ctrl:
            src = ref if base in ("qd", "dqd", "ddqd") else feedback
            return [(src, f"{base}{'' if src is ref else suffix}[{i}]")]
        if blk is plant_blk:
            if base == "u":
                return [(ctrl, f"u[{i}]")]
            return [(dist, f"{base}[{i}]")] if dist is not None else []
        if blk is est:
            if base == "u":
                return [(ctrl, f"u[{i}]")]
            state = base[:-2]  # theta_m -> theta
            out = [(plant_blk, f"{state}[{i}]")]
            return out + ([(noise, f"n_{state}[{i}]")] if noise is not None else [])
        raise AssertionError(f"{blk.name} has no inputs in Figure 2")

    return sources_of


def _cases():
    for robot in (ROBOT, ARM3):
        for cname in CONTROLLERS:
            for est in [None, *EKFS]:
                for dist in (False, True):
                    for noise in (False, True) if est else (False,):
                        yield pytest.param(robot, cname, est, dist, noise,
                                           id=f"{robot.n}link-{cname}-{est}-d{dist:d}-n{noise:d}")


@pytest.mark.parametrize(("robot", "cname", "est", "dist", "noise"), list(_cases()))
def test_closed_loop_connects_as_figure_2(robot, cname, est, dist, noise):
    n = robot.n
    ctrl = CONTROLLERS[cname](robot)
    ref = ct.nlsys(None, lambda t, x, u, p: np.zeros(3 * n), inputs=0, name="reference",
                   outputs=[f"{b}[{i}]" for b in ("qd", "dqd", "ddqd") for i in range(n)])
    if n == 2:
        ref = None  # the default: reference (74)
    plant_blk = plant(robot.perturbed(1.2, 1.2, 1.2))
    est_blk = ekf(robot, *est) if est else None
    dist_blk = disturbance_pulse(n) if dist else None
    noise_blk = measurement_noise(n, duration=1.0) if noise else None
    loop = closed_loop(robot, ctrl, plant=plant_blk, reference=ref, estimator=est_blk,
                       disturbance=dist_blk, noise=noise_blk)
    ref_blk = loop.syslist[0]
    assert ref_blk.name == "reference"
    blocks = [b for b in (ref_blk, ctrl, est_blk, plant_blk, dist_blk, noise_blk) if b is not None]
    assert [b.name for b in loop.syslist] == [b.name for b in blocks]
    cmap, omap = _reference_maps(
        blocks, _figure2_sources(ctrl, plant_blk, ref_blk, est_blk, dist_blk, noise_blk))
    np.testing.assert_array_equal(loop.connect_map, cmap)
    np.testing.assert_array_equal(loop.output_map, omap)
    assert loop.input_map.shape == (cmap.shape[0], 0)


def test_experiments_loops_connect_as_section_7():
    ests = [ekf(ROBOT, "new", "exact", name="ekf_new"),
            ekf(ROBOT, "conventional", "paper", name="ekf_conv")]
    noise = measurement_noise(2, duration=1.0)
    ctrl = smc_controller(ROBOT)
    twin = twin_ekf_loop(ctrl, ROBOT.perturbed(1.2, 1.2, 1.2), paper_trajectory_75(), ests, noise)
    ref_blk, plant_blk = twin.syslist[0], twin.syslist[2]
    blocks = [ref_blk, ctrl, plant_blk, *ests, noise]
    assert [b.name for b in twin.syslist] == [b.name for b in blocks]

    def twin_sources(blk, base, i):
        if blk is ctrl:  # full-state feedback: the EKFs only observe
            return [(ref_blk if base in ("qd", "dqd", "ddqd") else plant_blk, f"{base}[{i}]")]
        if blk is plant_blk:
            return [(ctrl, f"u[{i}]")] if base == "u" else []
        if base == "u":
            return [(ctrl, f"u[{i}]")]
        return [(plant_blk, f"{base[:-2]}[{i}]"), (noise, f"n_{base[:-2]}[{i}]")]

    cmap, omap = _reference_maps(blocks, twin_sources)
    np.testing.assert_array_equal(twin.connect_map, cmap)
    np.testing.assert_array_equal(twin.output_map, omap)
    names = {b.name for b in ests}
    assert list(twin.output_labels) == [
        f"{b.name}_{lab}" if b.name in names else lab for b in blocks for lab in b.output_labels
    ]

    est = ekf(ROBOT)
    dist = disturbance_pulse(2)
    full = full_state_loop(ROBOT, ctrl, ROBOT.perturbed(1.2, 1.2, 1.2), paper_trajectory_74(),
                           disturbance=dist, estimator=est, noise=noise)
    ref_blk, plant_blk = full.syslist[0], full.syslist[3]
    blocks = [ref_blk, ctrl, est, plant_blk, dist, noise]
    cmap, omap = _reference_maps(blocks, _figure2_sources(ctrl, plant_blk, ref_blk, est, dist,
                                                          noise))
    np.testing.assert_array_equal(full.connect_map, cmap)
    np.testing.assert_array_equal(full.output_map, omap)


def _block(name, inputs, outputs):
    return ct.nlsys(None, lambda t, x, u, p: np.zeros(len(outputs)), inputs=inputs,
                    outputs=outputs, name=name)


def test_signal_labels_expand_as_control_interconnect_does():
    # Labels out of numeric order, a base that prefixes another ("u" and
    # "u_hat") and a scalar signal: the labels checked_connections counts are
    # those python-control connects, in the same order.
    src = _block("src", [], ["u[1]", "u[0]", "u_hat[0]", "u_hat[1]", "s"])
    dst = _block("dst", ["v[0]", "v[1]", "w"], [])
    assert signal_labels(src, "u", "outputs") == ["u[1]", "u[0]"]
    assert signal_labels(src, "s", "outputs") == ["s"]
    assert signal_labels(src, "u[0]", "outputs") == ["u[0]"]
    assert signal_labels(dst, "v", "inputs") == ["v[0]", "v[1]"]
    assert signal_labels(dst, "x", "inputs") == []
    assert signal_labels(src, "u_hat[1:]", "outputs") == ["u_hat[1]"]
    assert signal_labels(src, "u[:1]", "outputs") == ["u[0]"]
    rows = [["dst.v", "src.u", "-src.u_hat"], ["dst.w", "src.s"]]
    assert checked_connections([src, dst], rows) == rows
    sys = ct.interconnect([src, dst], connections=rows, inplist=[], outlist=[],
                          check_unused=False)
    # v[0] <- u[1] - u_hat[0] (outputs 0, 2), v[1] <- u[0] - u_hat[1]
    # (outputs 1, 3), w <- s (output 4)
    expected = np.zeros((3, 5))
    expected[0, 0] = expected[1, 1] = expected[2, 4] = 1.0
    expected[0, 2] = expected[1, 3] = -1.0
    np.testing.assert_array_equal(sys.connect_map, expected)
    # a slice: v[0] <- u_hat[1]; python-control counts the same one signal
    rows = checked_connections([src, dst], [["dst.v[0:1]", "src.u_hat[1:2]"]])
    sys = ct.interconnect([src, dst], connections=rows, inplist=[], outlist=[],
                          check_unused=False)
    expected = np.zeros((3, 5))
    expected[0, 3] = 1.0
    np.testing.assert_array_equal(sys.connect_map, expected)


def test_missing_signals_and_size_mismatches_name_block_and_signal():
    src = _block("src", [], ["u[0]", "u[1]", "y[0]"])
    dst = _block("dst", ["v[0]", "v[1]"], [])
    with pytest.raises(ValueError, match=r"block 'src' has no output 'z'\[i\] for input dst\.v; "
                                         r"its outputs are \['u\[0\]', 'u\[1\]', 'y\[0\]'\]"):
        checked_connections([src, dst], [["dst.v", "src.z"]])
    with pytest.raises(ValueError, match=r"block 'dst' has no input 'q'\[i\]; its inputs are"):
        checked_connections([src, dst], [["dst.q", "src.u"]])
    with pytest.raises(ValueError, match=r"src\.y has 1 signals but dst\.v has 2"):
        checked_connections([src, dst], [["dst.v", "src.u", "src.y"]])
    with pytest.raises(ValueError, match=r"'nope\.v' must be 'block\.signal' with a block among"):
        checked_connections([src, dst], [["nope.v", "src.u"]])
    with pytest.raises(TypeError, match=r"'block\.signal' strings, got \(1, 0\)"):
        checked_connections([src, dst], [["dst.v", (1, 0)]])
    # closed_loop reports them too: a user plant without disturbance inputs
    bare = ct.nlsys(lambda t, x, u, p: np.zeros(8), lambda t, x, u, p: x, states=8,
                    inputs=["u[0]", "u[1]"], name="bare",
                    outputs=[f"{b}[{i}]" for b in ("q", "dq", "theta", "dtheta") for i in range(2)])
    with pytest.raises(ValueError, match=r"block 'bare' has no input 'd_link'\[i\]"):
        closed_loop(ROBOT, smc_controller(ROBOT), plant=bare, disturbance=disturbance_pulse(2))
    # the twin-EKF loop's estimators must have the measurement inputs
    with pytest.raises(ValueError, match=r"block 'p2' has no input 'theta_m'\[i\]"):
        twin_ekf_loop(smc_controller(ROBOT), ROBOT, sinusoid([0.1, 0.1], omega=1.0),
                      [plant(ROBOT, name="p2")], measurement_noise(2, duration=1.0))
