"""Cross-modal (CMFlow-style) supervision: the depth sensor plus VIO transforms.

The paper ran CMFlow with a depth camera's point cloud plus VINS-Fusion transforms. Here the
rigid transform ``T_21`` of each radar pair and its confidence come from the VIO trajectory the
labeler used, read from the log's label shard (``visc label LOG`` runs the odometry pipeline;
only the shard's pose labels are taken, none of its flow or mask labels). The static/dynamic
label of each radar point is its Doppler consistency with that ego-motion, counted only where
the depth sensor saw a surface near the point (within :data:`DEPTH_RADIUS_M` of a frame-1
depth point, in the camera's view); elsewhere the point's label is untrusted. There are no
dynamic-flow or optical-flow targets (those need the camera pipeline), so this mode trains
L_self + L_trans + L_seg. In smoke the depth sensor loses most returns and the VIO degrades,
so both halves of this supervision degrade, as in the paper's Table II.

:func:`icp` (trimmed point-to-point ICP between depth clouds) is the earlier stand-in for the
transform, kept for comparison: it drifts along the ground plane (RTE 0.19 m on urban-car
seed 101), which is why the VIO transform replaced it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from shared.geometry import kabsch, se3, se3_inv, static_flow, transform_points
from shared.labels import CAMERA_BLIND, NO_DYNAMIC, LabelPair, LabelShard, read_shard
from shared.truth import TruthError, load_depth
from trainer.data.errors import DataError, DataNotFoundError
from trainer.data.logs import RadarLog

DEPTH_VERSION = "depth-vio-1"
DEPTH_RADIUS_M = 1.0  # a radar point is "seen by the depth sensor" within this of a depth point
MAX_POINTS = 500
ICP_STEPS = 12
TRIM = 0.7  # share of nearest matches kept per ICP step
MIN_MATCHED = 50
DYNAMIC_MPS = 0.5  # Doppler residual above which a radar point is labelled dynamic


def _subsample(points: NDArray[np.floating], rng: np.random.Generator) -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    p = p[np.all(np.isfinite(p), axis=1)]
    if len(p) > MAX_POINTS:
        p = p[np.sort(rng.choice(len(p), MAX_POINTS, replace=False))]
    return p


def icp(
    src: NDArray[np.float64], dst: NDArray[np.float64], init: NDArray[np.float64]
) -> tuple[NDArray[np.float64], int]:
    """Trimmed point-to-point ICP: ``T`` (4, 4) with ``T src ≈ dst``, and the matched count."""
    T = init.copy()
    matched = 0
    if len(src) < MIN_MATCHED or len(dst) < MIN_MATCHED:
        return T, 0
    for _ in range(ICP_STEPS):
        moved = transform_points(T, src)
        d2 = (moved**2).sum(1)[:, None] + (dst**2).sum(1)[None, :] - 2 * moved @ dst.T  # (S, D)
        j = d2.argmin(axis=1)
        best = d2[np.arange(len(src)), j]
        keep = best <= np.quantile(best, TRIM)
        matched = int(keep.sum())
        if matched < MIN_MATCHED:
            break
        R, t = kabsch(src[keep], dst[j[keep]])
        step = se3(R, t)
        if np.allclose(step, T, atol=1e-6):
            T = step
            break
        T = step
    return T, matched


def _seen(xyz: NDArray[np.float64], cloud: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether each radar point has a depth point within :data:`DEPTH_RADIUS_M`."""
    if len(cloud) == 0 or len(xyz) == 0:
        return np.zeros(len(xyz), dtype=bool)
    d2 = (xyz**2).sum(1)[:, None] + (cloud**2).sum(1)[None, :] - 2 * xyz @ cloud.T
    return np.asarray(d2.min(axis=1) <= DEPTH_RADIUS_M**2)


def depth_shard(radar: RadarLog) -> LabelShard:
    """A label shard of the log's radar pairs from its ``.depth.npz`` and the VIO transforms of
    its label shard (see the module doc)."""
    path = radar.files.depth
    if not path.is_file():
        raise DataNotFoundError(f"{path}: no depth-sensor file beside {radar.files.mcap}")
    labels = radar.files.labels
    if not labels.is_file():
        raise DataNotFoundError(
            f"{labels}: depth supervision takes its VIO transforms from the label shard; "
            f"run `visc label {radar.files.mcap}`"
        )
    vio = {(p.t1_ns, p.t2_ns): p for p in read_shard(labels).pairs()}
    try:
        depth = load_depth(path)
    except TruthError as err:
        raise DataError(f"{path}: unusable depth file: {err}") from err
    cal = radar.calibration
    T_radar_depth = se3_inv(cal.T_body_radar) @ np.asarray(depth["T_body_depth"], np.float64)
    stamps, off = depth["depth_t_ns"], depth["depth_offsets"]
    if len(stamps) < 1:
        raise DataError(f"{path}: no depth frames")
    rng = np.random.default_rng(0)
    pairs = []
    for k in range(len(radar.clouds) - 1):
        t1, t2 = int(radar.t_ns[k]), int(radar.t_ns[k + 1])
        label = vio.get((t1, t2))
        if label is None:
            continue  # the labeler left this pair out (e.g. a radar gap)
        a = int(np.abs(stamps - t1).argmin())
        cloud = transform_points(
            T_radar_depth, _subsample(depth["depth_points"][off[a] : off[a + 1]], rng)
        )
        dt = (t2 - t1) * 1e-9
        pc1, pc2 = radar.clouds[k], radar.clouds[k + 1]
        T_21 = np.asarray(label.T_21, np.float64)
        xyz = pc1[:, :3].astype(np.float64)
        v = -(T_21[:3, :3].T @ T_21[:3, 3]) / dt  # radar velocity in frame 1
        unit = xyz / np.maximum(np.linalg.norm(xyz, axis=1, keepdims=True), 1e-6)
        seen = _seen(xyz, cloud)
        dynamic = (np.abs(pc1[:, 3] + unit @ v) > DYNAMIC_MPS) & seen
        n = len(pc1)
        flags = int(CAMERA_BLIND) | (0 if dynamic.any() else int(NO_DYNAMIC))
        pairs.append(
            LabelPair(
                t1_ns=t1,
                t2_ns=t2,
                pc1=pc1,
                pc2=pc2,
                T_21=T_21,
                K=np.asarray(depth["depth_K"], np.float64),
                T_cam_radar=cal.T_camera_radar,
                confidence=float(label.confidence),
                flags=flags,
                static_flow=static_flow(T_21, xyz).astype(np.float32),
                dynamic=dynamic,
                dynamic_valid=seen,
                dynamic_flow=np.full((n, 3), np.nan, np.float32),
                dynamic_flow_valid=np.zeros(n, dtype=bool),
                optical_flow=np.full((n, 2), np.nan, np.float32),
                optical_flow_valid=np.zeros(n, dtype=bool),
                point_confidence=np.ones(n, dtype=np.float32),
            )
        )
    if not pairs:
        raise DataError(f"{labels}: no pair of the shard matches the radar frames of the log")
    return LabelShard.from_pairs(
        pairs,
        labeler_version=DEPTH_VERSION,
        config_hash="depth-vio",
        log_id=radar.files.log,
        vehicle_id=radar.files.vehicle,
    )
