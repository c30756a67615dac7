"""Opt-in camera traits: off leaves a drive's bytes alone; rolling shutter and blur change
frames only in motion; lens distortion reaches camera_info; the camera's time offset reaches the
stamps and the truth."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from odometry.frontend import KltTracker
from shared.ids import sha256_file
from shared.logs import read_log
from shared.truth import load_truth
from sim import DriveResult, simulate_drive
from sim.camera import read_offsets, render_scale
from sim.config import CameraConfig

from .conftest import short_config

SMALL = {"width": 160, "height": 120, "fx": 125.0, "fy": 125.0}
LENS = (-0.28, 0.07, 2e-4, -2e-4, 0.0)  # EuRoC cam0-like plumb_bob


def _drive(
    tmp: Path, name: str, seconds: float, scenario: str = "urban-car", **fields: object
) -> DriveResult:
    camera = {**SMALL, **fields.pop("camera", {})}  # type: ignore[dict-item]
    config = short_config(scenario, seconds, 8, depth={"enabled": False}, camera=camera, **fields)
    return simulate_drive(config, tmp / name)


def _frames(result: DriveResult) -> np.ndarray:
    log = read_log(result.mcap)
    return np.stack([im.decode(grayscale=True) for im in log.images]).astype(np.float32)


def test_every_trait_off_leaves_the_drive_bytes_unchanged(tmp_path: Path) -> None:
    default = _drive(tmp_path, "default", 1.0)
    off = _drive(
        tmp_path,
        "off",
        1.0,
        camera={
            "distortion": (0.0,) * 5,
            "readout_s": 0.0,
            "exposure_s": 0.0,
            "sparse_texture": False,
        },
        timing={"camera_time_offset_ns": 0},
        imu={"gyro_bias_offset": (0.0, 0.0, 0.0), "vibration": None},
    )
    for a, b in ((default.mcap, off.mcap), (default.truth, off.truth)):
        assert sha256_file(a) == sha256_file(b)
    keys = set(load_truth(default.truth).arrays)
    assert not keys & {"camera_time_offset_ns", "camera_D", "camera_readout_s"}


def test_rolling_shutter_and_blur_change_frames_only_in_motion(tmp_path: Path) -> None:
    slow = {"rate_hz": 5.0}
    for scenario, moves in (("urban-car", False), ("campus-drone", True)):  # the car stands 2 s
        plain = _frames(_drive(tmp_path, f"{scenario}-plain", 1.0, scenario, camera=slow))
        for trait in ({"readout_s": 0.1}, {"exposure_s": 0.1}):
            name = f"{scenario}-{next(iter(trait))}"
            other = _frames(_drive(tmp_path, name, 1.0, scenario, camera={**slow, **trait}))
            diff = np.abs(other - plain).mean()
            if moves:  # the drone turns at ~0.3 rad/s: ~4 px over the readout or exposure
                assert diff > 2.0
            else:
                assert diff < 0.5  # DN: only the pedestrians and JPEG move
            if moves and "exposure_s" in trait:  # blur smooths
                sharp = np.abs(np.diff(plain, axis=2)).mean()
                assert np.abs(np.diff(other, axis=2)).mean() < 0.95 * sharp


def test_sparse_texture_leaves_fewer_tracks_for_the_front_end(tmp_path: Path) -> None:
    def tracked(name: str, sparse: bool) -> float:
        config = short_config(
            seconds=1.0, seed=8, depth={"enabled": False}, camera={"sparse_texture": sparse}
        )
        log = read_log(simulate_drive(config, tmp_path / name).mcap)
        assert log.camera_info is not None
        tracker = KltTracker(log.camera_info)
        kept = []
        for image in log.images:
            tracker.track(image.t_ns, image.decode(grayscale=True))
            kept.append(tracker.last.tracked)
        return float(np.mean(kept[5:]))

    rich, sparse = tracked("rich", False), tracked("sparse", True)
    assert sparse < 0.8 * rich  # measured 85 against 135 on 4 s of this drive
    assert sparse > 20  # geometry keeps enough for the VIO


def test_readout_bands_and_exposure_samples_are_centred_on_the_capture() -> None:
    band_t, sample_t = read_offsets(CameraConfig(readout_s=0.04, shutter_bands=4, exposure_s=0.01))
    assert np.allclose(band_t, [-0.015, -0.005, 0.005, 0.015])
    assert np.isclose(sample_t.mean(), 0.0)
    assert len(sample_t) == 3
    assert read_offsets(CameraConfig()) == (np.zeros(1), np.zeros(1))


def test_distortion_is_written_in_camera_info_and_the_truth(tmp_path: Path) -> None:
    result = _drive(tmp_path, "lens", 0.5, camera={"distortion": LENS})
    info = read_log(result.mcap).camera_info
    assert info is not None
    assert info.distortion_model == "plumb_bob"
    assert np.allclose(info.D, LENS)
    truth = load_truth(result.truth)
    assert np.allclose(truth["camera_D"], LENS)
    assert np.allclose(truth["camera_K"], info.K)
    assert 0.7 < render_scale(CameraConfig(**SMALL, distortion=LENS)) < 1.0
    plain = read_log(_drive(tmp_path, "pinhole", 0.5).mcap).camera_info
    assert plain is not None
    assert not plain.D.any()


def test_camera_time_offset_is_in_the_stamps_and_the_truth(tmp_path: Path) -> None:
    offset = -35_000_000
    result = _drive(tmp_path, "offset", 1.0, timing={"camera_time_offset_ns": offset})
    plain = load_truth(_drive(tmp_path, "plain", 1.0).truth)
    truth = load_truth(result.truth)
    assert truth.camera_time_offset_ns == offset
    assert plain.camera_time_offset_ns == 0
    assert (truth["camera_t_ns"] - truth["camera_capture_t_ns"] == offset).all()
    assert np.array_equal(truth.camera_capture_t_ns, plain["camera_t_ns"])
    assert np.array_equal(truth["camera_pose"], plain["camera_pose"])  # sampled at true times
    stamps = [im.t_ns for im in read_log(result.mcap).images]
    assert np.array_equal(stamps, truth["camera_t_ns"])
    assert np.array_equal(truth["body_t_ns"], plain["body_t_ns"])  # the IMU's are true
