"""Rigid motions of the world's actors: standing still, or driving/walking along a path.

An actor moving along a :class:`~sim.path.Path` sits ``offset`` metres to its left (a
parallel lane) and faces along it (or against it when ``reverse``). Its arc length over time
comes from a :class:`Progress`: constant speed, or the ego's own speed profile shifted in time
(a lead car that stops where the ego stops, ``gap`` metres ahead). Velocities are analytic.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import ArrayLike

from shared.geometry import euler_zyx_to_rot, se3, se3_inv
from sim.path import Path
from sim.profile import SpeedProfile

FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy


class Motion(Protocol):
    """Pose and velocity of a rigid actor's origin over time."""

    @property
    def moving(self) -> bool:
        """Whether the actor ever moves."""
        ...

    def pose(self, t: ArrayLike) -> FloatArray:
        """``T_world_actor`` at times ``t`` (N, 4, 4)."""
        ...

    def velocity(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Linear velocity of the origin and angular velocity, world frame, (N, 3) each."""
        ...


@dataclass(frozen=True)
class Still:
    """An actor that never moves (a parked car, a standing person)."""

    T_world_actor: FloatArray

    @property
    def moving(self) -> bool:
        """Never."""
        return False

    def pose(self, t: ArrayLike) -> FloatArray:
        """The fixed pose, repeated."""
        n = np.atleast_1d(np.asarray(t)).shape[0]
        return np.broadcast_to(self.T_world_actor, (n, 4, 4)).copy()

    def velocity(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Zero."""
        n = np.atleast_1d(np.asarray(t)).shape[0]
        return np.zeros((n, 3)), np.zeros((n, 3))


class Progress(Protocol):
    """Arc length and its rate over time."""

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray]: ...


@dataclass(frozen=True)
class ConstantSpeed:
    """``s = s0 + speed t`` (negative speed walks the path backwards)."""

    s0: float
    speed: float

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Arc length and rate."""
        return self.s0 + self.speed * t, np.full_like(t, self.speed)


@dataclass(frozen=True)
class Following:
    """``s = s_profile(t + lead_s) + gap``: the profile's motion, ``lead_s`` earlier."""

    profile: SpeedProfile
    lead_s: float
    gap: float

    def __call__(self, t: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Arc length and rate."""
        s, v, _, _ = self.profile.evaluate(t + self.lead_s)
        return s + self.gap, v


@dataclass(frozen=True)
class AlongPath:
    """An actor on a path: lane ``offset`` (m, + left), origin ``height`` above the ground."""

    path: Path
    progress: Progress
    offset: float = 0.0
    height: float = 0.0
    reverse: bool = False

    @property
    def moving(self) -> bool:
        """Always (it may pause when its progress does)."""
        return True

    def pose(self, t: ArrayLike) -> FloatArray:
        """``T_world_actor``."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        s, _ = self.progress(t)
        xy, heading = self.path.frame(s, self.offset)
        yaw = heading + (np.pi if self.reverse else 0.0)
        zero = np.zeros_like(yaw)
        p = np.concatenate([xy, np.full((len(t), 1), self.height)], -1)
        return se3(euler_zyx_to_rot(yaw, zero, zero), p)

    def velocity(self, t: ArrayLike) -> tuple[FloatArray, FloatArray]:
        """Analytic: ``ds/dt (1 - offset kappa)`` along the tangent, yaw rate ``kappa ds/dt``."""
        t = np.atleast_1d(np.asarray(t, dtype=np.float64))
        s, ds = self.progress(t)
        th, kappa = self.path.heading(s), self.path.curvature(s)
        speed = ds * (1.0 - self.offset * kappa)
        v = np.stack([speed * np.cos(th), speed * np.sin(th), np.zeros_like(th)], -1)
        w = np.stack([np.zeros_like(th), np.zeros_like(th), kappa * ds], -1)
        return v, w


def point_velocity(motion: Motion, t: float, points_world: FloatArray) -> FloatArray:
    """World velocity (N, 3) of points rigidly attached to an actor, at time ``t``."""
    T = motion.pose(np.array([t]))[0]
    v, w = motion.velocity(np.array([t]))
    return v[0] + np.cross(w[0], points_world - T[:3, 3])


def displacement(motion: Motion, t1: float, t2: float) -> FloatArray:
    """World-frame rigid motion ``M = T(t2) T(t1)^-1`` carrying the actor from t1 to t2."""
    T = motion.pose(np.array([t1, t2]))
    return T[1] @ se3_inv(T[0])
