"""The link-angle estimation bias of the sampled SMC+RBF+EKF loop under a stiffness error.

The paper's 1.2x plant with its joint stiffness 30 % above the filter's
(``K x 1.3``), the sampled reading at ``Ts = 0.1`` ms, the default
(physical) covariances, noise on every sensor (uniform, 1 mrad on the
encoders, 0.1 N m on the torque sensors), seeded.  For each measurement
model (:data:`fjctl.sensors.SENSORS`), with and without the disturbance
state, the bias (mean) and the RMS of ``q_hat - q`` over
``[settle, horizon]`` per joint, and the tracking RMS ``q_d - q``.

Run:  python benchmarks/bench_sensor_bias.py [--horizon 3] [--stiffness 1.3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fjctl
from fjctl.ekf import TORQUE_SENSOR_NOISE_AMPLITUDE, ekf
from fjctl.sensors import SENSORS
from fjctl.signals import measurement_noise
from fjctl.smc import smc_controller

TS = 1e-4


def run(sensors: str, disturbance: bool, *, stiffness: float = 1.3, horizon: float = 3.0,
        settle: float = 1.0, seed: int = 0, feedforward: bool = False) -> dict[str, float]:
    """One sampled run; the estimation bias and RMS of ``q_hat - q`` and the tracking RMS (rad)."""
    robot = fjctl.models.paper_two_link()
    plant = robot.perturbed(1.2, 1.2, 1.2).with_joints(K=stiffness * robot.K)
    noise = measurement_noise(robot.n, 1e-3, duration=horizon + TS, rate=1.0 / TS, seed=seed,
                              link_amplitude=1e-3,
                              torque_amplitude=TORQUE_SENSOR_NOISE_AMPLITUDE, dt=TS)
    kwargs = {"disturbance_feedforward": True} if feedforward else {}
    loop = fjctl.closed_loop(robot, smc_controller(robot, dt=TS, **kwargs), plant=plant,
                             estimator=ekf(robot, "new", dt=TS, sensors=sensors,
                                           disturbance=disturbance),
                             noise=noise, dt=TS)
    try:
        resp = fjctl.simulate(loop, horizon)
    except fjctl.SimulationError as exc:
        return {"diverged": 1.0, "message": str(exc)}  # type: ignore[dict-item]
    labels = list(resp.output_labels)
    t = np.asarray(resp.time)
    keep = t >= settle

    def sig(name: str) -> np.ndarray:
        return np.asarray(resp.outputs)[[labels.index(f"{name}[{i}]") for i in range(robot.n)]]

    err = (sig("q_hat") - sig("q"))[:, keep]
    track = (sig("qd") - sig("q"))[:, keep]
    out = {f"bias{i}": float(np.mean(err[i])) for i in range(robot.n)}
    out.update({f"rms{i}": float(np.sqrt(np.mean(err[i] ** 2))) for i in range(robot.n)})
    out["tracking_rms"] = float(np.sqrt(np.mean(track ** 2)))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=3.0)
    parser.add_argument("--stiffness", type=float, default=1.3)
    parser.add_argument("--disturbance", action="store_true",
                        help="also with the disturbance state")
    args = parser.parse_args()
    print(f"K x {args.stiffness}, Ts = {TS:g} s, bias and RMS of q_hat - q over "
          f"[1, {args.horizon:g}] s (mrad)")
    for disturbance in ((False, True) if args.disturbance else (False,)):
        for sensors in SENSORS:
            start = time.perf_counter()
            r = run(sensors, disturbance, stiffness=args.stiffness, horizon=args.horizon)
            if "diverged" in r:
                print(f"{sensors:13s} d={'on ' if disturbance else 'off'} diverged: "
                      f"{str(r['message']).split(': ', 1)[-1][:110]}", flush=True)
                continue
            print(f"{sensors:13s} d={'on ' if disturbance else 'off'} "
                  f"bias [{1e3 * r['bias0']:+7.3f}, {1e3 * r['bias1']:+7.3f}]  "
                  f"rms [{1e3 * r['rms0']:6.3f}, {1e3 * r['rms1']:6.3f}]  "
                  f"tracking rms {1e3 * r['tracking_rms']:7.3f}  "
                  f"({time.perf_counter() - start:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
