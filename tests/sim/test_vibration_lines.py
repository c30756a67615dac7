"""Engine and rotor lines: present standing, at the configured (aliased) frequencies, growing
with speed; a constant gyro bias offset; all off by default."""

from __future__ import annotations

import numpy as np

from sim.config import (
    ImuConfig,
    ImuVibrationConfig,
    VibrationLinesConfig,
    make_config,
    real_vibration,
)
from sim.imu import sample_imu, vibration_lines
from sim.world import build_scene

from .conftest import short_config

RATE = 100.0


def _alias(f: float, rate: float) -> float:
    return abs(f - round(f / rate) * rate)


def _peaks(x: np.ndarray, rate: float, count: int) -> list[float]:
    """Frequencies of the ``count`` strongest spectral lines of ``x`` (Hann window)."""
    spec = np.abs(np.fft.rfft((x - x.mean()) * np.hanning(len(x))))
    f = np.fft.rfftfreq(len(x), 1 / rate)
    found: list[float] = []
    for i in np.argsort(spec)[::-1]:
        if all(abs(f[i] - g) > 1.0 for g in found):
            found.append(float(f[i]))
        if len(found) == count:
            break
    return sorted(found)


def test_lines_are_off_by_default_and_presets_exist_for_every_scenario() -> None:
    assert ImuVibrationConfig().lines is None
    assert ImuConfig().gyro_bias_offset == (0.0, 0.0, 0.0)
    assert real_vibration("urban-car").lines == VibrationLinesConfig()
    assert real_vibration("suburban-car").lines == VibrationLinesConfig()
    drone = real_vibration("campus-drone")
    assert drone.lines is not None
    assert drone.lines.base_hz > RATE / 2
    assert drone.road_accel_per_mps == 0.0


def test_a_standing_car_idles_with_its_engine_lines_at_their_aliases() -> None:
    config = short_config("urban-car", 2.0, 2)
    ego = build_scene(config, np.random.default_rng(2)).ego
    t = np.arange(0.0, 1.9, 1 / RATE)  # the car stands for its first 2 s
    # the lines sampled raw (no anti-alias filter: tests/sim/test_imu_filter.py has the filter)
    imu_config = ImuConfig(vibration=real_vibration("urban-car"), anti_alias=None)
    imu = sample_imu(ego, t, imu_config, np.random.default_rng(0))
    lines = VibrationLinesConfig()
    expected = sorted(_alias(k * lines.base_hz, RATE) for k in (1, 2, 3))
    found = _peaks(imu.accel[:, 2], RATE, 3)
    assert np.allclose(found, expected, atol=1.1)  # 0.53 Hz bins
    assert 0.16 <= imu.accel[:, 2].std() <= 1.08  # a real log's standing range
    assert 0.014 <= imu.gyro[:, 0].std() <= 0.08


def test_rotor_lines_fold_back_below_the_imu_rate_and_grow_with_speed() -> None:
    lines = real_vibration("campus-drone").lines
    assert lines is not None
    t = np.arange(0.0, 8.0, 1 / RATE)
    still_a, still_g = vibration_lines(t, np.zeros(len(t)), lines, np.random.default_rng(1))
    expected = sorted(_alias(k * lines.base_hz, RATE) for k in (1, 2, 3))
    assert np.allclose(_peaks(still_a[:, 2], RATE, 3), expected, atol=0.3)
    assert np.allclose(_peaks(still_g[:, 0], RATE, 3), expected, atol=0.3)
    assert 0.16 <= still_a[:, 2].std() <= 1.08
    assert 0.014 <= still_g[:, 0].std() <= 0.08
    assert abs(still_a.mean(0)).max() < 0.05  # zero mean: no bias
    fast_a, _ = vibration_lines(t, np.full(len(t), 4.0), lines, np.random.default_rng(1))
    assert fast_a[:, 2].std() > 1.3 * still_a[:, 2].std()
    shifted = _alias(lines.base_hz + 4.0 * lines.hz_per_mps, RATE)
    assert min(abs(f - shifted) for f in _peaks(fast_a[:, 2], RATE, 3)) < 0.3


def test_gyro_bias_offset_is_added_to_the_bias_and_its_truth() -> None:
    config = short_config("urban-car", 2.0, 2)
    ego = build_scene(config, np.random.default_rng(2)).ego
    t = np.arange(0.0, 1.9, 1 / RATE)
    plain = sample_imu(ego, t, ImuConfig(), np.random.default_rng(0))
    offset = (0.0, 0.0, 0.08)
    biased = sample_imu(ego, t, ImuConfig(gyro_bias_offset=offset), np.random.default_rng(0))
    assert np.allclose(biased.gyro_bias - plain.gyro_bias, offset)
    assert np.allclose(biased.gyro - plain.gyro, offset)
    assert np.array_equal(biased.accel, plain.accel)


def test_lines_round_trip_through_the_simulator_config() -> None:
    config = make_config(
        scenario="campus-drone", seconds=1.0, imu={"vibration": real_vibration("campus-drone")}
    )
    assert make_config(**config.model_dump(mode="json")) == config
