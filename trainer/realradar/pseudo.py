"""Radar-only pseudo-labels of a real pair from its own Doppler (no odometry, no camera).

The labeler's Doppler machinery on one pair: the ego-velocity ``v`` by RANSAC and Cauchy IRLS
(:func:`ego_velocity.estimate_ego_velocity` through :func:`trainer.evaluation.pair_transform`),
the points whose Doppler residual ``|v_r + d · v|`` is under the inlier threshold static and
the rest dynamic. The translation is ``v Δt``. Doppler says nothing about rotation
(``d · (ω × r d) = 0``), so the yaw is the one that best aligns frame 1's static points with
frame 2 (the classical baseline's grid search); roll and pitch are zero (a car on a road, and no
``val`` pair turns by more than 1.3°). ``trans`` is never read: it disagrees with the Doppler by
several m/s on ``train`` (docs/real-radar.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from trainer.data import PairSample, PairTargets
from trainer.evaluation.doppler import DopplerConfig, pair_transform
from trainer.realradar.pairs import RealPair


@dataclass(frozen=True)
class PseudoLabel:
    """Doppler pseudo-label of one pair.

    Attributes:
        T_21: rigid transform (4, 4), frame-1 coordinates into frame 2.
        dynamic: (N,) frame-1 points whose Doppler residual exceeds the inlier threshold.
        velocity: radar velocity (3,) in frame 1, m/s.
    """

    T_21: NDArray[np.float64]
    dynamic: NDArray[np.bool_]
    velocity: NDArray[np.float64]

    @property
    def static_share(self) -> float:
        """Share of frame-1 points the Doppler calls static (0 when the fit failed)."""
        return float(1.0 - self.dynamic.mean()) if len(self.dynamic) else 0.0


def doppler_pseudo_label(pair: RealPair, config: DopplerConfig | None = None) -> PseudoLabel:
    """The pseudo-label of ``pair`` (see the module docstring)."""
    T_21, ego = pair_transform(pair.pc1, pair.pc2, pair.dt, config or DopplerConfig())
    return PseudoLabel(T_21, ~ego.inliers, ego.velocity)


def pseudo_sample(pair: RealPair, label: PseudoLabel, min_static_share: float = 0.2) -> PairSample:
    """``pair`` as a training sample carrying ``label`` as pose and segmentation targets.

    The pose weight is 1, or 0 when fewer than ``min_static_share`` of the points fit the
    Doppler (then the ego-velocity is not trusted, and neither is the segmentation). No dynamic
    flow or optical flow targets: real radar has none.
    """
    n = len(pair.pc1)
    trusted = label.static_share >= min_static_share
    targets = PairTargets(
        T_21=label.T_21,
        pose_weight=1.0 if trusted else 0.0,
        dynamic=label.dynamic.copy(),
        seg_valid=np.full(n, trusted),
        dyn_flow=np.zeros((n, 3), np.float32),
        dyn_valid=np.zeros(n, bool),
        optical_flow=np.zeros((n, 2), np.float32),
        optical_valid=np.zeros(n, bool),
        K=np.eye(3),
        T_cam_radar=np.eye(4),
        confidence=np.ones(n, np.float32),
    )
    return PairSample(pair.name, 0, pair.pc1, pair.pc2, pair.dt, targets)
