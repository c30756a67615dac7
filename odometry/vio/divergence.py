"""A diverged solve: keyframe speeds no vehicle of the fleet reaches, or non-finite states.

A VIO started from a state it cannot correct (a carried prior with loose sigmas, a wrong
initialisation) can run away: velocities and positions grow without bound, and whatever is
built on the trajectory (supervision's per-point solves) fails far from the cause. The check
names the failure where it happens, with the time and the size of the divergence.
"""

from __future__ import annotations

import gtsam
import numpy as np

from odometry.vio.errors import DivergedError

#: The fastest a fleet vehicle moves, m/s (360 km/h). Physics, not a fit: above a road car's
#: top speed (~70 m/s) and a racing multirotor's (~50 m/s); the development drives peak at
#: 13.2 m/s (urban-car seed 14) and 3.0 m/s (campus-drone seed 23), 7.5× and 33× below it.
MAX_SPEED_MS = 100.0


#: A causal window's solve whose IMU bias estimate leaves these has run away (m/s², rad/s):
#: VINS-Fusion's failure-detection bounds, 30-100x the simulator's and a MEMS IMU's biases.
MAX_ACCEL_BIAS = 2.5
MAX_GYRO_BIAS = 1.0


def runaway(velocity: np.ndarray, bias: gtsam.imuBias.ConstantBias) -> bool:
    """Whether one solved state (world velocity, ``gtsam.imuBias.ConstantBias``) left what a
    vehicle and its IMU can do: faster than :data:`MAX_SPEED_MS`, non-finite, or a bias beyond
    :data:`MAX_ACCEL_BIAS` / :data:`MAX_GYRO_BIAS`."""
    ba, bg = np.asarray(bias.accelerometer()), np.asarray(bias.gyroscope())
    values = np.concatenate([np.asarray(velocity, float), ba, bg])
    if not np.all(np.isfinite(values)):
        return True
    return bool(
        np.linalg.norm(velocity) > MAX_SPEED_MS
        or np.linalg.norm(ba) > MAX_ACCEL_BIAS
        or np.linalg.norm(bg) > MAX_GYRO_BIAS
    )


def check_divergence(
    t_ns: np.ndarray,
    positions: np.ndarray,
    velocities: np.ndarray | None,
    source: str,
    max_speed_ms: float = MAX_SPEED_MS,
) -> None:
    """Raise :class:`DivergedError` where the keyframe states leave what a vehicle can do.

    Args:
        t_ns: (K,) keyframe times, strictly increasing.
        positions: (K, 3) world positions, m.
        velocities: (K, 3) world velocities, m/s (None: the speeds between keyframes only).
        source: the log's path, for the message.
        max_speed_ms: the bound on both the estimated speed and the speed between keyframes.
    """
    t = np.asarray(t_ns, np.int64)
    if len(t) == 0:
        return
    p = np.asarray(positions, np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        speed = np.zeros(len(t))
        if velocities is not None:
            speed = np.linalg.norm(np.asarray(velocities, np.float64), axis=1)
        moved = np.zeros(len(t))
        if len(t) > 1:
            moved[1:] = np.linalg.norm(np.diff(p, axis=0), axis=1) / (np.diff(t) * 1e-9)
        finite = np.isfinite(p).all(axis=1) & np.isfinite(speed) & np.isfinite(moved)
        worst = np.where(finite, np.maximum(speed, moved), np.inf)
    bad = np.flatnonzero(worst > max_speed_ms)
    if len(bad) == 0:
        return
    k = int(bad[0])
    since = (t[k] - t[0]) * 1e-9
    peak = int(np.argmax(worst))
    size = "non-finite" if not finite[k] else f"{_speed(worst[k])} m/s"
    raise DivergedError(
        f"{source}: the trajectory diverged {since:.2f} s after its first keyframe "
        f"(t_ns {int(t[k])}): speed {size} against the {max_speed_ms:g} m/s a vehicle can "
        f"reach; {len(bad)} of {len(t)} keyframes beyond it, the worst "
        f"{_speed(worst[peak])} m/s at {(t[peak] - t[0]) * 1e-9:.2f} s, the farthest position "
        f"{_farthest(p):.3g} m from the start"
    )


def _speed(value: float) -> str:
    """A speed for the message: one decimal, or three digits where it is astronomical."""
    return f"{value:.1f}" if value < 1e5 else f"{value:.3g}"


def _farthest(p: np.ndarray) -> float:
    """The largest distance (m) of a position from the first (inf where any is non-finite)."""
    with np.errstate(over="ignore", invalid="ignore"):
        d = np.linalg.norm(p - p[0], axis=1)
    return float(np.max(np.where(np.isfinite(d), d, np.inf)))
