"""Inputs and outputs of the back end: small immutable records with numpy fields.

Times are int64 nanoseconds. Feature coordinates are *normalised* image coordinates of the
camera optical frame (z forward, x right, y down): ``(X/Z, Y/Z)`` after removing the intrinsics
and the lens distortion, so any front end's tracks can be fed in.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Final, Literal

import numpy as np

from odometry.vio.errors import VioInputError

VIO_SCHEMA_VERSION: Final = 1
DegradedReason = Literal["camera", "imu_gap"]
InitMode = Literal["static", "velocity", "moving", "hover", "prior"]


def _timestamp(name: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise VioInputError(f"{name}: {value!r} is not integer nanoseconds")
    return int(value)


def _array(name: str, value: object, dtype: str, shape: tuple[int | None, ...]) -> np.ndarray:
    try:
        arr = np.ascontiguousarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise VioInputError(f"{name}: {err}") from err
    fits = arr.ndim == len(shape) and all(
        s is None or s == n for s, n in zip(shape, arr.shape, strict=True)
    )
    if not fits:
        raise VioInputError(f"{name}: shape {arr.shape} does not match {shape}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise VioInputError(f"{name}: contains NaN or inf")
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class FeatureFrame:
    """The tracked features of one camera frame.

    Attributes:
        t_ns: capture time of the frame.
        track_ids: (M,) int64, unique within the frame; the same id in two frames is the same
            3D point.
        xy: (M, 2) normalised image coordinates ``(X/Z, Y/Z)`` in the camera optical frame.
    """

    t_ns: int
    track_ids: np.ndarray
    xy: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_ns", _timestamp("FeatureFrame.t_ns", self.t_ns))
        ids = _array("FeatureFrame.track_ids", self.track_ids, "i8", (None,))
        object.__setattr__(self, "track_ids", ids)
        object.__setattr__(self, "xy", _array("FeatureFrame.xy", self.xy, "f8", (len(ids), 2)))
        if len(np.unique(ids)) != len(ids):
            raise VioInputError(f"FeatureFrame at t_ns={self.t_ns}: repeated track ids")

    def __len__(self) -> int:
        return len(self.track_ids)

    @classmethod
    def empty(cls, t_ns: int) -> FeatureFrame:
        """A frame where nothing was tracked (a blind camera)."""
        return cls(t_ns, np.zeros(0, np.int64), np.zeros((0, 2)))


@dataclass(frozen=True, eq=False)
class VelocityMeasurement:
    """A measured body velocity (e.g. radar Doppler ego-velocity), body-frame coordinates.

    Attributes:
        t_ns: time of the measurement.
        v_body: (3,) m/s, velocity of the body origin expressed in the body frame.
        covariance: (3, 3) m²/s².
    """

    t_ns: int
    v_body: np.ndarray
    covariance: np.ndarray

    def __post_init__(self) -> None:
        object.__setattr__(self, "t_ns", _timestamp("VelocityMeasurement.t_ns", self.t_ns))
        object.__setattr__(self, "v_body", _array("v_body", self.v_body, "f8", (3,)))
        cov = _array("covariance", self.covariance, "f8", (3, 3))
        if np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() <= 0:
            raise VioInputError(f"VelocityMeasurement at t_ns={self.t_ns}: covariance not SPD")
        object.__setattr__(self, "covariance", cov)


@dataclass(frozen=True)
class DegradedInterval:
    """A stretch of the log where the estimate runs on less than all sensors.

    ``reason`` ``camera``: too few tracked features (smoke, darkness, a frozen or missing
    camera); ``fallback`` says what carried the estimate (``imu`` or ``imu+velocity``).
    ``imu_gap``: IMU samples were missing and the gap was bridged by interpolation.
    """

    start_ns: int
    end_ns: int
    reason: DegradedReason
    fallback: str

    @property
    def seconds(self) -> float:
        """Length of the interval in seconds."""
        return (self.end_ns - self.start_ns) / 1e9

    def to_dict(self) -> dict[str, object]:
        """Plain JSON-ready fields."""
        return {
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "reason": self.reason,
            "fallback": self.fallback,
            "seconds": round(self.seconds, 3),
        }


@dataclass(frozen=True, eq=False)
class LaggedStates:
    """Each keyframe's state as the causal fixed-lag smoother re-solved it up to ``lag_s`` later.

    A VINS-style odometer publishes each keyframe as its window solved it at that keyframe's
    time; the same window goes on re-solving the keyframe, with the measurements of the next
    keyframes, until it leaves the window. These are the keyframes as the last of those solves
    within ``lag_s`` had them (a fixed-lag estimate: known ``lag_s`` after the keyframe).

    Attributes:
        lag_s: the stated lag, seconds.
        solved_ns: (K,) the time of the keyframe whose solve gave each state (at most
            ``lag_s`` after the keyframe; less at the log's end or where the window restarted).
        T_world_body: (K, 4, 4); velocity: (K, 3) world, m/s; accel_bias, gyro_bias: (K, 3).
    """

    lag_s: float
    solved_ns: np.ndarray
    T_world_body: np.ndarray
    velocity: np.ndarray
    accel_bias: np.ndarray
    gyro_bias: np.ndarray

    @property
    def positions(self) -> np.ndarray:
        """(K, 3) body positions in the world frame."""
        return self.T_world_body[:, :3, 3]


@dataclass(frozen=True, eq=False)
class VioTrajectory:
    """The back end's estimate at its keyframes (a subset of the camera frames).

    World frame: gravity-aligned, z up, origin and yaw at the first keyframe's body pose.

    Attributes:
        t_ns: (K,) keyframe times.
        T_world_body: (K, 4, 4) body poses.
        velocity: (K, 3) world-frame body velocity, m/s.
        accel_bias: (K, 3) m/s²; gyro_bias: (K, 3) rad/s.
        covariance: (K, 6, 6) marginal pose covariance in the body-frame tangent space,
            rotation (rad) first, then translation (m) — gtsam's Pose3 ordering.
        degraded: intervals where the camera was blind or the IMU had gaps.
        init_mode: ``static`` (zero-velocity start), ``velocity`` (measured body velocity and
            gravity from the accelerometer), ``moving`` (vision-IMU alignment), ``hover`` (a
            drone drifting too slowly for vision to give a path: gravity from the accelerometer,
            a loose zero velocity) or ``prior`` (a state carried from the previous segment,
            ``odometry.vio.prior``).
        stats: counts and timings of the solve (keyframes, factors, seconds).
        lagged: with ``VioParams.causal_output`` and a ``causal_lag_s`` above zero, each
            keyframe as re-solved up to that lag later (:class:`LaggedStates`); else None.
    """

    t_ns: np.ndarray
    T_world_body: np.ndarray
    velocity: np.ndarray
    accel_bias: np.ndarray
    gyro_bias: np.ndarray
    covariance: np.ndarray
    degraded: tuple[DegradedInterval, ...] = ()
    init_mode: InitMode = "static"
    stats: dict[str, float] = field(default_factory=dict)
    schema_version: int = VIO_SCHEMA_VERSION
    lagged: LaggedStates | None = None

    def __len__(self) -> int:
        return len(self.t_ns)

    @property
    def positions(self) -> np.ndarray:
        """(K, 3) body positions in the world frame."""
        return self.T_world_body[:, :3, 3]

    def degraded_mask(self, t_ns: np.ndarray, reason: DegradedReason = "camera") -> np.ndarray:
        """(N,) True where ``t_ns`` falls in a degraded interval of ``reason``."""
        t = np.asarray(t_ns, np.int64)
        out = np.zeros(t.shape, bool)
        for iv in self.degraded:
            if iv.reason == reason:
                out |= (t >= iv.start_ns) & (t <= iv.end_ns)
        return out

    def blind_steps(self) -> np.ndarray:
        """(K - 1,) True for each keyframe increment with a camera-blind keyframe at either end."""
        blind = self.degraded_mask(self.t_ns)
        return blind[:-1] | blind[1:]
