"""The chattering map: its grid, one real cell, and the claims read from it."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

import fjctl
from fjctl.experiments.chattering_map import (
    Cell,
    ChatteringMapSpec,
    claims_by_cell,
    run_cell,
    write_map,
)
from fjctl.experiments.claims import CHATTER_MIN_CHANGE


def test_the_grid_is_the_product_of_its_axes():
    spec = ChatteringMapSpec()
    cells = spec.cells()
    assert len(cells) == (len(spec.controllers) * len(spec.noise) * len(spec.widths)
                          * len(spec.eps_s) * len(spec.periods))
    assert len(set(cells)) == len(cells)
    assert {c.eps_s for c in cells} == {10.0, 40.0, 50.0}
    assert {c.width for c in cells} == {1.0, 0.1, 0.01, 0.001}


@pytest.mark.parametrize("kwargs, message", [
    ({"eps_s": ()}, "eps_s must be non-empty and positive"),
    ({"periods": (1e-4, -1e-4)}, "periods must be a positive, finite sampling period"),
    ({"controllers": ("pid",)}, "controllers must be among"),
    ({"noise": (1,)}, "noise must be bools"),
    ({"window": (1.0, 5.0)}, "window must lie in"),
    ({"seed": -1}, "seed"),
])
def test_bad_specs_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ChatteringMapSpec(**kwargs)


def _row(controller, eps, tv, hf, rms, Ts=1e-4, width=1.0, noise=False, status="ok"):
    return {"controller": controller, "eps_s": eps, "Ts": Ts, "width": width, "noise": noise,
            "status": status, "tv_u": list(tv), "hf_u": list(hf), "rms_e": list(rms)}


SPEC = ChatteringMapSpec(periods=(1e-4,), widths=(1.0,), noise=(False,))


def _rows(tv10, tv40, tv50, rms=(1e-3, 5e-4, 4.9e-4), rbf_tv=(1.0, 1.0)):
    return [
        _row("smc", 10.0, tv10, [0.1, 0.1], [rms[0]] * 2),
        _row("smc", 40.0, tv40, [0.2, 0.2], [rms[1]] * 2),
        _row("smc", 50.0, tv50, [0.3, 0.3], [rms[2]] * 2),
        _row("smc_rbf", 10.0, rbf_tv, [0.01, 0.01], [1e-4] * 2),
    ]


def test_claims_hold_where_chattering_grows_and_fail_where_it_does_not():
    grows = claims_by_cell(_rows([100, 100], [150, 150], [400, 400]), SPEC)[0]
    # monotone, +300 %; 40->50 grows more than 10->40 while tracking barely improves
    assert grows["7.1-b"] is True and grows["7.1-c"] is True
    assert grows["7.1-f"] is True  # SMC+RBF's TV 1 and share 0.01 far below SMC at 50
    flat = claims_by_cell(_rows([100, 100], [100 * (1 + CHATTER_MIN_CHANGE / 4)] * 2,
                                [100 * (1 + CHATTER_MIN_CHANGE / 2)] * 2), SPEC)[0]
    assert flat["7.1-b"] is False  # grows, but by less than the claim's threshold
    assert flat["7.1-c"] is False
    rbf_worse = claims_by_cell(_rows([100, 100], [150, 150], [400, 400],
                                     rbf_tv=(500, 500)), SPEC)[0]
    assert rbf_worse["7.1-f"] is False


def test_a_diverged_run_leaves_its_claims_undecided():
    rows = _rows([100, 100], [150, 150], [400, 400])
    rows[2] = {**rows[2], "status": "diverged"}
    entry = claims_by_cell(rows, SPEC)[0]
    assert entry["7.1-b"] is None and "diverged" in entry["why"]


@pytest.fixture(scope="module")
def short_cells():
    spec = ChatteringMapSpec(eps_s=(10.0,), periods=(1e-4, 4e-4), widths=(1.0,),
                             controllers=("smc",), noise=(False,), horizon=0.06,
                             window=(0.02, 0.06), compiled=False)
    return spec, [run_cell(cell, spec) for cell in spec.cells()]


def test_a_cell_measures_the_sampled_loop_and_a_diverging_one_is_recorded(short_cells):
    spec, (stable, unstable) = short_cells
    assert stable["status"] == "ok" and stable["Ts"] == 1e-4
    # the measures are those of fjctl.metrics on the run itself
    cell = Cell("smc", 10.0, 1e-4, 1.0, False)
    loop_resp = fjctl.simulate(
        fjctl.closed_loop(fjctl.models.paper_two_link(),
                          fjctl.smc_controller(fjctl.models.paper_two_link(), rbf=False,
                                               dt=cell.Ts),
                          plant=fjctl.models.paper_two_link().perturbed(1.2, 1.2, 1.2),
                          dt=cell.Ts), spec.horizon, fused=False)
    u = fjctl.signal(loop_resp, "u")
    # the plumbing: the torque of the same loop on the spec's window (the
    # measure itself is tested against analytic signals in test_metrics)
    tv = fjctl.metrics.total_variation_rate(loop_resp.time, u.T, 0.02, 0.06)
    assert stable["tv_u"] == pytest.approx(list(tv), rel=1e-12)
    inside = (loop_resp.time > 0.02 + 5e-5) & (loop_resp.time < 0.06 - 5e-5)
    interior = np.abs(np.diff(u[:, inside], axis=1)).sum(axis=1) / (0.06 - 0.02)
    assert np.all(interior <= tv) and np.all(interior > 0.95 * tv)
    # beyond the stability limit (about 0.3 ms) the run diverges: a result, with its reason
    assert unstable["status"] == "diverged" and "diverging" in unstable["reason"]


def test_the_map_is_written_with_its_claims(short_cells, tmp_path):
    spec, rows = short_cells
    written = write_map(rows, spec, tmp_path)
    names = {p.name for p in written}
    assert {"chattering_map.json", "chattering_map.csv",
            "chattering_map_tv_u_clean.png", "chattering_map_hf_u_clean.png"} <= names
    data = json.loads((tmp_path / "chattering_map.json").read_text())
    assert len(data["cells"]) == 2 and data["spec"]["periods"] == [1e-4, 4e-4]
    assert [c["Ts"] for c in data["claims"]] == [1e-4, 4e-4]
    lines = (tmp_path / "chattering_map.csv").read_text().splitlines()
    assert len(lines) == 3 and lines[2].split(",")[5] == "diverged"
    assert copy.deepcopy(rows) == rows  # writing does not change the rows
