"""The IMU's own velocity in the VIO's world frame: the reference the radar's offset is found
against (:mod:`odometry.timing.radar`).

The accelerometer, bias-corrected with the VIO's accelerometer bias, rotated into the world with
the VIO's attitude (SLERP between keyframes) and with gravity added back, is integrated over the
log. Its changes over a second or two are the IMU's, on the IMU's clock: unlike the VIO's
velocity they carry no vision-driven drift that follows the vehicle's acceleration. What they do
carry, the VIO's slowly varying tilt and bias errors, the radar estimator profiles out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from odometry.timing.errors import TimeOffsetInputError
from odometry.vio.records import VioTrajectory
from shared.geometry import interpolate_poses
from shared.logs import ImuSeries


@dataclass(frozen=True, eq=False)
class InertialTrack:
    """Integrated IMU quantities at the IMU's samples inside the VIO's span.

    Attributes:
        t0_ns: the VIO's first keyframe; every time below is seconds since it.
        t_s: (n,) IMU sample times.
        velocity: (n, 3) world-frame velocity change since the first sample, m/s.
        rate: (n, 3) bias-corrected angular rate, body frame, rad/s.
        rotation_integral: (n, 3, 3) ``∫ R_wb dt`` since the first sample (for a body-frame
            accelerometer bias error ``b``, the velocity error is ``rotation_integral · b``).
        key_ns, key_poses: the VIO's keyframe stamps and poses, for the attitude between them.
    """

    t0_ns: int
    t_s: np.ndarray
    velocity: np.ndarray
    rate: np.ndarray
    rotation_integral: np.ndarray
    key_ns: np.ndarray
    key_poses: np.ndarray

    def attitude(self, at_s: np.ndarray) -> np.ndarray:
        """(m, 3, 3) ``R_world_body`` at ``at_s`` (held at the ends)."""
        query = self.t0_ns + np.round(np.asarray(at_s, float) * 1e9).astype(np.int64)
        T = interpolate_poses(self.key_ns, self.key_poses, query, out_of_range="clamp")
        return np.asarray(T[..., :3, :3])

    def velocity_at(self, at_s: np.ndarray) -> np.ndarray:
        """(m, 3) the integrated velocity at ``at_s``."""
        return _interp(at_s, self.t_s, self.velocity)

    def rate_at(self, at_s: np.ndarray) -> np.ndarray:
        """(m, 3) the bias-corrected angular rate at ``at_s``."""
        return _interp(at_s, self.t_s, self.rate)

    def rotation_integral_at(self, at_s: np.ndarray) -> np.ndarray:
        """(m, 3, 3) ``∫ R_wb dt`` at ``at_s``."""
        flat = self.rotation_integral.reshape(len(self.t_s), 9)
        return _interp(at_s, self.t_s, flat).reshape(-1, 3, 3)


def inertial_track(imu: ImuSeries, vio: VioTrajectory, gravity: float = 9.81) -> InertialTrack:
    """The IMU integrated in the world frame of ``vio`` (see the module docstring).

    Raises:
        TimeOffsetInputError: the VIO has fewer than 2 keyframes, or fewer than 2 IMU samples
            fall inside its span.
    """
    if len(vio) < 2:
        raise TimeOffsetInputError(f"the VIO has {len(vio)} keyframes; need at least 2")
    t_ns = np.asarray(imu.t_ns, np.int64)
    inside = (t_ns >= vio.t_ns[0]) & (t_ns <= vio.t_ns[-1])
    if int(inside.sum()) < 2:
        raise TimeOffsetInputError(f"{int(inside.sum())} IMU samples inside the VIO's span")
    t0 = int(vio.t_ns[0])
    t_s = (t_ns[inside] - t0).astype(float) * 1e-9
    key_s = (vio.t_ns - t0).astype(float) * 1e-9
    accel = np.asarray(imu.accel, float)[inside] - _interp(t_s, key_s, vio.accel_bias)
    rate = np.asarray(imu.gyro, float)[inside] - _interp(t_s, key_s, vio.gyro_bias)
    track = InertialTrack(t0, t_s, np.zeros(0), rate, np.zeros(0), vio.t_ns, vio.T_world_body)
    R = track.attitude(t_s)
    world = np.einsum("nij,nj->ni", R, accel) - np.array([0.0, 0.0, gravity])
    dt = np.diff(t_s)
    velocity = _cumulative(world, dt)
    rotation_integral = _cumulative(R.reshape(-1, 9), dt).reshape(-1, 3, 3)
    return InertialTrack(t0, t_s, velocity, rate, rotation_integral, vio.t_ns, vio.T_world_body)


def _cumulative(values: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Trapezoidal running integral from 0 at the first sample."""
    steps = 0.5 * (values[1:] + values[:-1]) * dt[:, None]
    return np.concatenate([np.zeros((1, values.shape[1])), np.cumsum(steps, axis=0)])


def _interp(at: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> np.ndarray:
    at = np.asarray(at, float)
    return np.column_stack([np.interp(at, xs, ys[:, i]) for i in range(ys.shape[1])])
