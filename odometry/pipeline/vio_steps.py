"""How well the VIO knows each keyframe increment: the step covariance ``W_k`` of stage (b).

The back end's own marginals are per pose, not per increment, so the increment's variance is
rebuilt here from what the VIO had at each step and from its own noise model: a linear
covariance analysis of the same smoother, one axis at a time. Per keyframe the state is
position, velocity, accelerometer bias, tilt and gyro bias; between keyframes the IMU
propagates it with the VIO's noise densities and bias random walks (``VioParams.imu``), a tilt
error leaking gravity into the horizontal axes; where the camera saw both ends of a step, a
relative position (``camera_sigma_m``) and relative rotation measurement tie them; a radar
Doppler velocity measures the velocity of the keyframe nearest to it (its own covariance in
world axes). The log is smoothed with hindsight, as the VIO is, so a camera-blind stretch is
bridged from both ends: a single dropped frame with Doppler stays at millimetres, a long
IMU-only stretch grows towards its middle.

The model ignores what it cannot see from outside the back end (rejected velocities,
standstill factors, feature geometry), so one ``scale`` — fitted against ground truth on
calibration drives (``bench/calibrate_vio_steps.py``) — multiplies it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from odometry.vio import ImuNoise, VelocityMeasurement, VioParams, VioTrajectory

StepKind = str  # "seen" | "blind_velocity" | "blind_imu"
_P, _V, _BA, _TH, _BG, _L = range(6)  # position, velocity, accel bias, tilt, gyro bias, scale
_N = 6
_TILT_PRIOR_RAD = 0.02  # the first pose's roll/pitch prior in the smoother
_SCALE_PRIOR = 0.1  # the camera's scale before any acceleration or velocity fixed it


def step_kinds(vio: VioTrajectory, velocities: Sequence[VelocityMeasurement]) -> np.ndarray:
    """(K - 1,) per increment: ``seen`` (camera at both ends), ``blind_velocity`` (an end is
    blind, a Doppler velocity is near) or ``blind_imu``."""
    seen = ~vio.blind_steps()
    near = _velocity_counts(vio.t_ns, velocities)
    has_v = (near[:-1] + near[1:]) > 0
    return np.where(seen, "seen", np.where(has_v, "blind_velocity", "blind_imu"))


def vio_step_variance(
    vio: VioTrajectory,
    velocities: Sequence[VelocityMeasurement],
    params: VioParams,
    camera_sigma_m: float,
    scale_drift: float,
    accel_walk: float = 0.0,
    scale: float = 1.0,
) -> np.ndarray:
    """(K - 1, 3) variance (m²) of each VIO increment along the world axes x, y, z.

    Args:
        vio: the back end's keyframes (times, poses, blind intervals, init mode).
        velocities: the body velocity measurements the back end was given (empty: none).
        params: the back end's tuning (IMU noise model, feature noise).
        camera_sigma_m: std of the relative position the camera gives over one step, once
            its scale is known.
        scale_drift: random walk of the camera's scale error (1/√s): monocular vision
            measures directions, the IMU's accelerations (or a Doppler velocity) its scale.
        accel_walk: random walk (m/s²/√s) of an acceleration error that the VIO's IMU noise
            model lacks; it matters only where the camera is blind.
        scale: multiplies every variance (the calibration).
    """
    K = len(vio.t_ns)
    if K < 2:
        return np.zeros((0, 3))
    seen = ~vio.blind_steps()
    dt = np.diff(vio.t_ns) / 1e9
    steps = np.diff(vio.positions, axis=0)
    info = _velocity_information(vio, velocities)
    out = np.zeros((K - 1, 3))
    for axis in range(3):
        out[:, axis] = _increment_variance(
            dt,
            seen,
            steps[:, axis],
            info[:, axis],
            params,
            (camera_sigma_m, scale_drift, accel_walk),
            vio,
            tilt=axis < 2,
        )
    return scale * out


def _velocity_counts(t_ns: np.ndarray, velocities: Sequence[VelocityMeasurement]) -> np.ndarray:
    """Measurements assigned to each keyframe (the nearest one in time)."""
    out = np.zeros(len(t_ns), int)
    if velocities:
        np.add.at(out, _nearest(t_ns, np.array([m.t_ns for m in velocities], np.int64)), 1)
    return out


def _nearest(t_ns: np.ndarray, at: np.ndarray) -> np.ndarray:
    j = np.clip(np.searchsorted(t_ns, at), 1, len(t_ns) - 1)
    return np.where(at - t_ns[j - 1] <= t_ns[j] - at, j - 1, j)


def _velocity_information(
    vio: VioTrajectory, velocities: Sequence[VelocityMeasurement]
) -> np.ndarray:
    """(K, 3) per keyframe, the information (s²/m²) along each world axis of the velocities
    measured nearest to it."""
    out = np.zeros((len(vio.t_ns), 3))
    if not velocities:
        return out
    idx = _nearest(vio.t_ns, np.array([m.t_ns for m in velocities], np.int64))
    for k, m in zip(idx.tolist(), velocities, strict=True):
        R = vio.T_world_body[k, :3, :3]
        out[k] += 1.0 / np.diag(R @ m.covariance @ R.T)
    return out


def _increment_variance(
    dt: np.ndarray,
    seen: np.ndarray,
    steps: np.ndarray,
    velocity_info: np.ndarray,
    params: VioParams,
    noise: tuple[float, float, float],
    vio: VioTrajectory,
    tilt: bool,
) -> np.ndarray:
    """Var(p_{k+1} − p_k) along one axis from the smoothed (all-data) covariance; ``noise``:
    camera step sigma, scale drift, unmodelled acceleration walk."""
    imu = params.imu
    camera_sigma_m, scale_drift, accel_walk = noise
    K = len(dt) + 1
    D = np.zeros((K, _N, _N))
    A = np.zeros((K - 1, _N, _N))
    v0 = params.zero_velocity_sigma if vio.init_mode == "static" else 0.1
    bg0 = imu.gyro_bias_prior_sigma
    if vio.init_mode == "static":
        bg0 = imu.gyro_noise_density / math.sqrt(params.init_window_s)
    prior = np.array([1e-3, v0, imu.accel_bias_prior_sigma, _TILT_PRIOR_RAD, bg0, _SCALE_PRIOR])
    D[0] += np.diag(prior**-2.0)
    rotation_sigma = params.feature_sigma / math.sqrt(max(params.min_tracked_features, 1))
    transitions: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    for k in range(K - 1):
        key = round(float(dt[k]), 4)
        if key not in transitions:
            transitions[key] = _transition(key, imu, scale_drift, accel_walk, tilt)
        Phi, Q_inv = transitions[key]
        D[k] += Phi.T @ Q_inv @ Phi
        D[k + 1] += Q_inv
        A[k] -= Phi.T @ Q_inv
        if seen[k]:  # the camera's step: p_{k+1} − p_k − λ_k Δp_k, and its rotation
            a, b = np.zeros(_N), np.zeros(_N)
            a[_P], a[_L], b[_P] = -1.0, -steps[k], 1.0
            _add_factor(D, A, k, a, b, camera_sigma_m**-2.0)
            a, b = np.zeros(_N), np.zeros(_N)
            a[_TH], b[_TH] = -1.0, 1.0
            _add_factor(D, A, k, a, b, rotation_sigma**-2.0)
        D[k, _V, _V] += velocity_info[k]
    D[K - 1, _V, _V] += velocity_info[K - 1]
    diag, cross = block_tridiagonal_inverse(D, A)
    return np.asarray(diag[1:, _P, _P] + diag[:-1, _P, _P] - 2.0 * cross[:, _P, _P])


def _add_factor(
    D: np.ndarray, A: np.ndarray, k: int, a: np.ndarray, b: np.ndarray, weight: float
) -> None:
    """A scalar measurement ``a·x_k + b·x_{k+1}`` with information ``weight``."""
    D[k] += weight * np.outer(a, a)
    D[k + 1] += weight * np.outer(b, b)
    A[k] += weight * np.outer(a, b)


def _transition(
    dt: float, imu: ImuNoise, scale_drift: float, accel_walk: float, tilt: bool
) -> tuple[np.ndarray, np.ndarray]:
    """Discrete transition Φ and inverse process covariance Q⁻¹ over ``dt`` (Van Loan; the
    system is nilpotent, so the exponential series is finite and exact)."""
    g = imu.gravity
    F = np.zeros((_N, _N))
    F[_P, _V] = 1.0
    F[_V, _BA] = -1.0
    F[_V, _TH] = g if tilt else 0.0
    F[_TH, _BG] = -1.0
    q = np.zeros(_N)
    q[_V] = imu.accel_noise_density**2
    q[_BA] = imu.accel_bias_random_walk**2 + accel_walk**2
    q[_TH] = imu.gyro_noise_density**2
    q[_BG] = imu.gyro_bias_random_walk**2
    q[_L] = scale_drift**2
    M = np.zeros((2 * _N, 2 * _N))
    M[:_N, :_N] = -F * dt
    M[:_N, _N:] = np.diag(q) * dt
    M[_N:, _N:] = F.T * dt
    E = np.eye(2 * _N)
    term = np.eye(2 * _N)
    for n in range(1, 2 * _N + 1):
        term = term @ M / n
        E = E + term
    Phi = E[_N:, _N:].T
    Q = Phi @ E[:_N, _N:]
    Q = 0.5 * (Q + Q.T)
    Q[_P, _P] += imu.integration_sigma**2 * dt
    return Phi, np.linalg.inv(Q)


def block_tridiagonal_inverse(D: np.ndarray, A: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Diagonal blocks and first super-diagonal blocks of the inverse of a symmetric positive
    definite block-tridiagonal matrix (diagonal blocks ``D[k]``, ``A[k]`` at ``(k, k+1)``), in
    O(K): a forward Schur-complement sweep, then a backward one."""
    K = len(D)
    S_inv = np.zeros_like(D)
    S = D[0]
    S_inv[0] = np.linalg.inv(S)
    for k in range(1, K):
        S = D[k] - A[k - 1].T @ S_inv[k - 1] @ A[k - 1]
        S_inv[k] = np.linalg.inv(S)
    diag = np.zeros_like(D)
    cross = np.zeros_like(A)
    diag[K - 1] = S_inv[K - 1]
    for k in range(K - 2, -1, -1):
        G = S_inv[k] @ A[k]
        cross[k] = -G @ diag[k + 1]
        diag[k] = S_inv[k] + G @ diag[k + 1] @ G.T
    return diag, cross
