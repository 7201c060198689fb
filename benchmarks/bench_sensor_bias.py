"""The link-angle estimation error of the sampled SMC+RBF+EKF loop under a stiffness error.

The paper's 1.2x plant (M, C, G) with its joint stiffness off from the
filter's by a factor (``--stiffness``: the plant's ``K`` is that factor
times the nominal one; 1/1.3 means the filter's ``K_hat`` is 30 % above
the true one, 1.3 that it is 23 % below), the sampled reading at ``Ts =
0.1`` ms, the filters' default (physical) covariances, seeded uniform noise
on every sensor (1 mrad on the encoders, 0.1 N m on the torque sensors).
For each measurement model (:data:`fjctl.sensors.SENSORS`), with and
without the disturbance state and the feed-forward, over ``[settle,
horizon]`` per joint: the mean of ``|q_hat - q|`` and its RMS (mrad), the
mean of the structural error a joint-torque reading leaves, ``|tau_J| |1 /
K_hat - 1 / K|`` (mrad), and the tracking RMS of ``q_d - q``.

With ``--pulse`` the plant has the nominal stiffness and the Section 7
disturbance pulse (15 N m on the links, 5 N m on the motors, 5.5-6.5 s):
the tracking RMS and peak of ``q_d - q`` over the pulse and 0.5 s after it,
the feed-forward of the estimated disturbance against the paper's law.

Run:  python benchmarks/bench_sensor_bias.py [--horizon 3] [--stiffness 0.769]
      python benchmarks/bench_sensor_bias.py --pulse
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import fjctl
from fjctl.ekf import TORQUE_SENSOR_NOISE_AMPLITUDE, ekf
from fjctl.sensors import SENSORS
from fjctl.signals import disturbance_pulse, measurement_noise
from fjctl.smc import smc_controller

TS = 1e-4


def run(sensors: str, disturbance: bool, *, stiffness: float = 1 / 1.3, horizon: float = 3.0,
        settle: float = 1.0, seed: int = 0, feedforward: bool = False,
        dt: float = TS, pulse: bool = False) -> dict[str, float]:
    """One run: the link-angle estimation error, the torque reading's share and the tracking."""
    robot = fjctl.models.paper_two_link()
    plant = robot.perturbed(1.2, 1.2, 1.2).with_joints(K=stiffness * robot.K)
    rate = {"rate": 1.0 / dt} if dt else {}
    noise = measurement_noise(robot.n, 1e-3, duration=horizon + 1e-3, seed=seed, dt=dt,
                              link_amplitude=1e-3,
                              torque_amplitude=TORQUE_SENSOR_NOISE_AMPLITUDE, **rate)
    loop = fjctl.closed_loop(
        robot, smc_controller(robot, dt=dt, disturbance_feedforward=feedforward), plant=plant,
        estimator=ekf(robot, "new", dt=dt, sensors=sensors, disturbance=disturbance),
        noise=noise, disturbance=disturbance_pulse(robot.n, dt=dt) if pulse else None,
        dt=dt or None)
    try:
        resp = fjctl.simulate(loop, horizon)
    except fjctl.SimulationError as exc:
        return {"diverged": 1.0, "message": str(exc)}  # type: ignore[dict-item]
    labels = list(resp.output_labels)
    keep = np.asarray(resp.time) >= settle

    def sig(name: str) -> np.ndarray:
        return np.asarray(resp.outputs)[[labels.index(f"{name}[{i}]") for i in range(robot.n)]][
            :, keep]

    err = sig("q_hat") - sig("q")
    tau_j = plant.K[:, None] * (sig("theta") - sig("q"))
    structural = np.abs(tau_j) * np.abs(1.0 / robot.K - 1.0 / plant.K)[:, None]
    out: dict[str, float] = {}
    for i in range(robot.n):
        out[f"mean_abs{i}"] = float(np.mean(np.abs(err[i])))
        out[f"rms{i}"] = float(np.sqrt(np.mean(err[i] ** 2)))
        out[f"structural{i}"] = float(np.mean(structural[i]))
    out["tracking_rms"] = float(np.sqrt(np.mean((sig("qd") - sig("q")) ** 2)))
    out["tracking_peak"] = float(np.max(np.abs(sig("qd") - sig("q"))))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--horizon", type=float, default=3.0)
    parser.add_argument("--stiffness", type=float, default=1 / 1.3)
    parser.add_argument("--continuous", action="store_true", help="the continuous loop")
    parser.add_argument("--pulse", action="store_true",
                        help="nominal stiffness, the Section 7 disturbance pulse")
    args = parser.parse_args()
    dt = 0.0 if args.continuous else TS
    if args.pulse:
        print("nominal K, disturbance pulse 5.5-6.5 s; q_d - q over [5.5, 7] s, mrad")
        for sensors, disturbance, feedforward in (
                ("motor", False, False), ("motor", True, False), ("motor", True, True),
                ("motor+link", True, False), ("motor+link", True, True),
                ("motor+torque", True, False), ("motor+torque", True, True)):
            r = run(sensors, disturbance, stiffness=1.0, horizon=7.0, settle=5.5,
                    feedforward=feedforward, dt=dt, pulse=True)
            tag = (f"{sensors:13s} d={'on ' if disturbance else 'off'} "
                   f"ff={'on ' if feedforward else 'off'}")
            if "diverged" in r:
                print(f"{tag} diverged: {str(r['message'])[:100]}", flush=True)
                continue
            print(f"{tag} tracking rms {1e3 * r['tracking_rms']:7.3f} "
                  f"peak {1e3 * r['tracking_peak']:7.3f}", flush=True)
        return
    print(f"plant K = {args.stiffness:.4g} K_hat, {'continuous' if not dt else f'Ts = {dt:g} s'}"
          f"; over [1, {args.horizon:g}] s, mrad: mean |q_hat - q| (RMS), "
          "mean |tau_J| |1/K_hat - 1/K|")
    for disturbance, feedforward in ((False, False), (True, False), (True, True)):
        for sensors in SENSORS:
            start = time.perf_counter()
            r = run(sensors, disturbance, stiffness=args.stiffness, horizon=args.horizon,
                    feedforward=feedforward, dt=dt)
            tag = (f"{sensors:13s} d={'on ' if disturbance else 'off'} "
                   f"ff={'on ' if feedforward else 'off'}")
            if "diverged" in r:
                print(f"{tag} diverged: {str(r['message']).split(': ', 1)[-1][:100]}",
                      flush=True)
                continue
            print(f"{tag} |e| [{1e3 * r['mean_abs0']:6.3f} ({1e3 * r['rms0']:6.3f}), "
                  f"{1e3 * r['mean_abs1']:6.3f} ({1e3 * r['rms1']:6.3f})]  "
                  f"torque share [{1e3 * r['structural0']:6.3f}, {1e3 * r['structural1']:6.3f}]"
                  f"  tracking rms {1e3 * r['tracking_rms']:7.3f}"
                  f"  ({time.perf_counter() - start:.1f} s)", flush=True)


if __name__ == "__main__":
    main()
