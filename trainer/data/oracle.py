"""Oracle supervision: simulator truth converted into the same labels the labeler writes.

The upper bound of the label pipeline: exact ``T_21`` (from the true radar poses), the true
dynamic mask, the true flow of dynamic points as their dynamic-flow target, and optical-flow
targets made by projecting the true flow into the camera (points ahead of the camera and inside
the image). Labels are as complete as a perfect labeler's would be: dynamic flow and optical
flow only for dynamic points, as L_dyn and L_opt use them.
"""

from __future__ import annotations

import numpy as np

from shared.geometry import se3_inv, static_flow, transform_points
from shared.labels import NO_DYNAMIC, LabelPair, LabelShard
from shared.truth import DriveTruth, TruthError, load_truth
from trainer.data.errors import DataError, DataNotFoundError
from trainer.data.logs import RadarLog

ORACLE_VERSION = "oracle-1"
MIN_DEPTH_M = 0.1


def _project(T_cam_radar: np.ndarray, K: np.ndarray, xyz: np.ndarray) -> tuple[np.ndarray, ...]:
    cam = transform_points(T_cam_radar, xyz)  # (N, 3)
    z = cam[:, 2]
    uv = (cam @ K.T)[:, :2] / np.maximum(z, MIN_DEPTH_M)[:, None]  # (N, 2)
    return uv, z


def oracle_pair(truth: DriveTruth, radar: RadarLog, k: int) -> LabelPair:
    """Labels of the pair (frame ``k``, frame ``k + 1``) from the truth."""
    T_21 = se3_inv(truth["radar_pose"][k + 1]) @ truth["radar_pose"][k]
    frame = truth.radar(k)
    pc1, pc2 = radar.clouds[k], radar.clouds[k + 1]
    xyz = pc1[:, :3].astype(np.float64)
    K = np.asarray(truth["camera_K"], dtype=np.float64)
    T_cr = radar.calibration.T_camera_radar
    w, h = (int(v) for v in truth["camera_size"])
    dynamic = frame["dynamic"].astype(bool)
    flow = frame["flow"].astype(np.float64)
    uv1, z1 = _project(T_cr, K, xyz)
    uv2, z2 = _project(T_cr, K, xyz + flow)
    inside = (uv1[:, 0] >= 0) & (uv1[:, 0] < w) & (uv1[:, 1] >= 0) & (uv1[:, 1] < h)
    optical_valid = dynamic & (z1 > MIN_DEPTH_M) & (z2 > MIN_DEPTH_M) & inside
    n = len(pc1)
    return LabelPair(
        t1_ns=int(radar.t_ns[k]),
        t2_ns=int(radar.t_ns[k + 1]),
        pc1=pc1,
        pc2=pc2,
        T_21=T_21,
        K=K,
        T_cam_radar=T_cr,
        confidence=1.0,
        flags=0 if dynamic.any() else int(NO_DYNAMIC),
        static_flow=static_flow(T_21, xyz).astype(np.float32),
        dynamic=dynamic,
        dynamic_valid=np.ones(n, dtype=bool),
        dynamic_flow=np.where(dynamic[:, None], flow, np.nan).astype(np.float32),
        dynamic_flow_valid=dynamic.copy(),
        optical_flow=np.where(optical_valid[:, None], uv2 - uv1, np.nan).astype(np.float32),
        optical_flow_valid=optical_valid,
        point_confidence=np.ones(n, dtype=np.float32),
    )


def load_checked_truth(radar: RadarLog) -> DriveTruth:
    """The log's ``.gt.npz``, checked against its radar frames."""
    path = radar.files.truth
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no ground truth beside {radar.files.mcap}")
    try:
        truth = load_truth(path)
    except TruthError as err:
        raise DataError(f"{path}: unusable ground truth: {err}") from err
    sizes = np.diff(truth["radar_offsets"])
    if len(sizes) != len(radar.clouds) or any(
        s != len(c) for s, c in zip(sizes, radar.clouds, strict=True)
    ):
        raise DataError(f"{path}: radar frames do not match those of {radar.files.mcap}")
    return truth


def oracle_shard(radar: RadarLog) -> LabelShard:
    """A label shard of every consecutive frame pair of the log, from its truth."""
    truth = load_checked_truth(radar)
    pairs = [oracle_pair(truth, radar, k) for k in range(len(radar.clouds) - 1)]
    return LabelShard.from_pairs(
        pairs,
        labeler_version=ORACLE_VERSION,
        config_hash="truth",
        log_id=radar.files.log,
        vehicle_id=radar.files.vehicle,
    )
