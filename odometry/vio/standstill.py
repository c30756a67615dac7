"""Standstill decided by the camera first, for IMUs that vibrate and gyros with a bias.

A quiet IMU is the classic standstill test, but real platforms stand with engines idling and
rotors spinning: the accelerometer's spread is then far above any quiet threshold, and an
uncalibrated gyro's mean rate (its bias) looks like a turn. The camera does not vibrate that
way: features that stay put over the window mean the camera does not move. The IMU then only
has to agree: the mean specific force is steady (vibration averages out, an acceleration or a
tilt does not) and about ``g``, and the mean rate is steady — read as the gyro bias.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np

from odometry.vio.imu import ImuStream
from odometry.vio.params import VioParams
from odometry.vio.records import FeatureFrame, VelocityMeasurement

_PIECES = 4  # the window is cut into this many pieces whose mean readings must agree


def feature_motion(a: FeatureFrame, b: FeatureFrame, min_common: int = 1) -> float:
    """90th percentile displacement of the tracks common to two frames (normalised).

    Not the median: moving straight at a far scene leaves the features near the focus of
    expansion almost still, while the peripheral ones move. Infinite when fewer than
    ``min_common`` tracks survive from ``a`` to ``b``: a still camera keeps its tracks, and the
    few that survive a moving camera in smoke (often one or two, near the focus of expansion)
    say nothing about standstill."""
    _, ia, ib = np.intersect1d(a.track_ids, b.track_ids, return_indices=True)
    if len(ia) < max(min_common, 1):
        return float("inf")
    return float(np.percentile(np.linalg.norm(a.xy[ia] - b.xy[ib], axis=1), 90))


def camera_still(frames: Sequence[FeatureFrame], params: VioParams) -> bool:
    """Whether the features of ``frames`` (a window, in time order) do not move.

    Every frame is paired with the first frame at least ``static_window_s`` later (or the
    last). Pooled over the pairs, the tracks they share must average ``still_min_tracks`` per
    pair and their 90th-percentile displacement stay below ``static_feature_motion``. Pooled,
    so tracks that live shorter than the window (sparse texture: about 13 of 24 surviving
    0.5 s) still count, while the one or two tracks that survive a moving camera in smoke
    (near the focus of expansion) are too few to call it still.
    """
    if len(frames) < 2:
        return False
    t = np.array([f.t_ns for f in frames], np.int64)
    span = int(params.static_window_s * 1e9)
    moved: list[np.ndarray] = []
    for i in range(len(frames) - 1):
        j = min(int(np.searchsorted(t, t[i] + span)), len(frames) - 1)
        _, ia, ib = np.intersect1d(frames[i].track_ids, frames[j].track_ids, return_indices=True)
        moved.append(np.linalg.norm(frames[i].xy[ia] - frames[j].xy[ib], axis=1))
        if j == len(frames) - 1:
            break
    pooled = np.concatenate(moved)
    if len(pooled) < params.still_min_tracks * len(moved):
        return False
    return float(np.percentile(pooled, 90)) < params.static_feature_motion


def steady_imu(stream: ImuStream, t0_ns: int, t1_ns: int, params: VioParams) -> bool:
    """Whether the IMU's mean readings are those of a body at rest over ``[t0, t1]``, however
    much it vibrates: the means of its pieces agree (specific force within
    ``still_force_steadiness``, rate within ``still_rate_steadiness``), ``|f| ≈ g`` within 10 %
    and the mean rate, the gyro bias, is below ``still_max_gyro_bias``."""
    edges = np.linspace(t0_ns, t1_ns, _PIECES + 1).astype(np.int64)
    force, rate = [], []
    for a, b in itertools.pairwise(edges):
        acc, gyr = stream.window(int(a), int(b))
        if len(acc) < 3:
            return False
        force.append(acc.mean(axis=0))
        rate.append(gyr.mean(axis=0))
    f, w = np.array(force), np.array(rate)
    f_dev = float(np.linalg.norm(f - f.mean(axis=0), axis=1).max())
    w_dev = float(np.linalg.norm(w - w.mean(axis=0), axis=1).max())
    g = params.imu.gravity
    return (
        f_dev < params.still_force_steadiness
        and w_dev < params.still_rate_steadiness
        and abs(float(np.linalg.norm(f.mean(axis=0))) - g) < 0.1 * g
        and float(np.linalg.norm(w.mean(axis=0))) < params.still_max_gyro_bias
    )


def vibrating_standstill(
    stream: ImuStream,
    frames: Sequence[FeatureFrame],
    params: VioParams,
    velocities: Sequence[VelocityMeasurement] = (),
) -> np.ndarray | None:
    """Mean (accel, gyro) (2, 3) if the IMU is not quiet (it vibrates, or its gyro reads a
    bias), the camera is still, the IMU steady and measured velocities (if any) those of a body
    at rest (``velocities_at_rest``) over the span of ``frames``; the mean rate is then the
    gyro bias.

    A quiet IMU is the classic standstill's (``initialization.static_start``), whose velocity
    test stays the plain one: a quiet gyro's mean rate (< 0.02 rad/s) is no bias a lever arm
    shows, and a start marked vibrating lets the smoother take a steady IMU under a still
    camera for rest, which also fits the first half-second of a smooth start (held-out
    urban-car 501 with Doppler: a few Doppler readings of 0.10-0.115 m/s at rest made it such
    a start, VIO RTE 0.76 -> 1.38 mm per frame)."""
    if len(frames) < 2:
        return None
    t0, t1 = frames[0].t_ns, frames[-1].t_ns
    if stream.is_still(
        t0, t1, params.static_gyro_std, params.static_accel_std, gravity=params.imu.gravity
    ):
        return None
    acc, gyr = stream.window(t0, t1)
    if len(gyr) == 0:
        return None
    near = [m.v_body for m in velocities if t0 <= m.t_ns <= t1]
    if not velocities_at_rest(near, gyr.mean(axis=0), params.still_max_lever_arm):
        return None
    if not camera_still(frames, params) or not steady_imu(stream, t0, t1, params):
        return None
    return np.stack([acc.mean(axis=0), gyr.mean(axis=0)])


REST_SPEED = 0.1  # m/s: a measured velocity below this is a body at rest


def velocity_at_rest(m: VelocityMeasurement, sigmas: float = 0.0) -> bool:
    """Whether a measured velocity is that of a body at rest: below :data:`REST_SPEED`.

    With ``sigmas`` above zero, only along the principal axes of its covariance whose sigma is
    below :data:`REST_SPEED` (the sensor tells such a speed from rest there); along the others
    it need only lie within ``sigmas`` of its own sigma. A radar's vertical axis (its elevation
    floor, 0.2 m/s) reads ±0.1-0.33 m/s at rest (arterial-car's stops), which the plain test
    takes for motion, so a quiet IMU at a stop got no standstill factor and the gyro's bias
    went unmeasured."""
    v = np.asarray(m.v_body, float)
    if sigmas <= 0:
        return float(np.linalg.norm(v)) < REST_SPEED
    var, axes = np.linalg.eigh(0.5 * (m.covariance + m.covariance.T))
    along = axes.T @ v
    sigma = np.sqrt(np.maximum(var, 0.0))
    poor = sigma >= REST_SPEED
    return bool(
        np.linalg.norm(along[~poor]) < REST_SPEED
        and np.all(np.abs(along[poor]) < sigmas * sigma[poor])
    )


def velocities_at_rest(
    v_body: Sequence[np.ndarray], mean_rate: np.ndarray, max_lever_arm: float
) -> bool:
    """Whether measured body velocities are those of a body at rest whose gyro reads
    ``mean_rate`` (the bias, at rest): each below 0.1 m/s, or what the sensor's lever arm makes
    of the bias. A radar's body velocity is its own less ``ω × r`` with the measured rate, so at
    rest it reads ``−b × r``: at most ``|b| max_lever_arm`` and perpendicular to ``b``
    (a car's radar 2 m ahead and a 0.08 rad/s yaw bias read 0.16 m/s sideways)."""
    rate = float(np.linalg.norm(mean_rate))
    axis = np.asarray(mean_rate, float) / rate if rate > 0 else np.zeros(3)
    for v in v_body:
        speed = float(np.linalg.norm(v))
        if speed < 0.1:
            continue
        if speed >= 0.1 + rate * max_lever_arm or abs(float(v @ axis)) >= 0.1:
            return False
    return True


def gyro_bias_sigma(stream: ImuStream, t0_ns: int, t1_ns: int, density: float) -> float:
    """Standard error (rad/s) of the mean rate over ``[t0, t1]`` as the gyro-bias prior: the
    datasheet's white noise, or, for a vibrating IMU, the spread of the pieces' means (the
    vibration is not white, so the sample spread over √N would be too optimistic)."""
    seconds = max((t1_ns - t0_ns) / 1e9, 1e-3)
    white = density / np.sqrt(seconds)
    edges = np.linspace(t0_ns, t1_ns, _PIECES + 1).astype(np.int64)
    means = [stream.window(int(a), int(b))[1] for a, b in itertools.pairwise(edges)]
    pieces = np.array([m.mean(axis=0) for m in means if len(m)])
    if len(pieces) < 2:
        return float(white)
    spread = float(pieces.std(axis=0, ddof=1).max()) / np.sqrt(len(pieces))
    return float(max(white, spread))
