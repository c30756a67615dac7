"""Synthetic sensors for the offset estimators: a rotating, moving rig seen by a camera, an IMU
and a Doppler radar, with known offsets (true times in, offset stamps out)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ego_velocity import EgoVelocity
from odometry.vio.records import FeatureFrame, VioTrajectory
from shared.geometry import so3_exp
from shared.logs import ImuSeries

#: camera optical axes (z forward, x right, y down) in a body frame with x forward, z up
R_BODY_CAMERA = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T0_NS = 1_700_000_000_000_000_000
Rate = Callable[[np.ndarray], np.ndarray]


def turning(t: np.ndarray) -> np.ndarray:
    """(n, 3) body angular rate that keeps changing on every axis (rad/s)."""
    return np.column_stack(
        [
            0.05 * np.sin(2 * np.pi * 0.3 * t),
            0.1 * np.sin(2 * np.pi * 0.2 * t + 1.0),
            0.4 * np.sin(2 * np.pi * 0.25 * t),
        ]
    )


def steady(t: np.ndarray) -> np.ndarray:
    """(n, 3) a constant yaw rate: no change of rate, so no information on the offset."""
    return np.tile([0.0, 0.0, 0.2], (len(t), 1))


def imu(rate: Rate, seconds: float, bias: np.ndarray, hz: float = 200.0) -> ImuSeries:
    """Gyro samples ``rate + bias`` at their true times; the accelerometer reads gravity."""
    t = np.arange(0.0, seconds, 1.0 / hz)
    accel = np.tile([0.0, 0.0, 9.81], (len(t), 1))
    return ImuSeries(T0_NS + np.round(t * 1e9).astype(np.int64), accel, rate(t) + bias)


def camera_frames(
    rate: Rate, seconds: float, offset_ns: int, noise: float = 1e-4, seed: int = 0
) -> list[FeatureFrame]:
    """Features at 10 Hz of points all around a rig that turns at ``rate`` and drives at 2 m/s,
    stamped ``offset_ns`` late."""
    rng = np.random.default_rng(seed)
    dt = 1e-3
    t = np.arange(0.0, seconds + dt, dt)
    w = rate(t + 0.5 * dt)  # the midpoint rate: no half-step lag in the orientation
    R = [np.eye(3)]
    for k in range(len(t) - 1):
        R.append(R[-1] @ so3_exp(w[k] * dt))
    directions = rng.normal(size=(3000, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = directions * rng.uniform(10.0, 30.0, (len(directions), 1))
    frames = []
    for k in range(0, len(t), 100):
        R_wc = R[k] @ R_BODY_CAMERA
        p = (points - np.array([2.0 * t[k], 0.0, 0.0])) @ R_wc  # camera coordinates
        seen = (
            (p[:, 2] > 1.0) & (np.abs(p[:, 0]) < 0.6 * p[:, 2]) & (np.abs(p[:, 1]) < 0.45 * p[:, 2])
        )
        xy = p[seen, :2] / p[seen, 2:3] + rng.normal(0.0, noise, (int(seen.sum()), 2))
        stamp = T0_NS + round(t[k] * 1e9) + offset_ns
        frames.append(FeatureFrame(stamp, np.flatnonzero(seen).astype(np.int64), xy))
    return frames


def accelerating(t: np.ndarray) -> np.ndarray:
    """(n, 3) world velocity that speeds up and slows down, and sways sideways (m/s)."""
    return np.column_stack(
        [3.0 + 2.0 * np.sin(2 * np.pi * 0.15 * t), 0.5 * np.sin(2 * np.pi * 0.1 * t), 0 * t]
    )


def cruising(t: np.ndarray) -> np.ndarray:
    """(n, 3) a constant velocity: nothing to align."""
    return np.tile([5.0, 0.0, 0.0], (len(t), 1))


def moving_imu(velocity: Rate, seconds: float, hz: float = 100.0, seed: int = 0) -> ImuSeries:
    """IMU samples at their true times on a level rig that does not turn and moves with the
    world ``velocity``: the accelerometer reads its acceleration plus gravity (and white noise
    of 0.017 m/s², the simulator's at 100 Hz)."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, seconds, 1.0 / hz)
    h = 1e-4
    accel = (velocity(t + h) - velocity(t - h)) / (2 * h) + np.array([0.0, 0.0, 9.81])
    accel = accel + rng.normal(0.0, 0.017, accel.shape)
    return ImuSeries(T0_NS + np.round(t * 1e9).astype(np.int64), accel, np.zeros((len(t), 3)))


def vio(velocity: Rate, seconds: float) -> VioTrajectory:
    """Keyframes at 10 Hz in IMU time, level and facing +x, with the given world velocity."""
    t = np.arange(0.0, seconds, 0.1)
    K = len(t)
    T = np.tile(np.eye(4), (K, 1, 1))
    zeros = np.zeros((K, 3))
    t_ns = T0_NS + np.round(t * 1e9).astype(np.int64)
    return VioTrajectory(t_ns, T, velocity(t), zeros, zeros, np.tile(np.eye(6), (K, 1, 1)))


def radar_scans(
    velocity: Rate, seconds: float, T_body_radar: np.ndarray, offset_ns: int, seed: int = 0
) -> tuple[np.ndarray, list[EgoVelocity | None]]:
    """Ego-velocities at 10 Hz (every tenth missing) of a radar on a rig that does not turn,
    stamped ``offset_ns`` late."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.037, seconds, 0.1)
    v = velocity(t) @ T_body_radar[:3, :3] + rng.normal(0.0, 0.003, (len(t), 3))
    cov = np.eye(3) * 1e-5
    egos: list[EgoVelocity | None] = [
        None if k % 10 == 9 else EgoVelocity(v[k], cov, np.ones(50, bool), 0.05)
        for k in range(len(t))
    ]
    return T0_NS + np.round(t * 1e9).astype(np.int64) + offset_ns, egos
