"""Ego trajectories of the two vehicle types, from a path and a speed profile.

Car: planar, heading along the path (no side slip), yaw rate ``kappa v``; a suspension-like pitch
``-c_p a_long`` and roll ``c_r a_lat`` so the gyro sees all three axes. Drone: the path in the
horizontal plane plus a smooth altitude, yaw along the path plus a swaying offset, and the
roll/pitch a quadrotor needs to produce its acceleration (thrust along body z).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from sim.path import Path
from sim.profile import SpeedProfile
from sim.trajectory import SplineTrajectory, numeric_derivatives

FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
KNOT_STEP = 0.01  # s
MARGIN_S = (1.0, 2.0)  # defined this long before the start and after the end


def _planar(path: Path, profile: SpeedProfile, t: FloatArray) -> tuple[FloatArray, ...]:
    s, v, a, _ = profile.evaluate(t)
    th, kappa = path.heading(s), path.curvature(s)
    xy = path.position(s)
    tangent = np.stack([np.cos(th), np.sin(th)], -1)
    normal = np.stack([-np.sin(th), np.cos(th)], -1)
    vel = tangent * v[:, None]
    acc = tangent * a[:, None] + normal * (kappa * v * v)[:, None]
    return xy, vel, acc, th, kappa, v, a


def _knots(t_end: float) -> FloatArray:
    n = int(np.ceil((t_end + MARGIN_S[0] + MARGIN_S[1]) / KNOT_STEP)) + 1
    return -MARGIN_S[0] + KNOT_STEP * np.arange(n)


def car_trajectory(
    path: Path,
    profile: SpeedProfile,
    t_end: float,
    height: float = 0.6,
    pitch_gain: float = 0.006,
    roll_gain: float = 0.008,
) -> SplineTrajectory:
    """A car's body frame ``height`` m above the road; gains in rad per m/s²."""
    t = _knots(t_end)
    xy, vel, acc, _, _, _, _ = _planar(path, profile, t)
    z = np.zeros((len(t), 1))
    pva = (
        np.concatenate([xy, z + height], 1),
        np.concatenate([vel, z], 1),
        np.concatenate([acc, z], 1),
    )

    def angles(tt: FloatArray) -> FloatArray:
        _, _, _, th, kappa, v, a = _planar(path, profile, tt)
        return np.stack([th, -pitch_gain * a, roll_gain * kappa * v * v], -1)

    return SplineTrajectory.from_knots(t, pva, numeric_derivatives(angles, t))


def drone_trajectory(
    path: Path,
    profile: SpeedProfile,
    t_end: float,
    altitude: Callable[[FloatArray], tuple[FloatArray, FloatArray, FloatArray]],
    yaw_offset: Callable[[FloatArray], FloatArray],
    gravity: float = 9.81,
) -> SplineTrajectory:
    """A quadrotor: ``altitude(t)`` gives z, dz/dt, d²z/dt²; yaw is the path heading + offset."""
    t = _knots(t_end)

    def state(tt: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        xy, vel, acc, th, _, _, _ = _planar(path, profile, tt)
        z, dz, ddz = altitude(tt)
        p = np.concatenate([xy, z[:, None]], 1)
        v = np.concatenate([vel, dz[:, None]], 1)
        a = np.concatenate([acc, ddz[:, None]], 1)
        return p, v, a, th + yaw_offset(tt)

    def angles(tt: FloatArray) -> FloatArray:
        _, _, a, yaw = state(tt)
        thrust = a + np.array([0.0, 0.0, gravity])
        thrust /= np.linalg.norm(thrust, axis=1, keepdims=True)
        cy, sy = np.cos(yaw), np.sin(yaw)
        cx = cy * thrust[:, 0] + sy * thrust[:, 1]  # thrust in the yaw-only frame
        cyy = -sy * thrust[:, 0] + cy * thrust[:, 1]
        roll = -np.arcsin(np.clip(cyy, -1.0, 1.0))
        pitch = np.arctan2(cx, thrust[:, 2])
        return np.stack([yaw, pitch, roll], -1)

    p, v, a, _ = state(t)
    return SplineTrajectory.from_knots(t, (p, v, a), numeric_derivatives(angles, t))
