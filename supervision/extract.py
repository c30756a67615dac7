"""``label_log``: one drive log and its trajectory → the pseudo-label shard (paper §III-C).

Per consecutive pair of radar frames: the rigid transform ``T_21`` and every point's static flow
(from the trajectory and the body→radar extrinsic); a dynamic mask (Doppler consistency with ego
motion, optical-flow consistency, an optional segmenter, confirmed by spatial clusters); the 3D
flow of dynamic points (optical flow + radial velocity + range, robust per cluster); optical-flow
targets for ``L_opt``; confidences and flags (camera_blind, no_dynamic, radar_gap).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from shared.geometry import se3_inv, transform_points
from shared.labels import CAMERA_BLIND, NO_DYNAMIC, RADAR_GAP, LabelPair, LabelShard
from shared.logs import DriveLog, read_log
from supervision import motion
from supervision.config import LABELER_VERSION, SupervisionConfig
from supervision.dynamic import (
    PairGeometry,
    cluster_robust,
    displacement_confidence,
    doppler_cluster_solve,
    flow_from_displacement,
    radial_displacement,
    solve_displacement,
    with_own_radial,
)
from supervision.errors import NoRadarError, SupervisionError, TrajectoryDivergedError
from supervision.optical import DenseFlow, dense_flow, finest_factor, in_image, project
from supervision.rigid import pair_transform, radar_poses, radar_velocities, rigid_flow
from supervision.segmenter import Segmenter
from supervision.sources import Camera, Images, Rig, clean_points, rig_of
from supervision.tracking import tracked_pairs
from supervision.trajectory import Trajectory, odometry_trajectory

CLUSTER_FILL_CONFIDENCE = 0.5
NO_FLOW_CONFIDENCE = 0.3
RADIAL_ONLY_CONFIDENCE = 0.3


def label_log(
    log_path: Path | str,
    trajectory: Trajectory | None = None,
    config: SupervisionConfig | None = None,
    *,
    segmenter: Segmenter | None = None,
    log: DriveLog | None = None,
    log_id: str | None = None,
    vehicle_id: str | None = None,
) -> LabelShard:
    """Label every consecutive radar frame pair of a log that the trajectory covers.

    Args:
        log_path: the drive log (.mcap).
        trajectory: body poses; None runs the odometry pipeline on the log (VIO, or fused).
        config: extraction settings (defaults when None).
        segmenter: an image segmenter added to the dynamic mask (its name enters the hash).
        log: the log already read (then ``log_path`` only names it).
        log_id: the shard's log id (default: the file name without ``.mcap``).
        vehicle_id: the shard's vehicle id (default: the log's folder name).

    Raises:
        NoRadarError: fewer than two radar frames.
        SupervisionError: no radar extrinsic, or no pair inside the trajectory.
        TrajectoryDivergedError: the trajectory moves faster than any vehicle (diverged).
        LogError: the log cannot be read.
    """
    config = config or SupervisionConfig()
    log = log if log is not None else read_log(log_path)
    if len(log.radar) < 2:
        raise NoRadarError(f"{log_path}: {len(log.radar)} radar frames; labels need at least 2")
    traj = trajectory if trajectory is not None else odometry_trajectory(log)
    _check_diverged(traj, log_path)
    rig = rig_of(log)
    radar_t = np.array([f.t_ns for f in log.radar], np.int64)
    inside = (radar_t >= traj.t_ns[0]) & (radar_t <= traj.t_ns[-1])
    ks = [k for k in range(len(radar_t) - 1) if inside[k] and inside[k + 1]]
    if not ks:
        raise SupervisionError(
            f"{log_path}: no radar frame pair inside the trajectory {traj.source}"
        )
    median_dt = float(np.median(np.diff(radar_t)))
    conf = traj.confidence_at(radar_t)
    images = Images(log, config.texture_gradient_min, config.texture_window_px)
    poses = _poses(traj, rig, radar_t)
    pairs = [
        _label_pair(log, rig, images, poses, k, median_dt, conf, config, segmenter) for k in ks
    ]
    if config.track.enabled:  # movers the camera misses: velocities fitted over frames
        at = np.array(ks)
        T_w_r, v = poses.T_w_r, poses.v_radar
        pairs = tracked_pairs(
            pairs, T_w_r[at], T_w_r[at + 1], v[at], config.track, config.cluster_radius_m
        )
    tag = config.config_hash() + (f"-{segmenter.name}" if segmenter is not None else "")
    path = Path(log_path)
    return LabelShard.from_pairs(
        pairs,
        labeler_version=LABELER_VERSION,
        config_hash=tag,
        log_id=log_id or path.name.removesuffix(".mcap"),
        vehicle_id=vehicle_id or path.parent.name or "unknown",
    )


@dataclass(frozen=True, eq=False)
class _Poses:
    """What every pair reads from the trajectory, interpolated once per log: the radar poses
    (R, 4, 4) and velocities (R, 3, own frame) at the radar stamps, and the camera poses
    (C, 4, 4) at the image stamps (empty without a camera)."""

    T_w_r: np.ndarray
    v_radar: np.ndarray
    T_w_c: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))


def _poses(traj: Trajectory, rig: Rig, radar_t: np.ndarray) -> _Poses:
    t, T = traj.t_ns, traj.T_world_body
    T_w_r = radar_poses(t, T, radar_t, rig.T_body_radar)
    v_radar = radar_velocities(t, T, radar_t, rig.T_body_radar)
    if rig.camera is None:
        return _Poses(T_w_r, v_radar)
    return _Poses(T_w_r, v_radar, radar_poses(t, T, rig.camera.t_ns, rig.camera.T_body_camera))


def _check_diverged(traj: Trajectory, log_path: Path | str) -> None:
    """Raise :class:`TrajectoryDivergedError` before extraction where ``traj`` ran away."""
    from odometry.vio import DivergedError, check_divergence

    try:
        source = f"{log_path} (trajectory {traj.source})"
        check_divergence(traj.t_ns, traj.T_world_body[:, :3, 3], None, source)
    except DivergedError as err:
        raise TrajectoryDivergedError(str(err)) from err


def _nearest_image(camera: Camera, t_ns: int, max_gap_s: float) -> int | None:
    k = int(np.argmin(np.abs(camera.t_ns - t_ns)))
    return k if abs(int(camera.t_ns[k]) - t_ns) <= max_gap_s * 1e9 else None


def _label_pair(
    log: DriveLog,
    rig: Rig,
    images: Images,
    poses: _Poses,
    k: int,
    median_dt: float,
    conf: np.ndarray,
    config: SupervisionConfig,
    segmenter: Segmenter | None,
) -> LabelPair:
    f1, f2 = log.radar[k], log.radar[k + 1]
    pc1, pc2 = clean_points(f1), clean_points(f2)
    xyz, v_r = pc1[:, :3].astype(np.float64), pc1[:, 3].astype(np.float64)
    n = len(pc1)
    T_w_r = poses.T_w_r
    T_21 = pair_transform(T_w_r[k], T_w_r[k + 1])
    flags = 0
    gap = (f2.t_ns - f1.t_ns) > config.gap_factor * median_dt
    if gap:
        flags |= int(RADAR_GAP)
    v_radar = poses.v_radar[k]
    residual = motion.doppler_residual(xyz, v_r, v_radar)
    tau = motion.robust_threshold(
        residual, config.doppler_k, config.doppler_floor_mps, config.doppler_cap_mps
    )
    candidate = np.abs(residual) > tau

    view = _camera_view(rig, images, poses, k, f1.t_ns, f2.t_ns, config)
    optical = np.full((n, 2), np.nan)
    optical_ok = np.zeros(n, bool)
    if view is None:
        flags |= int(CAMERA_BLIND)
    else:
        geom, flow = view
        uv1, uv2 = _static_pixels(geom, xyz)
        optical, optical_ok = flow.sample(uv1, refine=_far(xyz, config))
        predicted = uv2 - uv1
        err = np.linalg.norm(optical - predicted, axis=1)
        limit = config.optical_floor_px + config.optical_rel * np.linalg.norm(predicted, axis=1)
        candidate |= optical_ok & (err > limit)
        if segmenter is not None:
            candidate |= _segment_hits(segmenter, images, rig, geom, xyz, k)

    dynamic = motion.confirm(candidate, xyz, config.cluster_radius_m, config.cluster_min_points)
    dynamic_valid = ~(candidate & ~dynamic)
    dyn_flow = np.full((n, 3), np.nan)
    opt_target = np.full((n, 2), np.nan)
    opt_valid = np.zeros(n, bool)
    point_conf = np.where(dynamic_valid, 1.0, 0.0)
    if dynamic.any() and (view is not None or config.blind_doppler_flow):
        geom = view[0] if view is not None else _radar_geometry(T_w_r, k, f1.t_ns, f2.t_ns, v_radar)
        idx = np.flatnonzero(dynamic)
        D = np.full((len(idx), 3), np.nan)
        sigma = np.full(len(idx), np.inf)
        solvable = optical_ok[idx]
        if solvable.any():
            s = idx[solvable]
            D[solvable], sigma[solvable] = solve_displacement(
                geom, xyz[s], v_r[s], optical[s], config.flow_sigma_px, config.vr_sigma_mps
            )
        labels = motion.radius_clusters(xyz[idx], config.cluster_radius_m)
        D, own = cluster_robust(D, labels, config.cluster_outlier_m)
        optical_target = own & solvable  # the camera's own consistent flow: L_opt targets
        if config.doppler_cluster_first:  # well-conditioned v_r solves win over the camera's
            R, solved = doppler_cluster_solve(
                geom, xyz[idx], v_r[idx], labels, config.vr_sigma_mps,
                config.doppler_cluster_max_sigma_m,
                max_residual_mps=config.doppler_cluster_max_residual_mps,
            )  # fmt: skip
            D[solved] = R[solved]
            own[solved] = False
        radial = ~np.isfinite(D).all(axis=1)
        if config.radial_only_flow and radial.any():  # unseen by the camera: v_r alone
            if config.doppler_cluster_flow:
                R, _ = doppler_cluster_solve(
                    geom,
                    xyz[idx[radial]],
                    v_r[idx[radial]],
                    labels[radial],
                    config.vr_sigma_mps,
                    config.doppler_cluster_max_sigma_m,
                    max_residual_mps=config.doppler_cluster_max_residual_mps,
                )
                D[radial] = with_own_radial(geom, xyz[idx[radial]], v_r[idx[radial]], R)
            else:
                R = radial_displacement(geom, xyz[idx[radial]], v_r[idx[radial]])
                D[radial], _ = cluster_robust(R, labels[radial], config.cluster_outlier_m)
        ok = np.isfinite(D).all(axis=1)
        fill = ok & ~own & ~radial
        if config.own_radial_fill and fill.any():
            D[fill] = with_own_radial(geom, xyz[idx[fill]], v_r[idx[fill]], D[fill])
        dyn_flow[idx[ok]] = flow_from_displacement(geom, xyz[idx[ok]], D[ok])
        c = np.where(own, displacement_confidence(sigma), CLUSTER_FILL_CONFIDENCE)
        c = np.where(radial, RADIAL_ONLY_CONFIDENCE, c)
        point_conf[idx] = np.where(ok, c, NO_FLOW_CONFIDENCE)
        scale = (f2.t_ns - f1.t_ns) / max(geom.tc2_ns - geom.tc1_ns, 1)
        keep = idx[optical_target]
        opt_target[keep] = optical[keep] * scale
        opt_valid[keep] = True
    elif dynamic.any():  # blind, and told not to use the radial velocities alone
        point_conf[dynamic] = NO_FLOW_CONFIDENCE
    if not dynamic.any():
        flags |= int(NO_DYNAMIC)
    dyn_valid = np.isfinite(dyn_flow).all(axis=1)
    pair_conf = float(min(conf[k], conf[k + 1])) * (0.5 if gap else 1.0)
    K = rig.camera.K if rig.camera is not None else np.eye(3)
    return LabelPair(
        t1_ns=f1.t_ns,
        t2_ns=f2.t_ns,
        pc1=pc1,
        pc2=pc2,
        T_21=T_21,
        K=np.asarray(K, np.float64),
        T_cam_radar=rig.T_cam_radar,
        confidence=float(np.clip(pair_conf, 0.0, 1.0)),
        flags=flags,
        static_flow=rigid_flow(T_21, xyz),
        dynamic=dynamic,
        dynamic_valid=dynamic_valid,
        dynamic_flow=dyn_flow.astype(np.float32),
        dynamic_flow_valid=dyn_valid,
        optical_flow=opt_target.astype(np.float32),
        optical_flow_valid=opt_valid,
        point_confidence=np.clip(point_conf, 0.0, 1.0).astype(np.float32),
    )


def _camera_view(
    rig: Rig,
    images: Images,
    poses: _Poses,
    k: int,
    t1: int,
    t2: int,
    config: SupervisionConfig,
) -> tuple[PairGeometry, DenseFlow] | None:
    """The pair's geometry and dense flow, or None when no two distinct images serve it."""
    cam = rig.camera
    if cam is None:
        return None
    i1 = _nearest_image(cam, t1, config.max_camera_gap_s)
    i2 = _nearest_image(cam, t2, config.max_camera_gap_s)
    if i1 is None or i2 is None or i1 == i2:
        return None
    g1, g2 = images.gray(i1), images.gray(i2)
    if g1 is None or g2 is None or g1.shape != g2.shape:
        return None
    tex1, tex2 = images.texture(i1), images.texture(i2)
    share1, share2 = images.textured_share(i1), images.textured_share(i2)
    if tex1 is None or tex2 is None or share1 is None or share2 is None:
        return None
    if min(share1, share2) < config.min_textured_share:
        return None  # blinded (smoke, glare): no optical evidence, rigid and Doppler only
    T_w_r, T_w_c = poses.T_w_r, poses.T_w_c
    geom = PairGeometry(
        T_w_r[k], T_w_r[k + 1], T_w_c[i1], T_w_c[i2], np.asarray(cam.K, np.float64),
        t1, t2, int(cam.t_ns[i1]), int(cam.t_ns[i2]), poses.v_radar[k],
    )  # fmt: skip
    preset, finest = config.flow_preset, config.flow_finest_scale
    factor = finest_factor(g1.shape, preset, finest)
    s1, s2 = images.shrunk(i1, factor), images.shrunk(i2, factor)
    if s1 is None or s2 is None:
        return None
    size = None if factor == 1 else (g1.shape[1], g1.shape[0])
    flow = dense_flow(s1, s2, config.fb_max_px, preset, finest, image_size=size)
    refine = config.flow_refine_win_px
    full = None if refine is None else (g1, g2)  # Lucas-Kanade at the samples, full size
    return geom, replace(flow, texture1=tex1, texture2=tex2, images=full, refine_win_px=refine)


def _far(xyz: np.ndarray, config: SupervisionConfig) -> np.ndarray:
    """(N,) the points far enough for the optical flow's refinement (small in the image)."""
    return np.linalg.norm(xyz, axis=1) >= config.flow_refine_min_range_m


def _radar_geometry(
    T_w_r: np.ndarray, k: int, t1: int, t2: int, v_radar: np.ndarray
) -> PairGeometry:
    """A pair's geometry without a camera (only the radial-velocity solvers use it)."""
    return PairGeometry(
        T_w_r[k], T_w_r[k + 1], T_w_r[k], T_w_r[k + 1], np.eye(3), t1, t2, t1, t2, v_radar
    )


def _static_pixels(geom: PairGeometry, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels of the points in both images if they were static."""
    X = transform_points(geom.T_w_r1, xyz)
    uv1, _ = project(geom.K, se3_inv(geom.T_w_c1), X)
    uv2, _ = project(geom.K, se3_inv(geom.T_w_c2), X)
    return uv1, uv2


def _segment_hits(
    segmenter: Segmenter, images: Images, rig: Rig, geom: PairGeometry, xyz: np.ndarray, k: int
) -> np.ndarray:
    """Points that project onto the segmenter's mask of image 1."""
    cam = rig.camera
    hits = np.zeros(len(xyz), bool)
    if cam is None:
        return hits
    i1 = int(np.argmin(np.abs(cam.t_ns - geom.tc1_ns)))
    gray = images.gray(i1)
    mask = segmenter.mask(geom.tc1_ns, gray if gray is not None else np.zeros((1, 1), np.uint8))
    if mask is None:
        return hits
    uv, z = project(geom.K, se3_inv(geom.T_w_c1), transform_points(geom.T_w_r1, xyz))
    h, w = mask.shape
    ok = in_image(uv, z, w, h)
    ij = np.round(uv[ok]).astype(np.int64)
    ij[:, 0] = np.clip(ij[:, 0], 0, w - 1)
    ij[:, 1] = np.clip(ij[:, 1], 0, h - 1)
    hits[np.flatnonzero(ok)] = mask[ij[:, 1], ij[:, 0]]
    return hits
