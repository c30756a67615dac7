"""Synthetic drives with a known answer: exact motion, exact IMU, projected landmarks.

The motion is analytic (sums of sinusoids under a smooth start envelope), so position, velocity,
acceleration, attitude and body rate are exact; the IMU is sampled from them and, unless noise
is asked for, integrates back to the motion. Landmarks stand in a corridor around the path and
are projected into a forward-looking pinhole camera to give pre-tracked features.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from odometry.vio import FeatureFrame
from shared.geometry import euler_zyx_to_rot, se3, se3_inv, transform_points
from shared.logs import ImuSeries

GRAVITY = 9.81
#: Camera optical frame in a forward-looking REP-103 mount (z forward, x right, y down).
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
T_BODY_CAMERA = se3(R_BODY_OPTICAL, np.array([0.5, 0.0, 0.3]))


def _smoothstep(t: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, ...]:
    """Quintic 0→1 step over [t0, t1] with its first two derivatives (C², flat ends)."""
    h = t1 - t0
    if h <= 0:
        one = np.ones_like(t)
        return one, np.zeros_like(t), np.zeros_like(t)
    u = np.clip((t - t0) / h, 0.0, 1.0)
    inside = (t > t0) & (t < t1)
    e = u**3 * (10 - 15 * u + 6 * u**2)
    de = np.where(inside, 30 * u**2 * (1 - u) ** 2 / h, 0.0)
    dde = np.where(inside, 60 * u * (1 - u) * (1 - 2 * u) / h**2, 0.0)
    return e, de, dde


@dataclass(frozen=True)
class Motion:
    """An analytic trajectory: sinusoid terms ``amp * sin(freq t + phase)`` per channel.

    Channels are x, y, z, yaw, pitch, roll; ``speed`` adds a forward drift ``speed * t`` along
    the start heading; ``start_s`` holds the vehicle still before a smooth start of
    ``ramp_s`` seconds (0 gives a moving start).
    """

    amp: np.ndarray  # (6, K)
    freq: np.ndarray  # (6, K) rad/s
    phase: np.ndarray  # (6, K)
    speed: float = 0.0
    start_s: float = 0.0
    ramp_s: float = 0.0

    def _channels(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        arg = self.freq[None] * t[:, None, None] + self.phase[None]  # (N, 6, K)
        m = (self.amp * np.sin(arg)).sum(-1)
        dm = (self.amp * self.freq * np.cos(arg)).sum(-1)
        ddm = (-self.amp * self.freq**2 * np.sin(arg)).sum(-1)
        m[:, 0] += self.speed * t
        dm[:, 0] += self.speed
        # subtract the t=0 values so the start pose is the origin with level attitude
        arg0 = self.phase
        m -= (self.amp * np.sin(arg0)).sum(-1)
        if self.start_s > 0 or self.ramp_s > 0:
            tau = np.maximum(t - self.start_s, 0.0)
            e, de, dde = _smoothstep(t, self.start_s, self.start_s + self.ramp_s)
            arg = self.freq[None] * tau[:, None, None] + self.phase[None]
            m = (self.amp * np.sin(arg)).sum(-1) - (self.amp * np.sin(arg0)).sum(-1)
            dm = (self.amp * self.freq * np.cos(arg)).sum(-1)
            ddm = (-self.amp * self.freq**2 * np.sin(arg)).sum(-1)
            m[:, 0] += self.speed * tau
            dm[:, 0] += self.speed
            moving = (t > self.start_s)[:, None]
            dm, ddm = dm * moving, ddm * moving
            e, de, dde = e[:, None], de[:, None], dde[:, None]
            m, dm, ddm = e * m, de * m + e * dm, dde * m + 2 * de * dm + e * ddm
        return m, dm, ddm

    def state(self, t: np.ndarray) -> dict[str, np.ndarray]:
        """Exact pose, velocity, acceleration, body rate and IMU readings at times ``t`` (s)."""
        t = np.asarray(t, dtype=np.float64)
        m, dm, ddm = self._channels(t)
        yaw, pitch, roll = m[:, 3], m[:, 4], m[:, 5]
        dyaw, dpitch, droll = dm[:, 3], dm[:, 4], dm[:, 5]
        R = euler_zyx_to_rot(yaw, pitch, roll)
        sp, cp, sr, cr = np.sin(pitch), np.cos(pitch), np.sin(roll), np.cos(roll)
        omega = np.stack(
            [droll - dyaw * sp, dpitch * cr + dyaw * cp * sr, -dpitch * sr + dyaw * cp * cr], -1
        )
        acc = ddm[:, :3]
        g_w = np.array([0.0, 0.0, -GRAVITY])
        specific = np.einsum("nji,nj->ni", R, acc - g_w)
        return {
            "R": R,
            "p": m[:, :3],
            "v": dm[:, :3],
            "a": acc,
            "omega": omega,
            "accel": specific,
            "T": se3(R, m[:, :3]),
        }


def car_motion(seed: int = 0, static_s: float = 0.0) -> Motion:
    """A road vehicle: ~8 m/s forward, gentle weaving and speed changes, small pitch/roll."""
    rng = np.random.default_rng(seed)
    amp = np.zeros((6, 2))
    freq = np.zeros((6, 2))
    amp[0] = [25.0, 2.0]  # speed changes (~1 m/s² at 0.2 rad/s)
    amp[1] = [20.0, 3.0]  # lateral weaving
    amp[2] = [0.4, 0.1]
    amp[3] = [0.6, 0.15]  # yaw
    amp[4] = [0.02, 0.01]
    amp[5] = [0.02, 0.01]
    freq[:] = [0.2, 0.5]
    phase = rng.uniform(0, 2 * np.pi, (6, 2))
    return Motion(amp, freq, phase, speed=8.0, start_s=static_s, ramp_s=2.0 if static_s else 0.0)


def drone_motion(seed: int = 0, static_s: float = 0.0) -> Motion:
    """A multicopter: slower, 3D, with more attitude excitation."""
    rng = np.random.default_rng(seed)
    amp = np.array([[3.0, 1.0], [4.0, 1.0], [1.5, 0.5], [0.8, 0.2], [0.08, 0.04], [0.08, 0.04]])
    freq = np.array([[0.3, 0.9], [0.25, 0.8], [0.35, 1.1], [0.2, 0.7], [0.6, 1.5], [0.5, 1.3]])
    phase = rng.uniform(0, 2 * np.pi, (6, 2))
    return Motion(amp, freq, phase, speed=2.5, start_s=static_s, ramp_s=1.5 if static_s else 0.0)


@dataclass(frozen=True)
class SyntheticDrive:
    """A drive with its truth."""

    imu: ImuSeries
    frames: list[FeatureFrame]
    T_body_camera: np.ndarray
    gt_t_ns: np.ndarray  # (K,) at camera frames
    gt_poses: np.ndarray  # (K, 4, 4) T_world_body
    gt_v: np.ndarray  # (K, 3)
    motion: Motion
    accel_bias: np.ndarray
    gyro_bias: np.ndarray


def make_drive(
    motion: Motion,
    seconds: float = 10.0,
    imu_hz: float = 200.0,
    camera_hz: float = 10.0,
    pixel_sigma: float = 0.0,
    focal: float = 500.0,
    accel_noise: float = 0.0,
    gyro_noise: float = 0.0,
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0),
    landmarks: int = 1500,
    max_features: int = 200,
    seed: int = 0,
    start_ns: int = 1_000_000_000_000,
) -> SyntheticDrive:
    """Sample IMU and features of ``motion`` for ``seconds``; noise arguments are densities/σ."""
    rng = np.random.default_rng(seed)
    n_imu = round(seconds * imu_hz) + 1
    t_imu = np.arange(n_imu) / imu_hz
    s = motion.state(t_imu)
    ba, bg = np.asarray(accel_bias, float), np.asarray(gyro_bias, float)
    accel = s["accel"] + ba + rng.normal(0, accel_noise * np.sqrt(imu_hz), (n_imu, 3))
    gyro = s["omega"] + bg + rng.normal(0, gyro_noise * np.sqrt(imu_hz), (n_imu, 3))
    t_imu_ns = start_ns + np.round(t_imu * 1e9).astype(np.int64)
    imu = ImuSeries(t_imu_ns, accel, gyro)

    n_cam = int(np.floor(seconds * camera_hz)) + 1
    t_cam = np.arange(n_cam) / camera_hz
    c = motion.state(t_cam)
    # landmarks in a corridor along the path (and past both ends, so the view never empties)
    anchor = motion.state(rng.uniform(-3.0, seconds + 6.0, landmarks))["p"]
    side = rng.choice([-1.0, 1.0], landmarks)
    lateral = side * rng.uniform(4.0, 25.0, landmarks)
    heading = rng.uniform(0, 2 * np.pi, landmarks)
    pts = anchor + np.stack(
        [
            np.cos(heading) * rng.uniform(-30, 30, landmarks) - np.sin(heading) * lateral,
            np.sin(heading) * rng.uniform(-30, 30, landmarks) + np.cos(heading) * lateral,
            rng.uniform(-2.0, 8.0, landmarks),
        ],
        -1,
    )
    half_w, half_h = 320.0 / focal, 240.0 / focal
    frames = []
    last_seen = np.full(landmarks, -10)
    track_of = np.arange(landmarks)
    next_id = landmarks
    for k in range(n_cam):
        T_wc = c["T"][k] @ T_BODY_CAMERA
        pc = transform_points(se3_inv(T_wc), pts)
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = pc[:, :2] / z[:, None]
        vis = (z > 1.0) & (z < 60.0) & (np.abs(xy[:, 0]) < half_w) & (np.abs(xy[:, 1]) < half_h)
        idx = np.flatnonzero(vis)[:max_features]  # lowest ids first: tracks persist
        for j in idx:
            if last_seen[j] != k - 1:
                track_of[j] = next_id
                next_id += 1
        last_seen[idx] = k
        obs = xy[idx] + rng.normal(0, pixel_sigma / focal, (len(idx), 2))
        frames.append(
            FeatureFrame(int(start_ns + round(t_cam[k] * 1e9)), track_of[idx].astype(np.int64), obs)
        )
    t_cam_ns = start_ns + np.round(t_cam * 1e9).astype(np.int64)
    return SyntheticDrive(imu, frames, T_BODY_CAMERA, t_cam_ns, c["T"], c["v"], motion, ba, bg)
