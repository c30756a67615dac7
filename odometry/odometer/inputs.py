"""Network inputs and targets: gravity-aligned, heading-normalised IMU windows per segment.

A segment runs from keyframe ``i`` to ``i + 1``. Its window is the ``history_s`` seconds of IMU
ending at ``t_{i+1}``, resampled at ``rate_hz``; each sample is rotated into the world frame with
the (VIO) orientation at its time, gravity is removed from the accelerometer, and everything is
expressed in the *heading frame* ``G_i`` — gravity-aligned, yawed like the body at ``t_i`` — so
the network sees motion patterns, not headings. Targets are ``R_Gᵀ (p_{i+1} − p_i)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from odometry.odometer.errors import OdometerError
from odometry.odometer.model import OdometerConfig
from shared.geometry import interpolate_poses, se3
from shared.logs import ImuSeries

GRAVITY = np.array([0.0, 0.0, -9.81])


@dataclass(frozen=True)
class Segments:
    """Windows of one log.

    Attributes:
        t_ns: (S + 1,) segment boundaries.
        imu: (S, T, 6) float32 inputs.
        heading: (S, 3, 3) ``R_world_G`` of each segment.
        target: (S, 3) translations in the heading frame (NaN where unknown).
        valid: (S,) True where the target may be trained on.
    """

    t_ns: np.ndarray
    imu: np.ndarray
    heading: np.ndarray
    target: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return len(self.imu)


def yaw_rotation(R: np.ndarray) -> np.ndarray:
    """(..., 3, 3) rotations about z with the yaw of ``R``."""
    yaw = np.arctan2(R[..., 1, 0], R[..., 0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((*yaw.shape, 3, 3))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    out[..., 2, 2] = 1.0
    return out


def build_segments(
    imu: ImuSeries,
    key_t_ns: np.ndarray,
    key_T: np.ndarray,
    config: OdometerConfig,
    valid: np.ndarray | None = None,
    source: str = "log",
) -> Segments:
    """Windows and targets for the segments between consecutive keyframes.

    Args:
        imu: the log's IMU (body frame).
        key_t_ns: (K,) keyframe times; key_T: (K, 4, 4) their ``T_world_body`` (orientation is
            used for the inputs, position for the targets).
        config: window layout.
        valid: (K - 1,) segments that may be trained on (default all).
        source: for error messages.

    Raises:
        OdometerError: fewer than two keyframes or fewer than two IMU samples.
    """
    if len(key_t_ns) < 2 or len(imu) < 2:
        raise OdometerError(f"{source}: need 2 keyframes and 2 IMU samples to build segments")
    steps = config.steps
    ends = key_t_ns[1:].astype(np.int64)
    offsets = np.round((np.arange(steps) - (steps - 1)) * 1e9 / config.rate_hz).astype(np.int64)
    tau = ends[:, None] + offsets[None]  # (S, T)
    flat = tau.ravel()
    base = imu.t_ns[0]
    rel = (imu.t_ns - base).astype(np.float64)
    q = np.clip(flat - base, rel[0], rel[-1]).astype(np.float64)
    acc = np.stack([np.interp(q, rel, imu.accel[:, i]) for i in range(3)], -1)
    gyr = np.stack([np.interp(q, rel, imu.gyro[:, i]) for i in range(3)], -1)
    rot_only = se3(key_T[:, :3, :3], np.zeros((len(key_T), 3)))
    R = interpolate_poses(key_t_ns, rot_only, flat, out_of_range="clamp")[:, :3, :3]
    a_world = np.einsum("nij,nj->ni", R, acc) + GRAVITY
    w_world = np.einsum("nij,nj->ni", R, gyr)
    heading = yaw_rotation(key_T[:-1, :3, :3])  # (S, 3, 3)
    S = len(ends)
    a_g = np.einsum("sji,stj->sti", heading, a_world.reshape(S, steps, 3))
    w_g = np.einsum("sji,stj->sti", heading, w_world.reshape(S, steps, 3))
    inputs = np.concatenate([a_g, w_g], axis=-1).astype(np.float32)
    dp = key_T[1:, :3, 3] - key_T[:-1, :3, 3]
    target = np.einsum("sji,sj->si", heading, dp)
    ok = np.ones(S, bool) if valid is None else np.asarray(valid, bool)
    ok &= tau[:, 0] >= imu.t_ns[0]  # the whole window inside the IMU's span
    return Segments(key_t_ns.astype(np.int64), inputs, heading, target, ok)
