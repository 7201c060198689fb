"""Robustness of the sampled SMC+RBF+EKF loop to joint errors, with either covariances.

Seeded draws of a plant around the paper's 1.2x arm: each joint's stiffness
``K`` and motor inertia ``J`` scaled independently by U(0.7, 1.3), the link
inertia (``M`` and with it ``C``) by U(0.8, 1.2) on top of the 1.2 (``G``
stays at 1.2).  On every draw, at ``Ts`` = 0.1 ms with the Section 7
disturbance (15 N m on the links, 5 N m on the motors, from 5.5 to 6.5 s)
and the Section 7.2 motor-encoder noise (1 mrad, seeded per draw), three
loops are simulated over the horizon:

* ``full_state``: SMC+RBF fed by the plant's states (the reference);
* ``ekf_default``: SMC+RBF fed by the new-state EKF (47) with fjctl's default
  covariances (:func:`fjctl.ekf.covariances`);
* ``ekf_paper``: the same with the paper's ``Q = R = P0 = I`` per sample.

``--sensors`` gives the EKFs another measurement model
(:data:`fjctl.sensors.SENSORS`: link encoders or joint-torque sensors, with
their noise: 1 mrad, 0.1 N m); ``--loops`` picks the loops to run;
``--filter-stiffness F`` builds the EKFs on ``F`` times the nominal joint
stiffness (the controller keeps the nominal robot): with joint-torque
sensors, a filter at the stiff end of the band (``F = 1.3``) sees no spring
stiffer than its own.

A run *diverges* when the loop leaves its bounds (``SimulationError`` with
reason ``"bound"`` or ``"non-finite"``), *fails* on any other exception, and
otherwise *loses tracking* when its tracking error after the settle time
(1 s), worst link, has an RMS above 0.1 rad or a peak above 0.5 rad; the rest
are ``ok``.  The report gives the counts, the percentiles of the RMS and the
peak, and of the ratio of each EKF loop's RMS to the full-state loop's on
the same draw.

Run:  python benchmarks/bench_ekf_robustness.py [--draws 500] [--workers 2]
      [--horizon 10] [--sensors motor] [--loops full_state,ekf_default,ekf_paper]
      [--filter-stiffness 1.0]
      [--out benchmarks/results/ekf_robustness.json]
"""

from __future__ import annotations

import argparse
import json
import os
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

TS = 1e-4
SETTLE = 1.0
RMS_LIMIT, PEAK_LIMIT = 0.1, 0.5
LOOPS = ("full_state", "ekf_default", "ekf_paper")


def draw_plants(draws: int, seed: int) -> list[dict[str, list[float]]]:
    """The seeded scale factors of every draw."""
    rng = np.random.default_rng(seed)
    return [{"K": rng.uniform(0.7, 1.3, 2).tolist(), "J": rng.uniform(0.7, 1.3, 2).tolist(),
             "M": float(rng.uniform(0.8, 1.2))} for _ in range(draws)]


def run_draw(args: tuple[int, dict, float, str, tuple[str, ...], float]) -> list[dict]:
    """Simulate the loops on one draw."""
    import fjctl
    from fjctl.digital.stability import SamplingPeriodWarning
    from fjctl.ekf import TORQUE_SENSOR_NOISE_AMPLITUDE, ekf
    from fjctl.experiments.loops import full_state_loop, loop_x0
    from fjctl.experiments.runs import ControllerSpec
    from fjctl.reference import paper_trajectory_74
    from fjctl.signals import disturbance_pulse, measurement_noise

    index, scales, horizon, sensors, loops, filter_stiffness = args
    robot = fjctl.models.paper_two_link()
    n = robot.n
    plant = robot.perturbed(1.2 * scales["M"], 1.2 * scales["M"], 1.2).with_joints(
        K=np.asarray(scales["K"]) * robot.K, J=np.asarray(scales["J"]) * robot.J)
    trajectory = paper_trajectory_74()
    rows = []
    for loop_name in loops:
        controller = ControllerSpec("smc", rbf=True).build(robot, dt=TS, saturation_factor=1.0)
        disturbance = disturbance_pulse(n, link=15.0, motor=5.0, t_on=5.5, t_off=6.5, dt=TS)
        estimator = noise = None
        if loop_name != "full_state":
            options = {"covariances": "paper"} if loop_name == "ekf_paper" else {}
            filter_robot = robot.with_joints(K=filter_stiffness * robot.K) \
                if filter_stiffness != 1.0 else robot
            estimator = ekf(filter_robot, "new", "paper", dt=TS, name="ekf", sensors=sensors,
                            **options)
            noise = measurement_noise(n, 1e-3, duration=horizon + TS, rate=1.0 / TS,
                                      seed=index, dt=TS, link_amplitude=1e-3,
                                      torque_amplitude=TORQUE_SENSOR_NOISE_AMPLITUDE)
        row: dict = {"draw": index, "loop": loop_name, "sensors": sensors,
                     "filter_stiffness": filter_stiffness,
                     **{f"scale_K[{i}]": scales["K"][i] for i in range(n)},
                     **{f"scale_J[{i}]": scales["J"][i] for i in range(n)},
                     "scale_M": scales["M"]}
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SamplingPeriodWarning)
                warnings.simplefilter("ignore", UserWarning)  # consistency, performance
                loop = full_state_loop(robot, controller, plant, trajectory,
                                       disturbance=disturbance, estimator=estimator,
                                       noise=noise, dt=TS)
                zeros = np.zeros(n)
                x0 = loop_x0(loop, controller, trajectory,
                             {"q": zeros, "dq": zeros, "theta": zeros, "dtheta": zeros})
                resp = fjctl.simulate(loop, horizon, x0)
        except fjctl.SimulationError as err:
            diverged = err.reason in ("bound", "non-finite")
            row.update(status="diverged" if diverged else "failed", reason=err.reason,
                       t_stop=float(err.t), rms=float("nan"), peak=float("nan"))
        except Exception as err:  # noqa: BLE001 - a failure is a result here
            row.update(status="failed", reason=type(err).__name__, t_stop=float("nan"),
                       rms=float("nan"), peak=float("nan"))
        else:
            labels = list(loop.state_labels)
            q = resp.states[[labels.index(f"plant_q[{i}]") for i in range(n)]]
            qd, _, _ = trajectory.evaluate_many(resp.time)
            after = resp.time >= SETTLE
            e = np.abs(qd - q)[:, after]
            rms = float(np.sqrt(np.mean(e**2, axis=1)).max())
            peak = float(e.max())
            lost = not (rms <= RMS_LIMIT and peak <= PEAK_LIMIT)
            row.update(status="lost_tracking" if lost else "ok", reason="", t_stop=horizon,
                       rms=rms, peak=peak)
        row["wall_s"] = time.perf_counter() - start
        rows.append(row)
    return rows


def summarise(rows: list[dict], loops: tuple[str, ...] = LOOPS) -> dict:
    """Counts and percentiles per loop, and the RMS ratios to the full-state loop."""
    out: dict = {}
    full = {r["draw"]: r["rms"] for r in rows if r["loop"] == "full_state"}
    for loop_name in loops:
        mine = [r for r in rows if r["loop"] == loop_name]
        counts = {s: sum(r["status"] == s for r in mine)
                  for s in ("ok", "lost_tracking", "diverged", "failed")}
        finished = [r for r in mine if r["status"] in ("ok", "lost_tracking")]
        entry: dict = {"runs": len(mine), **counts}
        if finished:
            rms = np.array([r["rms"] for r in finished])
            peak = np.array([r["peak"] for r in finished])
            entry["rms_percentiles_mrad"] = {p: 1e3 * float(np.percentile(rms, p))
                                             for p in (0, 5, 50, 95, 100)}
            entry["peak_percentiles_mrad"] = {p: 1e3 * float(np.percentile(peak, p))
                                              for p in (0, 5, 50, 95, 100)}
            if loop_name != "full_state" and full:
                ratio = np.array([r["rms"] / full[r["draw"]] for r in finished
                                  if np.isfinite(full.get(r["draw"], np.nan))])
                if ratio.size:
                    entry["rms_ratio_to_full_state"] = {
                        p: float(np.percentile(ratio, p)) for p in (0, 5, 50, 95, 99, 100)}
                    entry["share_within_1.5x_full_state"] = float(np.mean(ratio <= 1.5))
        entry["median_wall_s"] = float(np.median([r["wall_s"] for r in mine]))
        out[loop_name] = entry
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--draws", type=int, default=500)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--horizon", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=20261225)
    parser.add_argument("--sensors", default="motor",
                        help="the EKFs' measurement model (fjctl.sensors.SENSORS)")
    parser.add_argument("--loops", default=",".join(LOOPS),
                        help=f"comma-separated, among {', '.join(LOOPS)}")
    parser.add_argument("--filter-stiffness", type=float, default=1.0,
                        help="the EKFs' joint stiffness, times the nominal one")
    parser.add_argument("--out", type=Path,
                        default=Path(__file__).parent / "results" / "ekf_robustness.json")
    args = parser.parse_args()
    if args.draws < 1 or args.workers < 1 or not args.horizon > SETTLE:
        parser.error("--draws and --workers must be positive and --horizon beyond 1 s")
    if not (np.isfinite(args.filter_stiffness) and args.filter_stiffness > 0):
        parser.error("--filter-stiffness must be a positive number")
    from fjctl.sensors import SENSORS

    if args.sensors not in SENSORS:
        parser.error(f"--sensors must be one of {', '.join(SENSORS)}")
    loops = tuple(name.strip() for name in args.loops.split(",") if name.strip())
    if not loops or any(name not in LOOPS for name in loops):
        parser.error(f"--loops must name some of {', '.join(LOOPS)}")
    plants = draw_plants(args.draws, args.seed)
    start = time.perf_counter()
    rows: list[dict] = []
    tasks = [(i, s, args.horizon, args.sensors, loops, args.filter_stiffness)
             for i, s in enumerate(plants)]
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        for k, result in enumerate(pool.map(run_draw, tasks, chunksize=4), 1):
            rows.extend(result)
            if k % 25 == 0 or k == len(tasks):
                print(f"{k}/{len(tasks)} draws, {time.perf_counter() - start:.0f} s", flush=True)
    summary = summarise(rows, loops)
    record = {"draws": args.draws, "sensors": args.sensors, "loops": loops,
              "filter_stiffness": args.filter_stiffness,
              "horizon_s": args.horizon, "Ts": TS, "seed": args.seed,
              "settle_s": SETTLE, "rms_limit_rad": RMS_LIMIT, "peak_limit_rad": PEAK_LIMIT,
              "wall_s": time.perf_counter() - start, "workers": args.workers,
              "cpu_count": os.cpu_count(), "summary": summary, "runs": rows}
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(record, indent=1))
    for loop_name, entry in summary.items():
        counts = ", ".join(f"{s} {entry[s]}" for s in ("ok", "lost_tracking", "diverged",
                                                        "failed"))
        line = f"{loop_name:12s} {counts}"
        if "rms_percentiles_mrad" in entry:
            r, p = entry["rms_percentiles_mrad"], entry["peak_percentiles_mrad"]
            line += (f"; RMS median {r[50]:.2f} mrad (95 % {r[95]:.2f}, max {r[100]:.2f}), "
                     f"peak median {p[50]:.2f} mrad (max {p[100]:.2f})")
        if "rms_ratio_to_full_state" in entry:
            q = entry["rms_ratio_to_full_state"]
            line += (f"; RMS / full state median {q[50]:.2f} (99 % {q[99]:.2f}), "
                     f"within 1.5x: {100 * entry['share_within_1.5x_full_state']:.1f} %")
        print(line)
    print(f"{args.draws} draws in {record['wall_s']:.0f} s; rows in {args.out}")


if __name__ == "__main__":
    main()
