"""The Doppler-plus-alignment ego-motion of a radar frame pair (no learning).

For a static point at direction ``d`` (unit vector from the radar), the measured radial velocity
is ``v_r = -d · v`` with ``v`` the radar's own velocity in its frame (v_r > 0 receding, DESIGN
§3); the rotation adds nothing to ``v_r`` because ``d · (ω × r d) = 0``. ``v`` is found by
RANSAC over minimal 3-point solves, then refined by iteratively reweighted least squares
(Cauchy weights) on the inliers. Moving points, ghosts and clutter are the outliers.

The pair transform follows from ``v`` and the frame interval: the radar moves ``v Δt`` in frame
1, so ``T_12 = (R_12, v Δt)`` and ``T_21 = T_12⁻¹``. Doppler says nothing about rotation:
``R_12`` is the identity unless ``yaw_search`` is on, which picks the yaw (a grid search) that
best aligns the two clouds (a truncated nearest-neighbour distance).

This is the classical baseline's ego-motion (``trainer.evaluation`` scores it as a method) and
the rigid prior of :class:`~radarflow.model.network.RadarFlowNet` with
``ModelConfig.rigid_prior == "doppler"``: one implementation, pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ego_velocity import estimate_ego_velocity
from shared.geometry import se3, se3_inv, so3_exp

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class DopplerConfig:
    """Constants of the Doppler ego-velocity fit.

    Attributes:
        inlier_mps: |v_r + d · v| below which a point counts as static (m/s).
        iterations: RANSAC minimal samples.
        irls_steps: reweighting steps after RANSAC.
        yaw_search_deg: half-width of the yaw grid (0 disables the search).
        yaw_step_deg: step of the yaw grid.
        align_cap_m: nearest-neighbour distance cap of the yaw alignment cost.
        seed: RANSAC's random seed (the baseline is deterministic).
    """

    inlier_mps: float = 0.25
    iterations: int = 60
    irls_steps: int = 5
    yaw_search_deg: float = 4.0
    yaw_step_deg: float = 0.1
    align_cap_m: float = 1.0
    seed: int = 0


@dataclass(frozen=True)
class EgoEstimate:
    """The Doppler fit of one frame: radar velocity (3,) in its own frame, and the inliers."""

    velocity: FloatArray
    inliers: NDArray[np.bool_]


def doppler_velocity(points: NDArray[np.floating], config: DopplerConfig) -> EgoEstimate:
    """Robust fit of ``v_r = -d · v`` over one cloud (N, 5) ``(x, y, z, v_r, rcs)``.

    The estimator is :func:`ego_velocity.estimate_ego_velocity` (RANSAC, inlier refit, Cauchy
    IRLS); a cloud that does not determine ``v`` gives zero velocity and no inliers.
    """
    ego = estimate_ego_velocity(
        points,
        threshold=config.inlier_mps,
        min_inliers=3,
        min_inlier_share=0.0,
        iterations=config.iterations,
        irls_steps=config.irls_steps,
        seed=config.seed,
    )
    if ego is None:
        return EgoEstimate(np.zeros(3), np.zeros(len(points), dtype=bool))
    return EgoEstimate(np.asarray(ego.v_radar, dtype=np.float64), ego.inliers)


def align_cost(src: FloatArray, dst: FloatArray, cap: float) -> float:
    """Mean of ``min(d², cap²)``, ``d`` the distance of each ``src`` point to its nearest ``dst``.

    Summed axis by axis in the order ``.sum(-1)`` adds them (bit-identical to it), without the
    (N, M, 3) temporary: four times faster, and the yaw search is most of the prior's time.
    """
    d2 = (src[:, None, 0] - dst[None, :, 0]) ** 2
    d2 += (src[:, None, 1] - dst[None, :, 1]) ** 2
    d2 += (src[:, None, 2] - dst[None, :, 2]) ** 2
    return float(np.minimum(d2.min(axis=1), cap * cap).mean())


def pair_transform(
    pc1: NDArray[np.floating], pc2: NDArray[np.floating], dt: float, config: DopplerConfig
) -> tuple[FloatArray, EgoEstimate]:
    """``T_21`` (4, 4) of a frame pair from frame 1's Doppler (and a yaw search), and the fit."""
    ego = doppler_velocity(pc1, config)
    t_12 = ego.velocity * dt
    best_R = np.eye(3)
    if config.yaw_search_deg > 0 and len(pc1) and len(pc2):
        src = np.asarray(pc1, np.float64)[ego.inliers, :3]
        dst = np.asarray(pc2, np.float64)[:, :3]
        if len(src) >= 3:
            best_yaw, best = 0.0, np.inf
            half, fine = config.yaw_search_deg, config.yaw_step_deg
            coarse = np.arange(-half, half + 1e-9, 5 * fine)  # then a fine grid around the best
            for stage in range(2):
                grid = coarse if stage == 0 else best_yaw + np.arange(-5 * fine, 5.01 * fine, fine)
                for yaw in grid:
                    R_12 = so3_exp(np.array([0.0, 0.0, np.radians(yaw)]))
                    T = se3_inv(se3(R_12, t_12))  # T_21 candidate
                    cost = align_cost(src @ T[:3, :3].T + T[:3, 3], dst, config.align_cap_m)
                    if cost < best:
                        best, best_yaw, best_R = cost, float(yaw), R_12
    return se3_inv(se3(best_R, t_12)), ego
