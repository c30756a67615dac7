"""The IMU: specific force and angular rate from the exact trajectory, plus MEMS errors.

Measurement model, per axis, body frame::

    accel = (1 + s_a) * R_wbᵀ (a_w + g ẑ) + b_a + n_a,     gyro = (1 + s_g) * ω_b + b_g + n_g

``n`` is white noise of standard deviation ``density * sqrt(rate)``; biases start at a random
value and follow a random walk with per-sample step ``random_walk * sqrt(1 / rate)``; ``s`` are
constant scale-factor errors (0 by default). ``noise_free`` gives the exact values.

Vibration (off by default: ``ImuConfig.vibration`` is None; ``visc sim --imu-vibration`` or
``make_config(imu={"vibration": {}})`` turns it on with :class:`ImuVibrationConfig`'s
defaults). A road vehicle's IMU feels its wheels and the road, and both grow with speed — the
cue learned inertial odometry uses to tell a car's speed from its IMU alone. Two terms, each
linear in the speed ``v``: a wheel-order vibration (an imbalance turning with the wheels, phase
``s / r`` for the distance ``s`` driven and wheel radius ``r``: vertical ``A v sin(s / r)``,
longitudinal ``A v cos(s / r) / 2``), and band-limited road roughness (Gaussian, zero mean, a
flat spectrum between ``road_band_hz``, RMS ``k v`` on the vertical axis, half that laterally
and longitudinally, and a pitch/roll rate of RMS ``k_g v``). Both have zero mean, so they add
no bias; at rest they vanish. The draws come after every other draw from the same generator, so
turning vibration on leaves the rest of the IMU's errors unchanged.

Engine or rotor lines (``ImuVibrationConfig.lines``, off by default; :func:`sim.config.
real_vibration` gives a car's engine idle or a drone's rotors) are present standing too: a
fundamental at ``base_hz + hz_per_mps v`` and its harmonics, each a sinusoid of random phase per
axis whose amplitude grows with ``v``. The phase integrates the frequency. A real MEMS IMU
samples at kHz and low-passes before it decimates to its output rate (:mod:`sim.imu_filter`,
``ImuConfig.anti_alias``, a Bosch BMI088's): each line passes that filter (gain ``|H(f)|`` and
phase ``arg H(f)`` at its instantaneous frequency, the filter's steady state, which is what
running it at the internal rate and keeping every n-th sample gives for a slowly changing line)
and is then evaluated at the IMU's sampling instants, so a line above half the IMU rate shows at
its alias ``|f - round(f / rate) rate|`` with the filter's gain. ``anti_alias=None`` samples
the lines raw (the simulator before the filter). Zero mean: no bias.
``ImuConfig.gyro_bias_offset`` adds a constant to the gyro bias (an uncalibrated MEMS gyro's
~0.08 rad/s), recorded in the truth's ``imu_gyro_bias``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.config import ImuConfig, ImuVibrationConfig, VibrationLinesConfig
from sim.imu_filter import LowPass, imu_filters
from sim.trajectory import SplineTrajectory

FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy


@dataclass(frozen=True)
class ImuSamples:
    """Measurements and the true biases behind them."""

    t: FloatArray  # (N,) capture times, s since the log start
    accel: FloatArray  # (N, 3) m/s²
    gyro: FloatArray  # (N, 3) rad/s
    accel_bias: FloatArray  # (N, 3)
    gyro_bias: FloatArray  # (N, 3)
    accel_scale: FloatArray  # (3,) scale-factor errors s_a
    gyro_scale: FloatArray  # (3,) s_g


def exact_imu(
    trajectory: SplineTrajectory, t: FloatArray, gravity: float
) -> tuple[FloatArray, FloatArray]:
    """Noise-free specific force and angular rate (body frame) at times ``t``."""
    state = trajectory.state(t)
    f_world = state.acceleration + np.array([0.0, 0.0, gravity])
    return np.einsum("nji,nj->ni", state.rotation, f_world), state.omega_body


def sample_imu(
    trajectory: SplineTrajectory, t: FloatArray, config: ImuConfig, rng: np.random.Generator
) -> ImuSamples:
    """IMU readings at times ``t`` with the configured errors."""
    accel, gyro = exact_imu(trajectory, t, config.gravity)
    n = len(t)
    if config.noise_free:
        zero = np.zeros((n, 3))
        return ImuSamples(t, accel, gyro, zero, zero.copy(), np.zeros(3), np.zeros(3))
    dt = 1.0 / config.rate_hz
    b_a = rng.normal(0.0, config.accel_bias_initial_std, 3) + np.cumsum(
        rng.normal(0.0, config.accel_bias_random_walk * np.sqrt(dt), (n, 3)), 0
    )
    b_g = rng.normal(0.0, config.gyro_bias_initial_std, 3) + np.cumsum(
        rng.normal(0.0, config.gyro_bias_random_walk * np.sqrt(dt), (n, 3)), 0
    )
    if any(config.gyro_bias_offset):
        b_g = b_g + np.asarray(config.gyro_bias_offset)
    s_a = rng.normal(0.0, config.scale_error_std, 3)
    s_g = rng.normal(0.0, config.scale_error_std, 3)
    noise_a = rng.normal(0.0, config.accel_noise_density / np.sqrt(dt), (n, 3))
    noise_g = rng.normal(0.0, config.gyro_noise_density / np.sqrt(dt), (n, 3))
    if config.vibration is not None:
        filters = (
            None if config.anti_alias is None else imu_filters(config.anti_alias, config.rate_hz)
        )
        vib_a, vib_g = vibration(trajectory, t, config.rate_hz, config.vibration, rng, filters)
        noise_a, noise_g = noise_a + vib_a, noise_g + vib_g
    return ImuSamples(
        t, (1 + s_a) * accel + b_a + noise_a, (1 + s_g) * gyro + b_g + noise_g, b_a, b_g, s_a, s_g
    )


def vibration(
    trajectory: SplineTrajectory,
    t: FloatArray,
    rate_hz: float,
    config: ImuVibrationConfig,
    rng: np.random.Generator,
    filters: tuple[LowPass, LowPass] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """Speed-dependent (accel (N, 3), gyro (N, 3)) vibration in the body frame at times ``t``;
    the lines pass the IMU's (accel, gyro) anti-alias ``filters`` (None: sampled raw)."""
    speed = np.linalg.norm(trajectory.state(t).velocity, axis=1)
    distance = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(t))])
    phase = distance / config.wheel_radius_m + rng.uniform(0.0, 2 * np.pi)
    wheel = config.wheel_accel_per_mps * speed
    accel = np.zeros((len(t), 3))
    accel[:, 0] = 0.5 * wheel * np.cos(phase)
    accel[:, 2] = wheel * np.sin(phase)
    road = _band_noise(len(t), rate_hz, config.road_band_hz, rng, 5)
    accel += road[:, :3] * (config.road_accel_per_mps * speed)[:, None] * [0.5, 0.5, 1.0]
    gyro = np.zeros((len(t), 3))
    gyro[:, :2] = road[:, 3:] * (config.road_gyro_per_mps * speed)[:, None]
    if config.lines is not None:
        line_a, line_g = vibration_lines(t, speed, config.lines, rng, filters)
        accel, gyro = accel + line_a, gyro + line_g
    return accel, gyro


def vibration_lines(
    t: FloatArray,
    speed: FloatArray,
    config: VibrationLinesConfig,
    rng: np.random.Generator,
    filters: tuple[LowPass, LowPass] | None = None,
) -> tuple[FloatArray, FloatArray]:
    """(accel (N, 3), gyro (N, 3)) engine or rotor lines sampled at ``t`` for ``speed`` (N,),
    each through the IMU's (accel, gyro) anti-alias ``filters`` first (None: sampled raw)."""
    freq = config.base_hz + config.hz_per_mps * speed
    cycles = np.concatenate([[0.0], np.cumsum(0.5 * (freq[1:] + freq[:-1]) * np.diff(t))])
    cycles += freq[0] * t[0] if len(t) else 0.0
    phases = rng.uniform(0.0, 2 * np.pi, (len(config.harmonics), 2, 3))
    accel, gyro = np.zeros((len(t), 3)), np.zeros((len(t), 3))
    grow_a = config.accel_amplitude + config.accel_per_mps * speed
    grow_g = config.gyro_amplitude + config.gyro_per_mps * speed
    for k, rel in enumerate(config.harmonics):
        arg = 2 * np.pi * (k + 1) * cycles[:, None]
        gain_a = gain_g = np.ones((len(t), 1), complex)
        if filters is not None:
            gain_a = filters[0].response((k + 1) * freq)[:, None]
            gain_g = filters[1].response((k + 1) * freq)[:, None]
        wave_a = np.abs(gain_a) * np.sin(arg + phases[k, 0] + np.angle(gain_a))
        wave_g = np.abs(gain_g) * np.sin(arg + phases[k, 1] + np.angle(gain_g))
        accel += rel * grow_a[:, None] * np.asarray(config.accel_axes) * wave_a
        gyro += rel * grow_g[:, None] * np.asarray(config.gyro_axes) * wave_g
    return accel, gyro


def _band_noise(
    n: int, rate_hz: float, band_hz: tuple[float, float], rng: np.random.Generator, channels: int
) -> FloatArray:
    """(n, channels) zero-mean Gaussian noise of unit RMS with a flat spectrum inside the band."""
    white = rng.normal(0.0, 1.0, (n, channels))
    spectrum = np.fft.rfft(white, axis=0)
    f = np.fft.rfftfreq(n, 1.0 / rate_hz)
    spectrum[(f < band_hz[0]) | (f > band_hz[1])] = 0.0
    out = np.fft.irfft(spectrum, n, axis=0)
    rms = np.sqrt(np.mean(out**2, axis=0))
    return out / np.where(rms > 0, rms, 1.0)
