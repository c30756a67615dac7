"""A depth camera aligned with the colour camera (for the cross-modal baseline only).

Samples the camera's depth buffer on a ``grid`` of pixels and returns points in the camera
optical frame. Returns inside ``[min_range, max_range]`` survive with probability
``(1 - dropout) exp(-2 beta z)`` (two-way smoke transmittance, so most are lost in dense smoke),
get depth noise ``sigma_z = a z² + b`` (stereo-like), and in smoke a share
``smoke_backscatter * density`` of pixels return the smoke itself within 2 m.
"""

from __future__ import annotations

import numpy as np

from sim.config import CameraConfig, DepthConfig, SmokeConfig
from sim.renderer import linear_depth

F32 = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy


def depth_points(
    depth_buffer: F32,
    camera: CameraConfig,
    config: DepthConfig,
    smoke: SmokeConfig,
    rng: np.random.Generator,
) -> F32:
    """Noisy points (N, 3) float32 in the optical frame from the (H, W) raw depth buffer."""
    h, w = depth_buffer.shape
    cols, rows = config.grid
    u = ((np.arange(cols) + 0.5) * w / cols).astype(int)
    v = ((np.arange(rows) + 0.5) * h / rows).astype(int)
    uu, vv = np.meshgrid(u, v)
    z = linear_depth(depth_buffer[vv, uu], camera.near_m, camera.far_m).astype(np.float64).ravel()
    uu, vv = uu.ravel().astype(np.float64), vv.ravel().astype(np.float64)
    keep = np.isfinite(z) & (z >= config.min_range_m) & (z <= config.max_range_m)
    z = np.where(keep, z, 0.0)  # sky and out-of-range pixels carry no depth
    survive = (1.0 - config.dropout) * np.exp(-2.0 * smoke.extinction * z)
    keep &= rng.random(z.shape) < survive
    z = z + rng.normal(0.0, 1.0, z.shape) * (config.noise_quadratic * z * z + config.noise_floor_m)
    spurious = rng.random(z.shape) < config.smoke_backscatter * smoke.density
    z = np.where(spurious, rng.uniform(config.min_range_m, 2.0, z.shape), z)
    keep = (keep | spurious) & (z > 0)
    K = camera.intrinsics()
    z, uu, vv = z[keep], uu[keep], vv[keep]
    pts = np.stack([(uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z, z], -1)
    return pts.astype(np.float32)
