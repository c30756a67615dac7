"""The IMU noise measured from the log: known answers on white, smooth and vibrating signals."""

from __future__ import annotations

import numpy as np
import pytest

from odometry.vio import ImuNoise, ImuStream
from odometry.vio.noise import ImuNoiseProfile, local_noise_std, quadratic_residual
from shared.logs import ImuSeries

RATE = 100.0


def _band(n: int, lo: float, hi: float, rng: np.random.Generator, channels: int) -> np.ndarray:
    """Unit-RMS Gaussian noise with a flat spectrum between ``lo`` and ``hi`` Hz."""
    spectrum = np.fft.rfft(rng.normal(size=(n, channels)), axis=0)
    f = np.fft.rfftfreq(n, 1.0 / RATE)
    spectrum[(f < lo) | (f > hi)] = 0.0
    out = np.fft.irfft(spectrum, n, axis=0)
    return out / np.sqrt(np.mean(out**2, axis=0))


def test_quadratic_residual_removes_a_parabola_and_reports_the_white_share() -> None:
    t = np.arange(200.0)[:, None]
    residual, keep = quadratic_residual(3.0 + 0.2 * t - 0.01 * t**2, half_width=12)
    assert np.abs(residual).max() < 1e-9
    # the centre weight of a 25-sample quadratic smoother is 3(3m²+3m−1)/((2m+3)(2m+1)(2m−1))
    m = 12
    w0 = 3 * (3 * m * m + 3 * m - 1) / ((2 * m + 3) * (2 * m + 1) * (2 * m - 1))
    assert keep == pytest.approx(1 - w0)


def test_white_noise_on_smooth_motion_is_measured_at_its_own_level() -> None:
    rng = np.random.default_rng(0)
    t = np.arange(20_000) / RATE
    smooth = np.stack([2.0 * np.sin(2 * np.pi * 0.3 * t), 9.81 + 0.5 * np.cos(0.7 * t)], 1)
    sigma = np.array([0.02, 0.05])
    std = local_noise_std(smooth + rng.normal(0, sigma, (len(t), 2)), RATE, 0.25, 1.0)
    assert np.median(std, axis=0) == pytest.approx(sigma, rel=0.05)
    assert np.quantile(std[:, 0], 0.99) < 1.5 * sigma[0]  # a 1 s average of 100 samples


def test_white_noise_summed_over_an_interval_is_measured_at_its_own_level() -> None:
    rng = np.random.default_rng(3)
    t = np.arange(20_000) / RATE
    signal = (np.sin(2 * np.pi * 0.2 * t) + rng.normal(0, 0.03, len(t)))[:, None]
    std = local_noise_std(signal, RATE, 1.0, 2.0, interval_s=0.1)
    assert np.median(std) == pytest.approx(0.03, rel=0.1)


def test_band_limited_vibration_counts_as_its_per_sample_variance() -> None:
    rng = np.random.default_rng(1)
    vibration = 0.3 * _band(20_000, 8.0, 25.0, rng, 1)
    std = local_noise_std(vibration, RATE, 0.25, 1.0)
    assert np.median(std) == pytest.approx(0.3, rel=0.1)


def _stream(seconds: float, vibrate_after_s: float, rng: np.random.Generator) -> ImuStream:
    n = int(seconds * RATE)
    t = np.arange(n) / RATE
    accel = np.tile([0.0, 0.0, 9.81], (n, 1)) + rng.normal(0, 1.7e-3 * np.sqrt(RATE), (n, 3))
    gyro = rng.normal(0, 2.4e-4 * np.sqrt(RATE), (n, 3))
    shaking = (t >= vibrate_after_s)[:, None]
    accel += shaking * 0.25 * _band(n, 8.0, 25.0, rng, 3) * [0.5, 0.5, 1.0]
    gyro[:, :2] += shaking * 5e-3 * _band(n, 8.0, 25.0, rng, 2)
    return ImuStream(ImuSeries(np.round(t * 1e9).astype(np.int64), accel, gyro))


def test_profile_keeps_the_datasheet_when_quiet_and_inflates_where_it_shakes() -> None:
    noise = ImuNoise()
    stream = _stream(30.0, 15.0, np.random.default_rng(2))
    profile = ImuNoiseProfile.measure(stream, noise, 0.25, 1.0)
    acc, gyr = profile.densities(2_000_000_000, 12_000_000_000)
    assert acc == pytest.approx(np.full(3, noise.accel_noise_density))  # 1.7e-3 < 2.5e-3
    assert gyr == pytest.approx(np.full(3, noise.gyro_noise_density))
    quiet = profile.params(5_000_000_000, 5_100_000_000)
    assert np.allclose(quiet.getAccelerometerCovariance(), np.eye(3) * noise.accel_noise_density**2)
    acc, gyr = profile.densities(18_000_000_000, 28_000_000_000)
    expected = np.sqrt((0.25 * np.array([0.5, 0.5, 1.0])) ** 2 + 1.7e-3**2 * RATE) / np.sqrt(RATE)
    assert acc == pytest.approx(expected, rel=0.15)  # band-limited: up to 5 % high (the fit)
    assert gyr[:2] == pytest.approx(np.hypot(5e-3, 2.4e-4 * np.sqrt(RATE)) / np.sqrt(RATE), rel=0.1)
    assert gyr[2] == pytest.approx(noise.gyro_noise_density)
    shaking = profile.params(20_000_000_000, 20_100_000_000)
    cov = np.diag(shaking.getAccelerometerCovariance())
    here, _ = profile.densities(20_000_000_000, 20_100_000_000)  # a 1 s average: ±12 % noisy
    assert np.sqrt(cov) == pytest.approx(here, rel=0.026)  # rounded to 5 % steps
    assert profile.params(20_000_000_000, 20_100_000_000) is shaking  # shared, not rebuilt
