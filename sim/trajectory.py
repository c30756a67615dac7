"""Ego trajectories that are exact by construction: piecewise quintic in time.

A generator (the car or drone planner) supplies, at uniform knots, position, velocity and
acceleration, and the yaw/pitch/roll angles (ZYX) with their first two derivatives. Between knots
each quantity is the quintic Hermite polynomial matching value, first and second derivative at
both ends, so the trajectory is C² and its velocity, acceleration and angular rate are the exact
derivatives of its pose. The IMU is sampled from those derivatives, so a noise-free IMU integrated
from the true initial state reproduces the trajectory up to the integrator's own error.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from shared.geometry import euler_zyx_to_rot, se3

FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy


@dataclass(frozen=True)
class KinematicState:
    """The ego state at ``N`` times; world frame z up, body frame REP-103."""

    t: FloatArray  # (N,) seconds since the log start
    position: FloatArray  # (N, 3) world
    velocity: FloatArray  # (N, 3) world
    acceleration: FloatArray  # (N, 3) world, gravity not included
    rotation: FloatArray  # (N, 3, 3) R_world_body
    omega_body: FloatArray  # (N, 3) angular velocity in body coordinates
    euler: FloatArray  # (N, 3) yaw, pitch, roll

    @property
    def poses(self) -> FloatArray:
        """``T_world_body`` (N, 4, 4)."""
        return se3(self.rotation, self.position)

    @property
    def omega_world(self) -> FloatArray:
        """Angular velocity in world coordinates (N, 3)."""
        return np.einsum("nij,nj->ni", self.rotation, self.omega_body)


class QuinticSeries:
    """Uniform-knot quintic Hermite interpolation of a (K, D) series with its derivatives."""

    def __init__(
        self, t_start: float, step: float, value: FloatArray, d1: FloatArray, d2: FloatArray
    ) -> None:
        self.t_start, self.step = float(t_start), float(step)
        h = self.step
        p0, p1 = value[:-1], value[1:]
        c0, c1, c2 = p0, h * d1[:-1], 0.5 * h * h * d2[:-1]
        A = p1 - (c0 + c1 + c2)
        B = h * d1[1:] - (c1 + 2.0 * c2)
        C = h * h * d2[1:] - 2.0 * c2
        c3 = 10.0 * A - 4.0 * B + 0.5 * C
        c4 = -15.0 * A + 7.0 * B - C
        c5 = 6.0 * A - 3.0 * B + 0.5 * C
        self._c = np.stack([c0, c1, c2, c3, c4, c5], 0)  # (6, K-1, D)

    @property
    def t_end(self) -> float:
        """Last knot time."""
        return self.t_start + self.step * self._c.shape[1]

    def __call__(self, t: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Value, first and second derivative at times ``t`` (N,) -> three (N, D)."""
        t = np.asarray(t, dtype=np.float64)
        x = (t - self.t_start) / self.step
        i = np.clip(np.floor(x).astype(np.int64), 0, self._c.shape[1] - 1)
        u = (x - i)[:, None]
        c = self._c[:, i]  # (6, N, D)
        val = c[0] + u * (c[1] + u * (c[2] + u * (c[3] + u * (c[4] + u * c[5]))))
        d1 = c[1] + u * (2 * c[2] + u * (3 * c[3] + u * (4 * c[4] + u * 5 * c[5])))
        d2 = 2 * c[2] + u * (6 * c[3] + u * (12 * c[4] + u * 20 * c[5]))
        h = self.step
        return val, d1 / h, d2 / (h * h)


def body_rate(euler: FloatArray, euler_rate: FloatArray) -> FloatArray:
    """Body angular velocity from ZYX angles (yaw, pitch, roll) and their rates (N, 3)."""
    _, pitch, roll = euler.T
    dyaw, dpitch, droll = euler_rate.T
    sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
    return np.stack(
        [droll - dyaw * sp, dpitch * cr + dyaw * cp * sr, -dpitch * sr + dyaw * cp * cr], -1
    )


class SplineTrajectory:
    """A C² ego trajectory over ``[t_start, t_end]`` seconds (held linear outside)."""

    def __init__(self, position: QuinticSeries, euler: QuinticSeries) -> None:
        self._position, self._euler = position, euler

    @property
    def t_start(self) -> float:
        """First time the trajectory is defined at."""
        return self._position.t_start

    @property
    def t_end(self) -> float:
        """Last time the trajectory is defined at."""
        return self._position.t_end

    @classmethod
    def from_knots(
        cls,
        t: FloatArray,
        pva: tuple[FloatArray, FloatArray, FloatArray],
        euler: tuple[FloatArray, FloatArray, FloatArray],
    ) -> SplineTrajectory:
        """Build from uniform knots ``t`` (K,), position/velocity/acceleration and angle series."""
        step = float(t[1] - t[0])
        return cls(QuinticSeries(t[0], step, *pva), QuinticSeries(t[0], step, *euler))

    def state(self, t: ArrayLike) -> KinematicState:
        """The exact state at times ``t`` (s)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        p, v, a = self._position(t)
        e, de, _ = self._euler(t)
        R = euler_zyx_to_rot(e[:, 0], e[:, 1], e[:, 2])
        return KinematicState(t, p, v, a, R, body_rate(e, de), e)

    def poses(self, t: ArrayLike) -> FloatArray:
        """``T_world_body`` at times ``t`` (N, 4, 4)."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        p, _, _ = self._position(t)
        e, _, _ = self._euler(t)
        return se3(euler_zyx_to_rot(e[:, 0], e[:, 1], e[:, 2]), p)


def numeric_derivatives(
    fn: Callable[[FloatArray], FloatArray], t: FloatArray, delta: float = 1e-3
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Value and central-difference first and second derivatives of ``fn(t) -> (N, D)``."""
    f0, fp, fm = fn(t), fn(t + delta), fn(t - delta)
    return f0, (fp - fm) / (2 * delta), (fp - 2 * f0 + fm) / (delta * delta)
