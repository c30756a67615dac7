"""RaFlow's self-supervised losses (Ding et al., "Self-Supervised Scene Flow Estimation with 4-D
Automotive Radar", RA-L 2022): soft Chamfer, spatial smoothness and radial displacement.

Constants are those of RaFlow's public code (see :class:`SelfSupervisedConfig`). Unlike that
code, every term honours padding masks, and the means are over real points only.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from radarflow.losses.config import SelfSupervisedConfig
from radarflow.losses.errors import LossInputError
from radarflow.losses.masks import as_weights, check_points, check_same, safe_norm, weighted_mean
from radarflow.losses.result import LossResult
from radarflow.neighbours import gather, knn


def pairwise_sq_dist(a: Tensor, b: Tensor) -> Tensor:
    """Squared distances (B, N, M) between ``a`` (B, N, 3) and ``b`` (B, M, 3), exact near 0."""
    return (a[:, :, None, :] - b[:, None, :, :]).square().sum(dim=-1)  # (B, N, M)


def inlier_density(sq_dist: Tensor, other_w: Tensor, bandwidth: float) -> Tensor:
    """Gaussian kernel density (B, N) of points among the real points of another cloud.

    ``mean_j exp(-d_ij² / 2σ²) / 2.5σ`` (RaFlow's inlier test; 2.5 ≈ √(2π)), from the squared
    distances ``sq_dist`` (B, N, M) and the other cloud's weights ``other_w`` (B, M).
    """
    with torch.no_grad():
        k = torch.exp(-sq_dist / (2.0 * bandwidth**2)) * other_w[:, None, :]  # (B, N, M)
        count = other_w.sum(dim=-1, keepdim=True).clamp_min(1.0)  # (B, 1)
        return k.sum(dim=-1) / count / (2.5 * bandwidth)


class SoftChamferLoss(nn.Module):
    """Soft Chamfer distance between ``pc1 + flow`` and ``pc2`` (RaFlow).

    Each point's squared distance to the nearest point of the other cloud, less a margin ε and
    clipped at 0, counts only if the point is an inlier (kernel density of the unwarped point
    among the other cloud above ζ); the two directions' means over real points are added.
    """

    def __init__(self, config: SelfSupervisedConfig | None = None) -> None:
        super().__init__()
        self.config = config or SelfSupervisedConfig()

    def forward(
        self,
        pc1: Tensor,
        pc2: Tensor,
        flow: Tensor,
        mask1: Tensor | None = None,
        mask2: Tensor | None = None,
    ) -> Tensor:
        """Scalar loss; ``pc1``/``flow`` (B, N, 3), ``pc2`` (B, M, 3), masks (B, N)/(B, M)."""
        check_points(pc1, "SoftChamferLoss: pc1")
        check_points(pc2, "SoftChamferLoss: pc2")
        check_same(pc1, flow, "SoftChamferLoss: pc1 and flow")
        cfg = self.config
        w1 = as_weights(mask1, pc1, "SoftChamferLoss: mask1")
        w2 = as_weights(mask2, pc2, "SoftChamferLoss: mask2")
        with torch.no_grad():
            sq12 = pairwise_sq_dist(pc1, pc2)  # (B, N, M), unwarped
        inlier1 = inlier_density(sq12, w2, cfg.kde_bandwidth) > cfg.inlier_density  # (B, N)
        inlier2 = inlier_density(sq12.mT, w1, cfg.kde_bandwidth) > cfg.inlier_density  # (B, M)
        sq = pairwise_sq_dist(pc1 + flow, pc2)  # (B, N, M)
        inf = torch.tensor(float("inf"), dtype=sq.dtype, device=sq.device)
        d1 = torch.where(w2[:, None, :] > 0, sq, inf).amin(dim=2)  # (B, N)
        d2 = torch.where(w1[:, :, None] > 0, sq, inf).amin(dim=1)  # (B, M)
        d1 = torch.where(torch.isfinite(d1), d1, torch.zeros_like(d1))
        d2 = torch.where(torch.isfinite(d2), d2, torch.zeros_like(d2))
        term1 = torch.relu(d1 - cfg.chamfer_margin) * inlier1
        term2 = torch.relu(d2 - cfg.chamfer_margin) * inlier2
        return weighted_mean(term1, w1) + weighted_mean(term2, w2)


class SpatialSmoothnessLoss(nn.Module):
    """Weighted flow differences between each point and its k nearest neighbours (RaFlow).

    Pair weights are normalised over all real pairs of a frame; a point's term is
    ``n Σ_j w_ij |f_i - f_j|`` (n real points in the frame), averaged over real points.
    """

    def __init__(self, config: SelfSupervisedConfig | None = None) -> None:
        super().__init__()
        self.config = config or SelfSupervisedConfig()

    def forward(self, pc1: Tensor, flow: Tensor, mask1: Tensor | None = None) -> Tensor:
        """Scalar loss; ``pc1``/``flow`` (B, N, 3), ``mask1`` (B, N)."""
        check_points(pc1, "SpatialSmoothnessLoss: pc1")
        check_same(pc1, flow, "SpatialSmoothnessLoss: pc1 and flow")
        cfg = self.config
        w1 = as_weights(mask1, pc1, "SpatialSmoothnessLoss: mask1")
        bool_mask = w1 > 0
        sq, idx, valid = knn(pc1, pc1, bool_mask, cfg.smooth_neighbours, exclude_self=True)
        pair = valid & bool_mask[:, :, None]  # (B, N, k)
        logits = -sq / cfg.smooth_alpha
        if cfg.smooth_kernel == "raflow":
            logits = torch.exp(logits)
        logits = logits.masked_fill(~pair, float("-inf"))
        B, N, k = logits.shape
        flat = logits.reshape(B, N * k)  # (B, N*k), softmax over the frame's pairs
        any_pair = pair.reshape(B, N * k).any(dim=1, keepdim=True)  # (B, 1)
        weights = torch.softmax(torch.where(any_pair, flat, torch.zeros_like(flat)), dim=1)
        weights = (weights * pair.reshape(B, N * k)).reshape(B, N, k)  # (B, N, k)
        diff = safe_norm(gather(flow, idx) - flow[:, :, None, :])  # (B, N, k)
        n_real = bool_mask.sum(dim=1, keepdim=True).to(flow.dtype)  # (B, 1)
        per_point = n_real * (weights * diff).sum(dim=2)  # (B, N)
        return weighted_mean(per_point, w1 * any_pair.to(w1.dtype))


class RadialDisplacementLoss(nn.Module):
    """``mean |f_i · p_i / |p_i| - v_r,i Δt|`` (RaFlow): the flow's radial component must match
    the measured radial velocity (v_r > 0 receding, DESIGN §3) times the frame interval."""

    def forward(
        self,
        pc1: Tensor,
        flow: Tensor,
        radial_velocity: Tensor,
        dt: Tensor | float,
        mask1: Tensor | None = None,
    ) -> Tensor:
        """Scalar loss; ``radial_velocity`` (B, N) m/s, ``dt`` seconds (scalar or (B,))."""
        check_points(pc1, "RadialDisplacementLoss: pc1")
        check_same(pc1, flow, "RadialDisplacementLoss: pc1 and flow")
        if radial_velocity.shape != pc1.shape[:2]:
            raise LossInputError(
                f"RadialDisplacementLoss: radial_velocity shape {tuple(radial_velocity.shape)} "
                f"does not fit {tuple(pc1.shape[:2])}"
            )
        w1 = as_weights(mask1, pc1, "RadialDisplacementLoss: mask1")
        dt_t = torch.as_tensor(dt, dtype=pc1.dtype, device=pc1.device).reshape(-1, 1)  # (B|1, 1)
        unit = pc1 / pc1.norm(dim=-1, keepdim=True).clamp_min(1e-6)  # (B, N, 3)
        radial = (flow * unit).sum(dim=-1)  # (B, N)
        return weighted_mean((radial - radial_velocity * dt_t).abs(), w1)


class SelfSupervisedLoss(nn.Module):
    """RaFlow's ``L_self = w_c L_chamfer + w_s L_smooth + w_r L_radial``."""

    def __init__(self, config: SelfSupervisedConfig | None = None) -> None:
        super().__init__()
        self.config = config or SelfSupervisedConfig()
        self.chamfer = SoftChamferLoss(self.config)
        self.smooth = SpatialSmoothnessLoss(self.config)
        self.radial = RadialDisplacementLoss()

    def forward(
        self,
        pc1: Tensor,
        pc2: Tensor,
        flow: Tensor,
        radial_velocity: Tensor,
        dt: Tensor | float,
        mask1: Tensor | None = None,
        mask2: Tensor | None = None,
    ) -> LossResult:
        """``pc1`` (B, N, 3), ``pc2`` (B, M, 3), ``flow`` (B, N, 3), ``radial_velocity`` (B, N)."""
        cfg = self.config
        chamfer = self.chamfer(pc1, pc2, flow, mask1, mask2)
        smooth = self.smooth(pc1, flow, mask1)
        radial = self.radial(pc1, flow, radial_velocity, dt, mask1)
        total = (
            cfg.chamfer_weight * chamfer + cfg.smooth_weight * smooth + cfg.radial_weight * radial
        )
        return LossResult(total, {"chamfer": chamfer, "smooth": smooth, "radial": radial})
