"""One simulated drive: world, sensors, the MCAP log and its ground-truth side files.

Everything random comes from one :class:`numpy.random.SeedSequence` of ``(seed, vehicle)``,
split into independent streams (world, IMU, camera, radar, depth, timing), so the same
configuration always writes the same bytes. Messages are written in stamp order: IMU samples up
to each camera or radar stamp, then that frame.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shared.ids import log_id, vehicle_id
from shared.logs import (
    BODY_FRAME,
    CAMERA_FRAME,
    RADAR_FRAME,
    CameraInfo,
    ImuSeries,
    LogWriter,
    StaticTransform,
)
from shared.truth import write_npz
from sim.actors import ActorTimeline, radar_half_fov, radar_model, sensor_track
from sim.camera import ViewAt, capture, render_camera
from sim.config import CAR_SCENARIOS, SimConfig
from sim.depth import depth_points
from sim.imu import sample_imu
from sim.radar import RadarPose
from sim.recorder import TruthRecorder
from sim.renderer import Renderer
from sim.scene import Scene
from sim.timing import Timeline, timeline
from sim.world import build_scene

Progress = Callable[[float], None]
CAMERA_PHASE_S, RADAR_PHASE_S = 0.002, 0.013  # first captures after the log starts


@dataclass(frozen=True)
class DriveResult:
    """What :func:`simulate_drive` wrote."""

    vehicle: str
    log: str
    mcap: Path
    truth: Path
    depth: Path | None
    seconds: float
    imu_samples: int
    images: int
    radar_frames: int
    radar_points: int
    mcap_bytes: int

    def as_dict(self) -> dict[str, object]:
        """JSON-ready summary."""
        return {k: (str(v) if isinstance(v, Path) else v) for k, v in self.__dict__.items()}


def names(config: SimConfig) -> tuple[str, str]:
    """Vehicle and log ids of a drive, e.g. ``sim-car-000`` and ``urban-car-s7-000``."""
    kind = "car" if config.scenario in CAR_SCENARIOS else "drone"
    return (
        vehicle_id(f"sim-{kind}-{config.vehicle_index:03d}"),
        log_id(f"{config.scenario}-s{config.seed}-{config.vehicle_index:03d}"),
    )


def timelines(config: SimConfig, rng: np.random.Generator) -> tuple[Timeline, Timeline, Timeline]:
    """IMU, camera and radar captures; the radar gets one extra, the last frame's "next"."""
    c, tm = config, config.timing
    imu = timeline(c.imu.rate_hz, c.seconds, tm.imu_jitter_ns, rng, start_ns=tm.start_ns)
    cam = timeline(
        c.camera.rate_hz,
        c.seconds,
        tm.camera_jitter_ns,
        rng,
        start_ns=tm.start_ns,
        phase_s=CAMERA_PHASE_S,
        offset_ns=tm.camera_time_offset_ns,
    )
    radar = timeline(
        c.radar.rate_hz,
        c.seconds,
        tm.radar_jitter_ns,
        rng,
        start_ns=tm.start_ns,
        phase_s=RADAR_PHASE_S,
        offset_ns=tm.radar_time_offset_ns,
        extra=1,
    )
    return imu, cam, radar


def simulate_drive(
    config: SimConfig, out_dir: Path, progress: Progress | None = None, threads: int = 0
) -> DriveResult:
    """Simulate ``config`` into ``out_dir/<vehicle>/<log>.{mcap,gt.npz,depth.npz}``.

    ``progress`` is called with the share of frames done; ``threads`` is llvmpipe's worker
    thread count (0: render in this thread, one core).
    """
    vehicle, log = names(config)
    folder = Path(out_dir) / vehicle
    folder.mkdir(parents=True, exist_ok=True)
    streams = np.random.SeedSequence([config.seed, config.vehicle_index]).spawn(6)
    rng = [np.random.default_rng(s) for s in streams]  # world, imu, camera, radar, depth, time
    scene = build_scene(config, rng[0])
    imu_tl, cam_tl, radar_tl = timelines(config, rng[5])
    rig = config.resolved_rig
    T_bc, T_br = rig.camera.transform(optical=True), rig.radar.transform()
    imu = sample_imu(scene.ego, imu_tl.capture_s, config.imu, rng[1])
    cam_actors = ActorTimeline(scene, cam_tl.capture_s)
    radar_actors = ActorTimeline(scene, radar_tl.capture_s)
    cam_poses = scene.ego.poses(cam_tl.capture_s) @ T_bc
    radar_poses, radar_vel = sensor_track(scene.ego, T_br, radar_tl.capture_s)
    cam_seeds = rng[2].integers(0, 2**32, len(cam_tl))
    model = radar_model(scene, config)
    target_lut = np.array([False] + [b.target for b in scene.bodies])
    events = sorted(
        [(int(s), 0, k) for k, s in enumerate(cam_tl.stamp_ns)]
        + [(int(s), 1, k) for k, s in enumerate(radar_tl.stamp_ns[:-1])]
    )
    series = ImuSeries(imu_tl.stamp_ns, imu.accel, imu.gyro)
    c = config
    K = c.camera.intrinsics()
    truth = TruthRecorder()
    mcap = folder / f"{log}.mcap"
    metadata = {
        "source": "visc-sim",
        "scenario": c.scenario,
        "seed": str(c.seed),
        "vehicle_index": str(c.vehicle_index),
    }
    written = points = 0
    D = np.asarray(c.camera.distortion, np.float64)
    rolling = c.camera.readout_s > 0 or c.camera.exposure_s > 0
    size = (c.camera.width, c.camera.height)
    with (
        Renderer(scene, size, c.radar.pass_size, threads, c.camera.sparse_texture) as gl,
        LogWriter(mcap, metadata=metadata) as out,
    ):
        out.write_tf_static(
            min(c.timing.start_ns, events[0][0]),  # first, even before an early radar stamp
            [
                StaticTransform(BODY_FRAME, CAMERA_FRAME, T_bc),
                StaticTransform(BODY_FRAME, RADAR_FRAME, T_br),
            ],
        )
        for i, (stamp, sensor, k) in enumerate(events):
            upto = int(np.searchsorted(series.t_ns, stamp, side="right"))
            if upto > written:
                out.write_imu_batch(_slice(series, written, upto))
                written = upto
            if sensor == 0:
                moving = np.zeros(len(target_lut), dtype=bool)
                moving[cam_actors.moving_at(k)] = True
                frame = capture(
                    gl,
                    cam_poses[k],
                    c.camera,
                    c.smoke,
                    cam_actors.poses_at(k),
                    moving,
                    target_lut,
                    seed=int(cam_seeds[k]),
                    t=float(cam_tl.capture_s[k]),
                    with_depth=c.depth.enabled and k % c.depth.every_nth_frame == 0,
                    view_at=_view_at(scene, T_bc, float(cam_tl.capture_s[k])) if rolling else None,
                )
                out.write_camera_info(stamp, CameraInfo(stamp, *size, K, D))
                out.write_image(stamp, frame.jpeg)
                truth.camera(frame.dynamic_mask, frame.visible_targets)
                if frame.image.depth_buffer is not None:
                    cloud = depth_points(
                        frame.image.depth_buffer, render_camera(c.camera), c.depth, c.smoke, rng[4]
                    )
                    truth.depth(stamp, cloud)
            else:
                view = gl.radar(
                    radar_poses[k], radar_half_fov(c), c.radar.max_range_m, radar_actors.poses_at(k)
                )
                pose = RadarPose(radar_poses[k], radar_poses[k + 1], radar_vel[k])
                scan = model.scan(view, pose, radar_actors.states(k), rng[3])
                out.write_radar(stamp, scan.points)
                truth.radar(k, scan)
                points += len(scan.points)
            if progress is not None and (i % 10 == 0 or i == len(events) - 1):
                progress((i + 1) / len(events))
        if written < len(series):
            out.write_imu_batch(_slice(series, written, len(series)))
    truth_path = folder / f"{log}.gt.npz"
    arrays = truth.truth_arrays(
        c, scene, imu, (imu_tl, cam_tl, radar_tl), cam_poses, radar_poses, (T_bc, T_br)
    )
    write_npz(truth_path, arrays)
    depth_path = folder / f"{log}.depth.npz" if c.depth.enabled else None
    if depth_path is not None:
        write_npz(depth_path, truth.depth_arrays(c, T_bc))
    return DriveResult(
        vehicle,
        log,
        mcap,
        truth_path,
        depth_path,
        c.seconds,
        len(imu_tl),
        len(cam_tl),
        len(radar_tl) - 1,
        points,
        mcap.stat().st_size,
    )


def _view_at(scene: Scene, T_body_cam: np.ndarray, t: float) -> ViewAt:
    """Camera and actor poses ``dt`` after capture time ``t`` (rolling shutter, blur)."""

    def view(dt: float) -> tuple[np.ndarray, dict[int, np.ndarray]]:
        times = np.array([t + dt])
        return scene.ego.poses(times)[0] @ T_body_cam, ActorTimeline(scene, times).poses_at(0)

    return view


def _slice(series: ImuSeries, lo: int, hi: int) -> ImuSeries:
    return ImuSeries(series.t_ns[lo:hi], series.accel[lo:hi], series.gyro[lo:hi])
