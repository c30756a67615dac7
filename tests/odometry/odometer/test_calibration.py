"""Variance inflation of the odometer's covariance, fitted on calibration drives."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from odometry.odometer import (
    InertialOdometer,
    OdometerConfig,
    OdometerError,
    Segments,
    VarianceCalibration,
    calibrate,
    fit_variance_scale,
    load_odometer,
    save_checkpoint,
)
from odometry.odometer.calibration import predict_segments
from odometry.odometer.checkpoint import save_calibration
from tests.labeler.synthetic import drone_motion, make_drive

SMALL = OdometerConfig(hidden=16, rate_hz=50.0, history_s=0.4)


def test_the_fit_recovers_a_known_per_axis_overconfidence() -> None:
    rng = np.random.default_rng(0)
    sigma = rng.uniform(0.01, 0.05, (4000, 3))  # what an odometer claims, per segment
    true_scale = np.array([9.0, 0.5, 4.0])  # its real errors are this much larger (in variance)
    residual = rng.normal(0.0, 1.0, sigma.shape) * sigma * np.sqrt(true_scale)
    scale = fit_variance_scale(residual, sigma**2)
    assert np.allclose(scale, true_scale, rtol=0.08)
    nis = (residual**2 / (sigma**2 * scale)).sum(axis=1)
    assert nis.mean() == pytest.approx(3.0)


def test_the_fit_refuses_too_few_segments_or_bad_variances() -> None:
    with pytest.raises(OdometerError, match="at least"):
        fit_variance_scale(np.zeros((5, 3)), np.ones((5, 3)))
    with pytest.raises(OdometerError, match="positive"):
        fit_variance_scale(np.zeros((50, 3)), np.zeros((50, 3)))


def _overconfident_segments(model: InertialOdometer, scale: np.ndarray, seed: int) -> Segments:
    """Segments whose targets differ from the model's prediction by ``scale`` × its variance."""
    rng = np.random.default_rng(seed)
    S = 600
    imu = rng.normal(0.0, 1.0, (S, SMALL.steps, 6)).astype(np.float32)
    seg = Segments(
        np.arange(S + 1, dtype=np.int64) * 100_000_000,
        imu,
        np.tile(np.eye(3), (S, 1, 1)),
        np.zeros((S, 3)),
        np.ones(S, bool),
    )
    t_hat, var = predict_segments(model, seg)
    target = t_hat - rng.normal(0.0, 1.0, (S, 3)) * np.sqrt(var * scale)
    valid = np.ones(S, bool)
    valid[:10] = False  # segments without a VIO target are left out
    target[:10] = np.nan
    return dataclasses.replace(seg, target=target, valid=valid)


def test_calibrating_an_overconfident_odometer_finds_its_factor_and_the_checkpoint_keeps_it(
    tmp_path: Path,
) -> None:
    model = InertialOdometer(SMALL)
    true_scale = np.array([16.0, 4.0, 1.0])
    sets = [_overconfident_segments(model, true_scale, s) for s in (1, 2)]
    calibration = calibrate(model, sets, ["cal-a.mcap", "cal-b.mcap"])
    assert calibration.segments == 2 * 590
    assert np.allclose(calibration.variance_scale, true_scale, rtol=0.12)
    assert calibration.nis_before > 6.0
    assert calibration.nis_after == pytest.approx(3.0)

    save_checkpoint(tmp_path, model, None, {"data": {"logs": ["train.mcap"]}})
    plain = load_odometer(tmp_path)  # an old checkpoint: no calibration, factor 1
    assert plain.calibration.variance_scale == (1.0, 1.0, 1.0)
    save_calibration(tmp_path, calibration.to_dict())
    calibrated = load_odometer(tmp_path)
    assert np.allclose(calibrated.calibration.variance_scale, calibration.variance_scale)
    assert calibrated.calibration.logs == ("cal-a.mcap", "cal-b.mcap")
    assert json.loads((tmp_path / "checkpoint.json").read_text())["data"]["logs"] == ["train.mcap"]

    # the predicted covariances carry the factor, in the heading frame (rotated to the world)
    drive = make_drive(drone_motion(3), seconds=4.0, imu_hz=100, camera_hz=10)
    a = plain.predict(drive.imu, drive.gt_t_ns, drive.gt_poses)
    b = calibrated.predict(drive.imu, drive.gt_t_ns, drive.gt_poses)
    assert np.allclose(a.translation, b.translation)
    sx, sy, _ = calibration.variance_scale
    xy_a = np.trace(a.covariance[:, :2, :2], axis1=1, axis2=2)
    xy_b = np.trace(b.covariance[:, :2, :2], axis1=1, axis2=2)
    assert np.all(xy_b >= min(sx, sy) * xy_a * 0.999)
    assert np.all(xy_b <= max(sx, sy) * xy_a * 1.001)
    z = 2  # heading frames are yawed about z, so the vertical variance scales alone
    assert np.allclose(b.covariance[:, z, z], a.covariance[:, z, z] * calibration.variance_scale[z])


def test_a_calibration_of_unknown_layout_is_an_error() -> None:
    with pytest.raises(OdometerError, match="unknown layout"):
        VarianceCalibration.from_meta(
            {"calibration": {"schema_version": 9, "variance_scale": [1, 1]}}
        )
