"""``label_log`` on a simulated drive with the truth trajectory, and on logs missing things."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.geometry import se3_inv
from shared.labels import (
    CAMERA_BLIND,
    NO_DYNAMIC,
    RADAR_GAP,
    LabelShard,
    read_shard,
    write_shard,
)
from shared.logs import DriveLog, LogWriter, read_log
from shared.truth import load_truth
from supervision import (
    NoRadarError,
    OracleSegmenter,
    SupervisionConfig,
    evaluate_shard,
    label_log,
)
from supervision.config import TrackConfig
from tests.labeler.logs import no_images, rewritten_log
from tests.supervision.drives import Drive, with_blinded_images, without_movers

FAST = SupervisionConfig(flow_preset="fast")


@pytest.fixture(scope="module")
def shard(drive: Drive) -> LabelShard:
    return label_log(drive.mcap, drive.trajectory(), FAST)


def test_rigid_labels_equal_the_truth_static_flow_with_the_truth_trajectory(
    drive: Drive, shard: LabelShard
) -> None:
    truth = load_truth(drive.truth)
    assert len(shard) == truth.radar_frames - 1
    for i in range(len(shard)):
        pair = shard.pair(i)
        T_21 = se3_inv(truth["radar_pose"][i + 1]) @ truth["radar_pose"][i]
        np.testing.assert_allclose(pair.T_21, T_21, atol=2e-4)
        frame = truth.radar(i)
        static = ~frame["dynamic"] & (frame["kind"] == 0)
        np.testing.assert_allclose(pair.static_flow[static], frame["flow"][static], atol=2e-3)


def test_dynamic_mask_and_flow_are_accurate_on_the_sim_drive(
    drive: Drive, shard: LabelShard
) -> None:
    scores = evaluate_shard(shard, drive.truth)
    assert scores["mask_precision"] > 0.9
    assert scores["mask_recall"] > 0.7
    assert scores["static_epe_m"] < 0.005
    assert scores["dynamic_flow_epe_m"] < 0.1
    assert scores["dynamic_epe_m"] < scores["dynamic_rigid_only_epe_m"]
    assert scores["labelled_share"] > 0.9
    assert scores["optical_epe_px"] < 3.0
    a = shard.arrays
    assert a["optical_flow_valid"].any()
    assert a["dynamic_flow_valid"].any()
    assert not np.any(a["optical_flow_valid"] & ~a["dynamic"])


def test_shard_written_is_read_back_by_the_shared_reader(shard: LabelShard, tmp_path: Path) -> None:
    path = write_shard(tmp_path / "x.labels.npz", shard)
    back = read_shard(path)
    assert len(back) == len(shard)
    assert back.config_hash == shard.config_hash
    for key, value in shard.arrays.items():
        np.testing.assert_array_equal(back.arrays[key], value)


def test_log_without_images_gets_camera_blind_rigid_only_labels(
    drive: Drive, tmp_path: Path
) -> None:
    log = read_log(drive.mcap)
    path = rewritten_log(log, tmp_path / "blind.mcap", image=no_images)
    radial_only = FAST.model_copy(update={"track": TrackConfig(enabled=False)})
    blind = label_log(path, drive.trajectory(), radial_only)
    a = blind.arrays
    assert len(blind) == len(log.radar) - 1
    assert np.all(a["pair_flags"] & int(CAMERA_BLIND))
    assert not a["optical_flow_valid"].any()
    assert np.all(np.isfinite(a["static_flow"]))
    # movers still get a flow from their radial velocities alone, at a low confidence
    moving = a["dynamic_flow_valid"]
    assert moving.any()
    assert np.all(a["point_confidence"][moving] <= 0.5)
    scores = evaluate_shard(blind, drive.truth)
    assert scores["dynamic_epe_m"] <= scores["dynamic_rigid_only_epe_m"]


def test_a_missing_radar_frame_is_flagged_as_a_gap(drive: Drive, tmp_path: Path) -> None:
    log = read_log(drive.mcap)
    keep = [*log.radar[:5], *log.radar[6:9]]  # frame 5 dropped
    with LogWriter(tmp_path / "gap.mcap") as w:
        w.write_tf_static(log.start_ns, log.static_transforms)
        w.write_imu_batch(log.imu)
        for scan in keep:
            w.write_radar(scan.t_ns, scan.points)
    gapped = label_log(tmp_path / "gap.mcap", drive.trajectory(), FAST)
    flags = gapped.arrays["pair_flags"]
    assert [bool(f & int(RADAR_GAP)) for f in flags] == [False] * 4 + [True] + [False] * 2


def test_log_without_radar_is_refused(drive: Drive, tmp_path: Path) -> None:
    log = read_log(drive.mcap)
    path = rewritten_log(log, tmp_path / "noradar.mcap", radar=[])
    with pytest.raises(NoRadarError, match="radar frames") as err:
        label_log(path, drive.trajectory(), FAST)
    assert err.value.exit_code == 3


def test_oracle_segmenter_is_flagged_in_the_config_hash(drive: Drive) -> None:
    log = read_log(drive.mcap)
    keep = _short(log)
    oracle = label_log(
        drive.mcap, drive.trajectory(), FAST, segmenter=OracleSegmenter(drive.truth), log=keep
    )
    assert oracle.config_hash.endswith("-oracle")


def _short(log: DriveLog) -> DriveLog:
    from dataclasses import replace

    return replace(log, radar=log.radar[:4])


def test_without_a_trajectory_the_odometry_pipeline_gives_it(drive: Drive) -> None:
    shard = label_log(drive.mcap, None, FAST)
    scores = evaluate_shard(shard, drive.truth)
    assert len(shard) > 10
    assert scores["static_epe_m"] < 0.01
    assert scores["rte_m"] < 0.01


def test_empty_and_nan_radar_frames_are_labelled_without_a_crash(
    drive: Drive, tmp_path: Path
) -> None:
    log = read_log(drive.mcap)
    path = tmp_path / "odd.mcap"
    with LogWriter(path) as w:
        w.write_tf_static(log.start_ns, log.static_transforms)
        assert log.camera_info is not None
        w.write_camera_info(log.camera_info.t_ns, log.camera_info)
        w.write_imu_batch(log.imu)
        for frame in log.images[:12]:
            w.write_image(frame.t_ns, frame.data)
        for k, scan in enumerate(log.radar[:5]):
            points = scan.points.copy()
            if k == 1:
                points = points[:0]
            if k == 2:
                points[::3, 3] = np.nan
            w.write_radar(scan.t_ns, points)
    odd = label_log(path, drive.trajectory(), FAST)
    assert len(odd) == 4
    assert len(odd.pair(1).pc1) == 0
    assert len(odd.pair(2).pc1) == len(log.radar[2].points) - len(log.radar[2].points[::3])


def test_a_smoke_blinded_stretch_is_flagged_and_adds_no_false_movers(
    drive: Drive, tmp_path: Path
) -> None:
    log = read_log(drive.mcap)
    path = with_blinded_images(log, tmp_path / "blinded.mcap", first=8, last=16)
    shard = label_log(path, drive.trajectory(), FAST)
    blind = [bool(f & int(CAMERA_BLIND)) for f in shard.arrays["pair_flags"]]
    assert all(blind[8:16])
    assert not any(blind[:7])
    assert not any(blind[17:])
    scores = evaluate_shard(shard, drive.truth)
    assert scores["mask_precision"] > 0.9  # flat images give zero flow: no false movers
    assert scores["static_epe_m"] < 0.005


def test_a_drive_without_moving_objects_is_flagged_no_dynamic(drive: Drive, tmp_path: Path) -> None:
    path = without_movers(read_log(drive.mcap), drive.truth, tmp_path / "still.mcap")
    shard = label_log(path, drive.trajectory(), FAST)
    flags = shard.arrays["pair_flags"]
    assert np.mean([bool(f & int(NO_DYNAMIC)) for f in flags]) > 0.8
    assert shard.arrays["dynamic"].mean() < 0.01
