"""The IMU's anti-alias filter: its 3 dB point, the gain of a line above the cut-off, the same
output as running the filter at the internal rate and decimating, and no change without lines."""

from __future__ import annotations

import numpy as np

from sim.config import AntiAliasConfig, ImuConfig, ImuVibrationConfig, real_vibration
from sim.imu import sample_imu, vibration_lines
from sim.imu_filter import LowPass, imu_filters
from sim.world import build_scene

from .conftest import short_config

RATE = 100


def _butterworth(f: float, cutoff: float) -> float:
    """The analog second-order Butterworth gain."""
    return float(1.0 / np.sqrt(1.0 + (f / cutoff) ** 4))


def test_the_low_pass_is_3_db_down_at_its_cut_off_and_falls_as_a_second_order_one() -> None:
    accel, gyro = imu_filters(AntiAliasConfig(), RATE)
    assert (accel.cutoff_hz, accel.internal_hz) == (40.0, 1600.0)
    assert (gyro.cutoff_hz, gyro.internal_hz) == (32.0, 2000.0)
    for lp in (accel, gyro):
        assert abs(abs(lp.response(np.array([lp.cutoff_hz])))[0] - np.sqrt(0.5)) < 1e-9
        assert abs(lp.response(np.array([1.0])))[0] > 0.9999
        f = np.array([90.0, 100.0, 180.0, 270.0])
        gain = np.abs(lp.response(f))
        assert np.all(np.diff(gain) < 0)
        expected = [_butterworth(x, lp.cutoff_hz) for x in f]
        # the bilinear transform's warp bends it down towards the internal Nyquist frequency
        assert np.all(gain <= expected)
        assert np.all(gain >= 0.8 * np.asarray(expected))
    assert abs(abs(accel.response(np.array([100.0])))[0] - 0.155) < 0.002
    assert abs(abs(gyro.response(np.array([100.0])))[0] - 0.100) < 0.002


def test_the_cut_offs_follow_the_output_rate_unless_given() -> None:
    assert [imu_filters(AntiAliasConfig(), r)[1].cutoff_hz for r in (100, 200, 400)] == [
        32.0,
        64.0,
        47.0,
    ]
    assert [imu_filters(AntiAliasConfig(), r)[0].cutoff_hz for r in (100, 200, 400)] == [
        40.0,
        80.0,
        160.0,
    ]
    given = imu_filters(AntiAliasConfig(accel_cutoff_hz=20.0, gyro_cutoff_hz=12.0), RATE)
    assert (given[0].cutoff_hz, given[1].cutoff_hz) == (20.0, 12.0)


def test_a_rotor_line_above_the_cut_off_reaches_the_output_at_the_filters_gain() -> None:
    lines = real_vibration("campus-drone").lines
    assert lines is not None
    one = lines.model_copy(update={"harmonics": (1.0,)})
    t = np.arange(0.0, 4.0, 1 / RATE)
    speed = np.full(len(t), 5.0)  # 110 Hz: its alias at 10 Hz
    filters = imu_filters(AntiAliasConfig(), RATE)
    raw_a, raw_g = vibration_lines(t, speed, one, np.random.default_rng(3))
    out_a, out_g = vibration_lines(t, speed, one, np.random.default_rng(3), filters)
    f = np.array([lines.base_hz + 5.0 * lines.hz_per_mps])
    for raw, out, lp in ((raw_a, out_a, filters[0]), (raw_g, out_g, filters[1])):
        ratio = out.std(0) / raw.std(0)
        assert np.allclose(ratio, abs(lp.response(f))[0], rtol=0.02)
    assert out_a.std(0).max() < 0.2 * raw_a.std(0).max()


def test_the_lines_are_what_the_filter_run_at_the_internal_rate_then_decimated_gives() -> None:
    lines = real_vibration("campus-drone").lines
    assert lines is not None
    speed_mps = 2.5  # every harmonic a multiple of 100 Hz: all fold to 0 Hz
    for axis, internal in ((0, 1600.0), (1, 2000.0)):
        step = int(internal // RATE)
        t_in = np.arange(0.0, 2.0, 1 / internal)
        raw = vibration_lines(t_in, np.full(len(t_in), speed_mps), lines, np.random.default_rng(5))
        lp = imu_filters(AntiAliasConfig(), RATE)[axis]
        ran = np.stack([lp.run(raw[axis][:, i]) for i in range(3)], 1)[::step]
        t_out = t_in[::step]
        out = vibration_lines(
            t_out,
            np.full(len(t_out), speed_mps),
            lines,
            np.random.default_rng(5),
            imu_filters(AntiAliasConfig(), RATE),
        )[axis]
        settled = t_out > 0.5
        assert np.abs(ran[settled] - out[settled]).max() < 1e-6
        folded = vibration_lines(
            t_out, np.full(len(t_out), speed_mps), lines, np.random.default_rng(5)
        )[axis]
        assert np.ptp(folded[settled], 0).max() < 1e-6  # raw: a constant (a pseudo-bias)
        assert np.abs(out[settled]).max() < 0.2 * np.abs(folded[settled]).max()


def test_without_lines_the_filter_changes_no_imu_sample() -> None:
    config = short_config("urban-car", 2.0, 2)
    ego = build_scene(config, np.random.default_rng(2)).ego
    t = np.arange(0.0, 1.9, 1 / RATE)
    for vibration in (None, ImuVibrationConfig()):
        on = sample_imu(ego, t, ImuConfig(vibration=vibration), np.random.default_rng(0))
        off = sample_imu(
            ego, t, ImuConfig(vibration=vibration, anti_alias=None), np.random.default_rng(0)
        )
        assert np.array_equal(on.accel, off.accel)
        assert np.array_equal(on.gyro, off.gyro)


def test_a_filtered_drone_stands_with_less_vibration_than_at_its_sensor() -> None:
    config = short_config("campus-drone", 1.0, 2)
    ego = build_scene(config, np.random.default_rng(2)).ego
    t = np.arange(0.0, 0.1, 1 / RATE)
    vib = real_vibration("campus-drone")
    filtered = sample_imu(ego, t, ImuConfig(vibration=vib), np.random.default_rng(0))
    raw = sample_imu(ego, t, ImuConfig(vibration=vib, anti_alias=None), np.random.default_rng(0))
    assert np.array_equal(filtered.accel_bias, raw.accel_bias)  # the other draws are the same
    assert filtered.accel[:, 2].std() < 0.5 * raw.accel[:, 2].std()


def test_the_biquad_runs_as_its_response_says() -> None:
    lp = LowPass(40.0, 1600.0)
    t = np.arange(0.0, 1.0, 1 / 1600.0)
    y = lp.run(np.sin(2 * np.pi * 100.0 * t))
    gain = abs(lp.response(np.array([100.0])))[0]
    assert abs(np.sqrt(2) * y[800:].std() - gain) < 1e-4
