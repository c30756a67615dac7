"""What the radar gives the odometry: Doppler body velocities and image masks of moving objects.

For each scan the RANSAC ego-velocity (:mod:`ego_velocity`) becomes a body-frame
:class:`~odometry.vio.VelocityMeasurement` (``v_body = R_br v_radar − ω × t_br``, the lever arm
taken with the gyro rate at the scan time), and the points it flags as moving are projected
into the camera to mask the features on moving objects.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from ego_velocity import EgoVelocity, estimate_ego_velocity
from odometry.vio import VelocityMeasurement
from shared.geometry import se3_inv, transform_points
from shared.logs import Calibration, ImuSeries, RadarFrame

_OBJECT_HALF_SIZE_M = 1.0  # mask radius of a moving point: a person/car half-width at its depth
_MIN_MASK_RADIUS_PX = 12
_NEIGHBOURS = 3  # scans each side that a scan's ego-velocity is checked against


@dataclass(frozen=True)
class RadarEvidence:
    """Per radar scan: the ego-velocity (None when undetermined) and the scan."""

    frames: tuple[RadarFrame, ...]
    ego: tuple[EgoVelocity | None, ...]
    velocities: tuple[VelocityMeasurement, ...]

    @cached_property
    def _times(self) -> np.ndarray:
        """(S,) the scans' stamps (gathered once, not for every image)."""
        return np.array([f.t_ns for f in self.frames])

    def dynamic_mask(
        self, t_ns: int, calibration: Calibration, max_dt_ns: int = 60_000_000
    ) -> np.ndarray | None:
        """(H, W) bool mask of the moving radar points nearest in time to ``t_ns``, or None."""
        if not self.frames:
            return None
        times = self._times
        k = int(np.argmin(np.abs(times - t_ns)))
        ego = self.ego[k]
        if ego is None or abs(int(times[k]) - t_ns) > max_dt_ns:
            return None
        moving = self.frames[k].xyz[ego.dynamic].astype(np.float64)
        cam = calibration.camera
        mask = np.zeros((cam.height, cam.width), np.uint8)
        if len(moving) == 0:
            return mask.astype(bool)
        T_cam_radar = se3_inv(calibration.T_body_camera) @ calibration.T_body_radar
        pc = transform_points(T_cam_radar, moving)
        front = pc[:, 2] > 0.5
        pc = pc[front]
        uv = pc[:, :2] / pc[:, 2:3] * np.diag(cam.K)[:2] + cam.K[:2, 2]
        radius = np.maximum(cam.K[0, 0] * _OBJECT_HALF_SIZE_M / pc[:, 2], _MIN_MASK_RADIUS_PX)
        for (u, v), r in zip(uv, radius, strict=True):
            if -r <= u < cam.width + r and -r <= v < cam.height + r:
                cv2.circle(mask, (int(u), int(v)), int(r), 1, -1)
        return mask.astype(bool)


def radar_evidence(
    radar: Sequence[RadarFrame],
    imu: ImuSeries,
    calibration: Calibration,
    sigma_floor: float = 0.05,
    elevation_sigma_floor: float = 0.2,
) -> RadarEvidence:
    """Ego-velocity of every scan and the body-velocity measurements it implies.

    ``sigma_floor`` (m/s) is added in quadrature on every axis; the radar's vertical axis gets
    ``elevation_sigma_floor`` instead, because a coarse elevation resolution biases the vertical
    component (cell centroids) beyond what the fit's own spread shows.
    """
    floor = np.diag([sigma_floor**2, sigma_floor**2, elevation_sigma_floor**2])
    R_br = calibration.T_body_radar[:3, :3]
    t_br = calibration.T_body_radar[:3, 3]
    t_imu = (imu.t_ns - imu.t_ns[0]).astype(np.float64) if len(imu) else np.zeros(0)
    egos = _consistent(
        [estimate_ego_velocity(f.points, seed=k) if len(f) else None for k, f in enumerate(radar)],
        radar,
    )
    velocities: list[VelocityMeasurement] = []
    for frame, ego in zip(radar, egos, strict=True):
        if ego is None or len(imu) < 2:
            continue
        t = float(frame.t_ns - imu.t_ns[0])
        omega = np.array([np.interp(t, t_imu, imu.gyro[:, i]) for i in range(3)])
        v_body = R_br @ ego.v_radar - np.cross(omega, t_br)
        cov = R_br @ (ego.covariance + floor) @ R_br.T
        velocities.append(VelocityMeasurement(frame.t_ns, v_body, cov))
    return RadarEvidence(tuple(radar), tuple(egos), tuple(velocities))


def _consistent(
    egos: list[EgoVelocity | None], radar: Sequence[RadarFrame], jump: float = 1.0
) -> list[EgoVelocity | None]:
    """Re-solve scans whose ego-velocity jumps away from their neighbours' median.

    A moving object that fills most of a scan (a passing bus) outvotes the static world; the
    vehicle's own velocity changes little in 0.1 s, so such a scan is solved again with its
    neighbours as the prior, and dropped if it still disagrees.
    """
    out = list(egos)
    v = np.array([e.v_radar if e is not None else np.full(3, np.nan) for e in egos])
    for k, ego in enumerate(egos):
        lo, hi = max(0, k - _NEIGHBOURS), min(len(egos), k + _NEIGHBOURS + 1)
        others = np.delete(v[lo:hi], k - lo, axis=0)
        others = others[np.isfinite(others).all(axis=1)]
        if len(others) < 2:
            continue
        median = np.median(others, axis=0)
        if ego is not None and np.linalg.norm(ego.v_radar - median) <= jump:
            continue
        again = estimate_ego_velocity(radar[k].points, prior=median, seed=k)
        if again is not None and np.linalg.norm(again.v_radar - median) <= jump:
            out[k] = again
        else:
            out[k] = None
    return out
