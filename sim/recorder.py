"""Collects the ground truth while a drive runs and lays it out as the side files' arrays."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared.geometry import rot_to_quat
from shared.truth import SCHEMA_VERSION
from sim.camera import distorted, render_camera
from sim.config import SimConfig
from sim.imu import ImuSamples
from sim.radar import RadarScan
from sim.scene import Scene
from sim.timing import Timeline

FloatArray = np.ndarray  # float64


def _offsets(sizes: list[int]) -> NDArray[np.int64]:
    return np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)


class TruthRecorder:
    """Per-frame truth in memory (dynamic masks packed 8 pixels per byte)."""

    def __init__(self) -> None:
        self.scans: dict[int, RadarScan] = {}
        self.masks: list[NDArray[np.uint8]] = []
        self.visible: list[NDArray[np.int32]] = []
        self.depth_t: list[int] = []
        self.depth_pts: list[NDArray[np.float32]] = []

    def camera(self, mask: NDArray[np.bool_], visible: NDArray[np.int32]) -> None:
        """One camera frame's dynamic mask and visible targets."""
        self.masks.append(np.packbits(mask, axis=-1))
        self.visible.append(visible)

    def radar(self, k: int, scan: RadarScan) -> None:
        """Radar frame ``k``."""
        self.scans[k] = scan

    def depth(self, stamp: int, points: NDArray[np.float32]) -> None:
        """One depth-sensor cloud."""
        self.depth_t.append(stamp)
        self.depth_pts.append(points)

    def _radar_arrays(self) -> dict[str, Any]:
        frames = [self.scans[k] for k in sorted(self.scans)]

        def cat(attr: str, dtype: type, tail: tuple[int, ...]) -> NDArray[Any]:
            if not frames:
                return np.zeros((0, *tail), dtype)
            return np.concatenate([getattr(s, attr) for s in frames]).astype(dtype)

        return {
            "radar_offsets": _offsets([len(s.points) for s in frames]),
            "radar_points": cat("points", np.float32, (5,)),
            "radar_flow": cat("flow", np.float32, (3,)),
            "radar_instance": cat("instance", np.int32, ()),
            "radar_dynamic": cat("dynamic", np.bool_, ()),
            "radar_kind": cat("kind", np.uint8, ()),
        }

    def truth_arrays(
        self,
        config: SimConfig,
        scene: Scene,
        imu: ImuSamples,
        timelines: tuple[Timeline, Timeline, Timeline],
        camera_poses: FloatArray,
        radar_poses: FloatArray,
        extrinsics: tuple[FloatArray, FloatArray],
    ) -> dict[str, Any]:
        """Every key of the ``.gt.npz`` (documented in docs/simulator.md)."""
        c, (imu_tl, cam_tl, radar_tl) = config, timelines
        state = scene.ego.state(imu_tl.capture_s)
        w, h = c.camera.width, c.camera.height
        masks = np.stack(self.masks) if self.masks else np.zeros((0, h, (w + 7) // 8), np.uint8)
        visible = np.concatenate(self.visible) if self.visible else np.zeros(0)
        return {
            "schema_version": np.array([SCHEMA_VERSION], dtype=np.int64),
            "scenario": np.array(c.scenario),
            "seed": np.array(c.seed, dtype=np.int64),
            "vehicle_index": np.array(c.vehicle_index, dtype=np.int64),
            "start_ns": np.array(c.timing.start_ns, dtype=np.int64),
            "seconds": np.array(c.seconds),
            "dynamic_share": np.array(c.dynamic_share),
            "smoke_density": np.array(c.smoke.density),
            "radar_time_offset_ns": np.array(c.timing.radar_time_offset_ns, dtype=np.int64),
            "body_t_ns": imu_tl.stamp_ns,
            "body_position": state.position,
            "body_quaternion": rot_to_quat(state.rotation),
            "body_velocity": state.velocity,
            "body_omega": state.omega_body,
            "imu_accel_bias": imu.accel_bias.astype(np.float32),
            "imu_gyro_bias": imu.gyro_bias.astype(np.float32),
            "imu_accel_scale": imu.accel_scale,
            "imu_gyro_scale": imu.gyro_scale,
            "imu_rate_hz": np.array(float(c.imu.rate_hz)),
            "imu_gravity": np.array(c.imu.gravity),
            "imu_accel_noise_density": np.array(c.imu.accel_noise_density),
            "imu_gyro_noise_density": np.array(c.imu.gyro_noise_density),
            "imu_accel_bias_random_walk": np.array(c.imu.accel_bias_random_walk),
            "imu_gyro_bias_random_walk": np.array(c.imu.gyro_bias_random_walk),
            "T_body_camera": extrinsics[0],
            "T_body_radar": extrinsics[1],
            "camera_K": c.camera.intrinsics(),
            "camera_size": np.array([w, h], dtype=np.int64),
            "radar_t_ns": radar_tl.stamp_ns[:-1],
            "radar_capture_t_ns": radar_tl.start_ns + radar_tl.capture_ns[:-1],
            "radar_next_capture_t_ns": radar_tl.start_ns + radar_tl.capture_ns[1:],
            "radar_pose": radar_poses[:-1],
            **self._radar_arrays(),
            "camera_t_ns": cam_tl.stamp_ns,
            "camera_pose": camera_poses,
            "camera_dynamic_mask": masks,
            "camera_visible_offsets": _offsets([len(v) for v in self.visible]),
            "camera_visible_ids": visible.astype(np.int32),
            "instance_id": np.arange(1, len(scene.bodies) + 1, dtype=np.int32),
            "instance_kind": np.array([b.kind for b in scene.bodies]),
            "instance_moving": np.array([b.moving for b in scene.bodies]),
            "instance_target": np.array([b.target for b in scene.bodies]),
            **_trait_arrays(c, cam_tl),
        }

    def depth_arrays(self, config: SimConfig, T_body_camera: FloatArray) -> dict[str, Any]:
        """Every key of the ``.depth.npz``."""
        pts = np.concatenate(self.depth_pts) if self.depth_pts else np.zeros((0, 3))
        return {
            "schema_version": np.array([SCHEMA_VERSION], dtype=np.int64),
            "depth_t_ns": np.array(self.depth_t, dtype=np.int64),
            "depth_offsets": _offsets([len(p) for p in self.depth_pts]),
            "depth_points": pts.astype(np.float16),
            "T_body_depth": T_body_camera,
            "depth_K": render_camera(config.camera).intrinsics(),
            "depth_max_range_m": np.array(config.depth.max_range_m),
        }


def _trait_arrays(config: SimConfig, camera: Timeline) -> dict[str, Any]:
    """Truth of the opt-in camera traits, written only when one is on (so a drive without
    them keeps its bytes): the camera's stamp offset and true capture times, the lens
    distortion, the rolling shutter's readout and the exposure."""
    cam, out = config.camera, {}
    if config.timing.camera_time_offset_ns:
        out["camera_time_offset_ns"] = np.array(config.timing.camera_time_offset_ns, np.int64)
        out["camera_capture_t_ns"] = camera.start_ns + camera.capture_ns
    if distorted(cam):
        out["camera_D"] = np.asarray(cam.distortion, np.float64)
    if cam.readout_s > 0:
        out["camera_readout_s"] = np.array(cam.readout_s)
    if cam.exposure_s > 0:
        out["camera_exposure_s"] = np.array(cam.exposure_s)
    return out
