"""The learned inertial odometer: inputs, losses, training loop, checkpoint round trip."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
import torch

from odometry.odometer import (
    InertialOdometer,
    OdometerCheckpointError,
    OdometerConfig,
    OdometerError,
    OdometerTrainConfig,
    build_segments,
    gaussian_nll,
    load_checkpoint,
    load_odometer,
    load_optimizer_state,
    mse_loss,
    train,
    yaw_rotation,
)
from odometry.odometer.train import _rotate_z
from tests.labeler.synthetic import car_motion, drone_motion, make_drive

SMALL = OdometerConfig(hidden=16, rate_hz=50.0, history_s=0.6)


def _segments(seed: int, seconds: float = 12.0):  # type: ignore[no-untyped-def]
    drive = make_drive(drone_motion(seed), seconds=seconds, imu_hz=100, camera_hz=10)
    return build_segments(drive.imu, drive.gt_t_ns, drive.gt_poses, SMALL), drive


def test_targets_are_translations_in_the_heading_frame() -> None:
    seg, drive = _segments(1)
    dp = np.diff(drive.gt_poses[:, :3, 3], axis=0)
    world = np.einsum("sij,sj->si", seg.heading, seg.target)
    assert np.allclose(world, dp, atol=1e-9)
    assert seg.imu.shape == (len(dp), SMALL.steps, 6)
    assert not seg.valid[0]  # its window reaches before the first IMU sample
    assert seg.valid[-1]
    # heading frames are pure yaw: gravity-aligned
    assert np.allclose(seg.heading[:, 2], [0.0, 0.0, 1.0])


def test_inputs_are_gravity_free_and_heading_invariant() -> None:
    drive = make_drive(car_motion(2, static_s=3.0), seconds=4.0, imu_hz=100, camera_hz=10)
    seg = build_segments(drive.imu, drive.gt_t_ns, drive.gt_poses, SMALL)
    still = seg.imu[seg.valid][:5]  # the first valid windows are at rest
    assert np.abs(still[..., :3]).max() < 1e-6  # no gravity left, no acceleration
    R = yaw_rotation(np.array([[[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]]))
    assert np.allclose(R[0] @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])


def test_losses_match_their_formulas() -> None:
    t = torch.tensor([[1.0, 2.0, 3.0]])
    t_hat = torch.tensor([[1.5, 2.0, 2.0]])
    c = torch.tensor([[0.0, math.log(2.0), 0.0]])
    assert float(mse_loss(t, t_hat)) == pytest.approx(0.25 + 1.0)
    expected = 0.5 * (2 * math.log(2.0) + 0.25 + 0.0 + 1.0)
    assert float(gaussian_nll(t, t_hat, c)) == pytest.approx(expected)


def test_yaw_perturbation_rotates_about_z_only() -> None:
    x = torch.tensor([[[1.0, 0.0, 5.0]]])
    y = _rotate_z(x, torch.tensor([math.pi / 2]))
    assert torch.allclose(y, torch.tensor([[[0.0, 1.0, 5.0]]]), atol=1e-6)


def test_training_reduces_the_loss_and_round_trips_its_checkpoint(tmp_path: Path) -> None:
    sets = [_segments(s)[0] for s in (3, 4)]
    seen: list[float] = []
    config = OdometerTrainConfig(epochs=6, mse_epochs=4, batch_size=32, lr=3e-3, seed=1)
    result = train(
        sets, tmp_path / "ckpt", SMALL, config, {"logs": ["a", "b"]}, lambda r: seen.append(r.train)
    )
    mse = [e.train for e in result.epochs if e.loss == "mse"]
    assert mse[-1] < 0.7 * mse[0]
    assert [e.loss for e in result.epochs] == ["mse"] * 4 + ["nll"] * 2
    assert len(seen) == 6

    model, meta = load_checkpoint(tmp_path / "ckpt")
    assert meta["epoch"] == 6
    assert meta["model_config"]["hidden"] == 16
    assert meta["train_config"]["mse_epochs"] == 4
    assert meta["data"]["logs"] == ["a", "b"]
    assert len(meta["history"]) == 6
    assert json.loads((tmp_path / "ckpt" / "checkpoint.json").read_text())["kind"] == (
        "odometry.odometer"
    )
    odometer = load_odometer(tmp_path / "ckpt")
    x = torch.from_numpy(sets[0].imu[:4])
    with torch.no_grad():
        a, ca = model(x)
        b, cb = odometer.model(x)
    assert torch.equal(a, b)
    assert torch.equal(ca, cb)
    # the optimizer state resumes too
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr)
    load_optimizer_state(tmp_path / "ckpt", opt, meta)
    assert len(opt.state) == len(list(model.parameters()))


def test_training_scales_the_inputs_to_their_spread_and_the_checkpoint_keeps_it(
    tmp_path: Path,
) -> None:
    seg, _ = _segments(6, seconds=6.0)
    train([seg], tmp_path, SMALL, OdometerTrainConfig(epochs=1, mse_epochs=1, batch_size=16))
    model, meta = load_checkpoint(tmp_path)
    scale = np.array(meta["model_config"]["input_scale"])
    flat = seg.imu[seg.valid].reshape(-1, 6)
    assert scale[0] == scale[1]  # x and y share one scale: a yaw rotation keeps its meaning
    assert scale[3] == scale[4]
    assert scale[2] == pytest.approx(flat[:, 2].std(), rel=0.05)
    assert scale[5] == pytest.approx(flat[:, 5].std(), rel=0.05)
    assert tuple(model.config.input_scale) == pytest.approx(tuple(scale))
    # a checkpoint written before inputs were scaled loads with unit scales
    doc = json.loads((tmp_path / "checkpoint.json").read_text())
    del doc["model_config"]["input_scale"]
    (tmp_path / "checkpoint.json").write_text(json.dumps(doc))
    old, _ = load_checkpoint(tmp_path)
    assert tuple(old.config.input_scale) == (1.0,) * 6


def test_prediction_gives_world_translations_with_covariances(tmp_path: Path) -> None:
    seg, drive = _segments(5, seconds=6.0)
    train([seg], tmp_path, SMALL, OdometerTrainConfig(epochs=1, mse_epochs=1, batch_size=16))
    out = load_odometer(tmp_path).predict(drive.imu, drive.gt_t_ns, drive.gt_poses)
    assert out.translation.shape == (len(drive.gt_t_ns) - 1, 3)
    assert np.all(np.linalg.eigvalsh(out.covariance) > 0)
    assert np.array_equal(out.usable, seg.valid)


def test_missing_or_foreign_checkpoints_are_clear_errors(tmp_path: Path) -> None:
    with pytest.raises(OdometerCheckpointError, match="not an odometer checkpoint"):
        load_checkpoint(tmp_path)
    model = InertialOdometer(SMALL)
    from odometry.odometer import save_checkpoint

    save_checkpoint(tmp_path, model, None, {})
    doc = json.loads((tmp_path / "checkpoint.json").read_text())
    doc["kind"] = "trainer.flow"
    (tmp_path / "checkpoint.json").write_text(json.dumps(doc))
    with pytest.raises(OdometerCheckpointError, match="schema"):
        load_checkpoint(tmp_path)


def test_too_few_segments_is_an_error(tmp_path: Path) -> None:
    seg, _ = _segments(6, seconds=1.0)
    with pytest.raises(OdometerError):
        train([seg], tmp_path, SMALL, OdometerTrainConfig(epochs=1))
