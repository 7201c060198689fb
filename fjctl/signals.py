"""Exogenous signals as blocks: disturbance torques and measurement noise.

Both are static blocks whose outputs depend on time only, analytic (the
disturbance pulse) or interpolated from a seeded sample sequence (noise),
so they run inside a fused closed loop like any other kernel block.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ._validate import (
    as_float,
    as_float_array,
    as_int,
    as_name,
    as_seed,
    as_timebase,
    as_window,
)
from .blocks import KernelBlock, KernelSystem, indexed
from .contract import Contract, Param, block_factory

__all__ = ["DISTURBANCE_CONTRACT", "NOISE_CONTRACT", "disturbance_pulse", "measurement_noise"]

#: Parameters of :func:`disturbance_pulse`.
DISTURBANCE_CONTRACT = Contract("disturbance_pulse", [
    Param("link", "link-side torque amplitudes d1 (N m), Section 7", check="finite"),
    Param("motor", "motor-side torque amplitudes d2 (N m), Section 7", check="finite"),
    Param("window", "[t_on, t_off] of the pulse (s), t_on < t_off", shape=(2,),
          check="window"),
])

#: Parameters of :func:`measurement_noise`.
NOISE_CONTRACT = Contract("measurement_noise", [
    Param("samples", "noise samples of [theta, dtheta], one row per sample",
          shape=("count", "2n"), check="finite"),
    Param("rate", "sample rate of the sequence (Hz)", shape=(1,)),
])


def _amplitudes(value: Any, n: int, name: str) -> np.ndarray:
    """A finite scalar or length-``n`` vector of torques, as shape ``(n,)``."""
    arr = as_float_array(value, name)
    if arr.ndim == 0:
        return np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name} must be a scalar or have shape ({n},), got shape {arr.shape}")
    return arr


# Positions in theta, from the declarations.
_LINK, _MOTOR, _WINDOW = (DISTURBANCE_CONTRACT.index(k) for k in ("link", "motor", "window"))
_SAMPLES, _RATE = (NOISE_CONTRACT.index(k) for k in ("samples", "rate"))


def _pulse_output(t, x, u, theta):
    link, motor, window = theta[_LINK], theta[_MOTOR], theta[_WINDOW]
    n = link.shape[0]
    out = np.zeros(2 * n)
    if window[0] <= t < window[1]:
        for i in range(n):  # not slice assignments (see reference._reference_output)
            out[i], out[n + i] = link[i], motor[i]
    return out


@block_factory
def disturbance_pulse(
    n: int,
    link: Any = 15.0,
    motor: Any = 5.0,
    t_on: float = 5.5,
    t_off: float = 6.5,
    *,
    name: str = "disturbance",
    dt: Any = 0,
) -> KernelSystem:
    """Rectangular disturbance torques during ``t_on <= t < t_off``.

    The paper's Section 7 applies ``d1 = diag(15, 15)`` N m to the slow
    subsystem and ``d2 = diag(5, 5)`` N m to the fast subsystem during
    5.5-6.5 s; fjctl applies ``d1`` on the link side and ``d2`` on the motor
    side of the plant (see :mod:`fjctl.plant`), the defaults here.

    Parameters
    ----------
    n : int
        Number of joints.
    link, motor : float or array_like, shape (n,)
        Link-side and motor-side torque amplitudes (N m).
    t_on, t_off : float
        Window of the pulse (s), ``t_on < t_off``: a reversed or empty
        window is refused, here and as an override of ``<name>.window``.
    name : str
        System name.
    dt : float, True or None
        Timebase of the system (python-control's convention): ``0``
        (default) for a continuous-time loop, the sampling period ``Ts``
        for a sampled-data loop (:mod:`fjctl.digital`), which evaluates
        the signal at its samples.

    Returns
    -------
    KernelSystem
        Outputs ``d_link[i]``, ``d_motor[i]``; parameters ``<name>.link``,
        ``<name>.motor``, ``<name>.window``.

    Raises
    ------
    TypeError
        For non-numeric amplitudes or times.
    ValueError
        For amplitudes of the wrong shape, non-finite values, or
        ``t_on >= t_off`` (a reversed or empty window).
    """
    n = as_int(n, "n", minimum=1)
    link_a = _amplitudes(link, n, "link")
    motor_a = _amplitudes(motor, n, "motor")
    t_on, t_off = as_window(t_on, t_off, ("t_on", "t_off"), what="disturbance_pulse window")
    as_name(name, "name")
    dt = as_timebase(dt, "dt", unspecified=True)
    key = ("disturbance_pulse",)
    block = KernelBlock(
        name=name,
        states=[],
        inputs=[],
        outputs=indexed("d_link", n) + indexed("d_motor", n),
        output=_pulse_output,
        params=DISTURBANCE_CONTRACT.values({"n": n}, link=link_a, motor=motor_a,
                                           window=[t_on, t_off]),
        feedthrough=False,
        kernel_key=key,
        validators=DISTURBANCE_CONTRACT.validators(name),
        # the pulse jumps at its window's ends: a sampled plant that
        # integrates it inside a period ends its steps there
        info={"contract": DISTURBANCE_CONTRACT, "breakpoints": ("window",)},
    )
    return KernelSystem(block, dt=dt)


def _noise_output(t, x, u, theta):
    samples, rate = theta[_SAMPLES], theta[_RATE][0]
    count = samples.shape[0]
    pos = t * rate
    if pos <= 0.0:
        return samples[0].copy()
    i = int(pos)
    if i >= count - 1:
        return samples[count - 1].copy()
    frac = pos - i
    return (1.0 - frac) * samples[i] + frac * samples[i + 1]


@block_factory
def measurement_noise(
    n: int,
    amplitude: float = 1.0e-3,
    *,
    duration: float,
    rate: float = 1000.0,
    seed: int = 0,
    velocity_amplitude: float = 0.0,
    link_amplitude: float | None = None,
    torque_amplitude: float | None = None,
    name: str = "noise",
    dt: Any = 0,
) -> KernelSystem:
    """Seeded uniform noise for the measurements ``y = [theta, dtheta]`` (and ``q``, ``tau_J``).

    Samples ``~ U(-amplitude, amplitude)`` are drawn at ``rate`` Hz from
    ``numpy.random.default_rng(seed)`` and interpolated linearly in time
    (a continuous signal, so adaptive solvers need not restart at each
    sample).  The paper's Section 7.2 mixes noise of amplitude 0.001 rad
    into the position observations.

    Parameters
    ----------
    n : int
        Number of joints.
    amplitude : float
        Position-noise amplitude (rad), non-negative.
    duration : float
        Time span to cover (s); the last sample is held afterwards.
    rate : float
        Sample rate of the noise sequence (Hz).
    seed : int
        Seed of the generator, a non-negative integer.
    velocity_amplitude : float
        Velocity-noise amplitude (rad/s); 0 by default (the paper adds
        noise to positions only).
    link_amplitude : float, optional
        Amplitude (rad, non-negative) of the noise of link encoders
        (outputs ``n_q[i]``, for ``sensors="motor+link"``); None (default):
        no such outputs.  An encoder like the motor's has ``amplitude``.
    torque_amplitude : float, optional
        Amplitude (N m, non-negative) of the noise of joint-torque sensors
        (outputs ``n_tau_J[i]``, for ``sensors="motor+torque"``); None
        (default): no such outputs.
        :data:`fjctl.ekf.TORQUE_SENSOR_NOISE_AMPLITUDE` is the one the
        filters' default ``R`` assumes.
    name : str
        System name.
    dt : float, True or None
        Timebase of the system (python-control's convention): ``0``
        (default) for a continuous-time loop, the sampling period ``Ts``
        for a sampled-data loop (:mod:`fjctl.digital`), which evaluates
        the signal at its samples.

    Returns
    -------
    KernelSystem
        Outputs ``n_theta[i]``, ``n_dtheta[i]`` (then ``n_q[i]``,
        ``n_tau_J[i]`` when asked for); parameters ``<name>.samples``
        (shape ``(N, 2n)``, one more ``n`` columns per extra sensor) and
        ``<name>.rate``.  The extra columns are drawn after the motor
        encoders' from the same generator, so a seed gives the motor
        encoders the same noise with or without them.

    Raises
    ------
    TypeError
        For non-numeric amplitudes, duration or rate, or a seed that is not
        an integer.
    ValueError
        For negative amplitudes, a non-positive or non-finite duration or
        rate, or more than 1e8 samples.
    """
    n = as_int(n, "n", minimum=1)
    amplitude = as_float(amplitude, "amplitude", nonnegative=True)
    velocity_amplitude = as_float(velocity_amplitude, "velocity_amplitude", nonnegative=True)
    extras = [(base, as_float(a, label, nonnegative=True))
              for base, a, label in (("n_q", link_amplitude, "link_amplitude"),
                                     ("n_tau_J", torque_amplitude, "torque_amplitude"))
              if a is not None]
    duration = as_float(duration, "duration", positive=True)
    rate = as_float(rate, "rate", positive=True)
    seed = as_seed(seed)
    as_name(name, "name")
    dt = as_timebase(dt, "dt", unspecified=True)
    if duration * rate > 1e8:
        # The whole sample sequence is stored: refuse an accidental huge one.
        raise ValueError(
            f"duration * rate must be at most 1e8 samples, got {duration} s at {rate} Hz"
        )
    rng = np.random.default_rng(seed)
    count = int(np.ceil(duration * rate)) + 2
    width = (2 + len(extras)) * n
    samples = np.zeros((count, width))
    samples[:, :n] = rng.uniform(-amplitude, amplitude, size=(count, n))
    if velocity_amplitude > 0:
        samples[:, n : 2 * n] = rng.uniform(-velocity_amplitude, velocity_amplitude,
                                            size=(count, n))
    outputs = indexed("n_theta", n) + indexed("n_dtheta", n)
    for c, (base, a) in enumerate(extras):
        samples[:, (2 + c) * n : (3 + c) * n] = rng.uniform(-a, a, size=(count, n))
        outputs += indexed(base, n)
    key = ("measurement_noise",)
    block = KernelBlock(
        name=name,
        states=[],
        inputs=[],
        outputs=outputs,
        output=_noise_output,
        params=NOISE_CONTRACT.values({"count": count, "2n": width}, samples=samples,
                                     rate=[rate]),
        feedthrough=False,
        kernel_key=key,
        validators=NOISE_CONTRACT.validators(name),
        # Piecewise linear in time: a kink at every sample, where implicit
        # multistep solvers drop their order (see SolverSettings).
        info={"seed": seed, "amplitude": amplitude, "kinks_per_second": rate,
              "contract": NOISE_CONTRACT},
    )
    return KernelSystem(block, dt=dt)
