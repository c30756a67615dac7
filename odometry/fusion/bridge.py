"""Stage (b) for a causal VIO: its velocity and the IMU bridge each step, its positions anchor.

A causal fixed-lag VIO reports each keyframe as its window solve had it at that keyframe's
time, so the difference of two reported positions carries whatever the second solve moved
the first by: its increments are heavy-tailed (on the calibration drives a median NIS of 1
against a mean of 34–87 without Doppler). The velocity it reports does not jump that way, and
the IMU measures the motion between two keyframes well for a tenth of a second. So each step's
increment is bridged from the state the VIO had at the step's start (velocity, attitude, bias)
with the IMU's preintegration, ``v_k dt + ½ g dt² + R_k Δp_k``; where the learned odometer's
translation agrees with it within ``gate`` σ (per axis) the two are averaged by information.
A Kalman filter propagates with those increments (``P ← P + W``) and updates with the VIO's
positions (:func:`odometry.fusion.fuse_positions`, independent errors), so the fused track
follows the VIO over seconds and the bridged steps from frame to frame. It runs forward only
by default: each fused position from the data up to its keyframe's time (causal, no lag), as
the paper's loose fusion runs. ``smooth=True`` adds the backward (RTS) pass over the whole log,
a hindsight variant kept for comparison; the causal setting does not use it.
"""

from __future__ import annotations

import numpy as np

from odometry.fusion.errors import FusionInputError
from odometry.fusion.loose import FusedTrack, fuse_positions
from odometry.fusion.tight import kinematic_terms
from odometry.vio import ImuNoise
from shared.logs import ImuSeries

DEFAULT_GATE = 3.0


def bridged_steps(
    imu: ImuSeries,
    t_ns: np.ndarray,
    T_world_body: np.ndarray,
    velocity: np.ndarray,
    accel_bias: np.ndarray,
    gyro_bias: np.ndarray,
    noise: ImuNoise | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Increments ``p_{k+1} − p_k`` (K - 1, 3) from keyframe ``k``'s velocity, attitude and
    bias and the IMU between the two keyframes, with each step's ``dt`` (K - 1,) in seconds.

    Raises:
        FusionInputError: fewer than two keyframes or mismatched lengths.
    """
    K = len(t_ns)
    shapes = (T_world_body.shape, velocity.shape, accel_bias.shape, gyro_bias.shape)
    if K < 2 or shapes != ((K, 4, 4), (K, 3), (K, 3), (K, 3)):
        raise FusionInputError(f"bridged steps: {K} keyframes with state shapes {shapes}")
    dt, rhs, _ = kinematic_terms(imu, t_ns, T_world_body, accel_bias, gyro_bias, noise)
    return velocity[:-1] * dt[:, None] + rhs[:, :3], dt


def fuse_bridged(
    vio_position: np.ndarray,
    bridged: np.ndarray,
    bridged_var: np.ndarray,
    network: np.ndarray,
    network_var: np.ndarray,
    position_sigma_m: float,
    gate: float = DEFAULT_GATE,
    smooth: bool = False,
) -> tuple[FusedTrack, np.ndarray]:
    """Fuse bridged increments (and the network's where they agree) with the VIO's positions.

    Args:
        vio_position: (K, 3) the VIO's reported positions.
        bridged: (K - 1, 3) bridged increments (:func:`bridged_steps`), ``bridged_var`` their
            variance per world axis (K - 1, 3).
        network: (K - 1, 3) the odometer's translations, ``network_var`` their variance per
            world axis (K - 1, 3; not finite or not positive: not usable).
        position_sigma_m: std of a VIO position against the bridged track (its slow drift
            and jumps).
        gate: a network axis off the bridged one by more than ``gate`` σ of both is left out
            there.
        smooth: also run the backward (RTS) pass: each position then depends on the whole
            log (hindsight). False (the default): forward filter only, causal.

    Returns:
        The fused track and the variance of each fused increment (K - 1, 3).

    Raises:
        FusionInputError: mismatched shapes, non-positive variances or sigma.
    """
    K = len(vio_position)
    steps = (bridged.shape, bridged_var.shape, network.shape, network_var.shape)
    if vio_position.shape != (K, 3) or any(s != (K - 1, 3) for s in steps):
        raise FusionInputError(f"bridged fusion: {K} positions with step shapes {steps}")
    if not (bridged_var > 0).all() or not position_sigma_m > 0:
        raise FusionInputError("bridged fusion: variances and position sigma must be positive")
    ok = np.isfinite(network) & np.isfinite(network_var) & (network_var > 0)
    net_var = np.where(ok, network_var, 1.0)
    net = np.where(ok, network, 0.0)
    ok &= (net - bridged) ** 2 <= gate**2 * (net_var + bridged_var)
    w_bridge, w_net = 1.0 / bridged_var, np.where(ok, 1.0 / net_var, 0.0)
    step_var = 1.0 / (w_bridge + w_net)
    step = step_var * (w_bridge * bridged + w_net * net)
    inertial = vio_position[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(step, axis=0)])
    W = step_var[:, :, None] * np.eye(3)
    R = np.repeat(np.eye(3)[None] * position_sigma_m**2, K, axis=0)
    fused = fuse_positions(inertial, vio_position, W, R, smooth=smooth, errors="independent")
    return fused, step_var
