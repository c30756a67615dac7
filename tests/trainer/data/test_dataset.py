"""Frame-pair datasets: truncation, the split by log, and every supervision mode (the padding
collate is radarflow.data's: tests/radarflow/data/test_batch.py)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from radarflow.losses import project
from shared.geometry import se3_inv
from shared.labels import write_shard
from shared.truth import load_truth
from tests.shared.labels.builders import synthetic_shard
from trainer.data import (
    SUPERVISIONS,
    DataError,
    DataNotFoundError,
    LogFiles,
    PairDataset,
    find_logs,
    log_samples,
    sample_from_label,
    split_by_log,
)


def _samples(pairs: int = 3) -> list:
    shard = synthetic_shard(pairs=pairs)
    return [sample_from_label(p, shard.log_id, i) for i, p in enumerate(shard.pairs())]


def test_dataset_truncates_clouds_and_targets_together() -> None:
    ds = PairDataset(_samples(3), max_points=32)
    assert all(len(s.pc1) <= 32 and len(s.pc2) <= 32 for s in ds.samples)
    t = ds[2].targets
    assert t is not None
    assert len(t.dynamic) == len(ds[2].pc1) == 32


def _logs(n: int) -> list[LogFiles]:
    return [
        LogFiles(f"veh-{i % 3}", f"log-{i:02d}", Path(f"veh-{i % 3}/log-{i:02d}.mcap"))
        for i in range(n)
    ]


def test_split_is_by_whole_logs_and_deterministic() -> None:
    logs = _logs(10)
    train, val = split_by_log(logs, 0.3, seed=4)
    assert len(val) == 3
    assert {f.log for f in train}.isdisjoint({f.log for f in val})
    assert sorted(f.log for f in train + val) == sorted(f.log for f in logs)
    assert split_by_log(list(reversed(logs)), 0.3, seed=4) == (train, val)
    assert split_by_log(logs, 0.3, seed=5) != (train, val)


def test_split_keeps_one_log_on_each_side() -> None:
    train, val = split_by_log(_logs(2), 0.1, seed=0)
    assert len(train) == 1
    assert len(val) == 1
    train, val = split_by_log(_logs(1), 0.5, seed=0)
    assert len(train) == 1
    assert val == []
    with pytest.raises(DataError, match="val_fraction"):
        split_by_log(_logs(3), 1.0, seed=0)


def test_pairs_of_one_log_never_reach_both_sides(sim_data: Path) -> None:
    train_logs, val_logs = split_by_log(find_logs(sim_data), 0.5, seed=0)
    train = PairDataset.from_logs(train_logs, "self")
    val = PairDataset.from_logs(val_logs, "self")
    assert {s.log for s in train.samples}.isdisjoint({s.log for s in val.samples})


@pytest.mark.parametrize("mode", SUPERVISIONS)
def test_every_mode_gives_one_sample_per_consecutive_pair(sim_data: Path, mode: str) -> None:
    files = find_logs(sim_data)[0]
    truth = load_truth(files.truth)
    samples = log_samples(files, mode)  # type: ignore[arg-type]
    assert len(samples) == truth.radar_frames - 1
    assert (samples[0].targets is None) == (mode == "self")
    assert samples[0].dt == pytest.approx((truth["radar_t_ns"][1] - truth["radar_t_ns"][0]) * 1e-9)


def test_oracle_targets_are_the_truth(sim_data: Path) -> None:
    files = find_logs(sim_data)[0]
    truth = load_truth(files.truth)
    k = len(log_samples(files, "oracle")) - 1  # the last pair: the car is moving
    s = log_samples(files, "oracle")[k]
    assert s.targets is not None
    poses = truth["radar_pose"]
    np.testing.assert_allclose(s.targets.T_21, se3_inv(poses[k + 1]) @ poses[k], atol=1e-12)
    frame = truth.radar(k)
    np.testing.assert_array_equal(s.targets.dynamic, frame["dynamic"])
    dyn = s.targets.dyn_valid
    np.testing.assert_allclose(s.targets.dyn_flow[dyn], frame["flow"][dyn], atol=1e-6)


def test_oracle_optical_flow_matches_the_loss_projection(sim_data: Path) -> None:
    files = find_logs(sim_data)[0]
    truth = load_truth(files.truth)
    k = len(log_samples(files, "oracle")) - 1
    s = log_samples(files, "oracle")[k]
    assert s.targets is not None
    sel = s.targets.optical_valid
    if not sel.any():
        pytest.skip("no dynamic point in view in this pair")
    p = torch.from_numpy(s.pc1[None, :, :3]).double()
    f = torch.from_numpy(truth.radar(k)["flow"][None]).double()
    K = torch.from_numpy(s.targets.K).double()
    T = torch.from_numpy(s.targets.T_cam_radar).double()
    uv1, _ = project(p, K, T, 0.1)
    uv2, _ = project(p + f, K, T, 0.1)
    np.testing.assert_allclose(
        s.targets.optical_flow[sel], (uv2 - uv1)[0].numpy()[sel], rtol=1e-4, atol=1e-3
    )


def test_visc_mode_needs_the_shard_of_that_log(sim_data: Path, tmp_path: Path) -> None:
    files = find_logs(sim_data)[0]
    moved = LogFiles(files.vehicle, files.log, tmp_path / files.mcap.name)
    moved.mcap.write_bytes(files.mcap.read_bytes())
    with pytest.raises(DataNotFoundError, match="no label shard"):
        log_samples(moved, "visc")
    other = synthetic_shard(pairs=1, log="another-log")
    write_shard(moved.labels, other)
    with pytest.raises(DataError, match="shard of log 'another-log'"):
        log_samples(moved, "visc")


def test_visc_mode_reads_the_labelers_shard(sim_data: Path) -> None:
    files = find_logs(sim_data)[0]
    samples = log_samples(files, "visc")
    assert all(s.targets is not None for s in samples)
    assert isinstance(samples[0].targets.pose_weight, float)  # type: ignore[union-attr]


def test_find_logs_refuses_an_empty_or_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(DataNotFoundError, match="no such data folder"):
        find_logs(tmp_path / "none")
    with pytest.raises(DataNotFoundError, match=r"no <vehicle>/<log>\.mcap"):
        find_logs(tmp_path)


def test_depth_mode_labels_a_standing_car_as_nearly_still(sim_data: Path) -> None:
    files = find_logs(sim_data)[0]
    first = log_samples(files, "depth")[0]  # the car stands still for the first 2 s
    assert first.targets is not None
    assert np.linalg.norm(first.targets.T_21[:3, 3]) < 0.2
