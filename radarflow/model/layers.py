"""Point-cloud building blocks in plain torch: set conv and cost volume.

kNN and neighbour gathering live in :mod:`radarflow.neighbours` (L_self uses them too, and
vehicles train with it) and are re-exported here. An ignored neighbour's index is the nearest real
neighbour's (:func:`fill_invalid`): max pooling is blind to a duplicate, so layers need no mask
and ignore those neighbours exactly. (A real point's nearest neighbour in its own cloud is itself,
at distance 0, so it is always there.)

Set-conv layers use the decomposition ``W [x_j - x_i, f_j] = (W_x x_j + W_f f_j) - W_x x_i``: the
first linear layer runs once per point rather than once per (point, neighbour) pair.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from radarflow.neighbours import fill_invalid, gather, knn

__all__ = ["CostVolume", "SetConv", "fill_invalid", "gather", "knn"]


class SetConv(nn.Module):
    """PointNet-style set abstraction without sampling: an MLP on ``[x_j - x_i, f_j]``, max-pooled
    over each point's neighbours ``j`` (FlowNet3D/RaFlow set conv).

    Args:
        in_dim: neighbour feature width.
        hidden: width of the first layer.
        out_dim: output width.
        pos_scale: metres per unit of relative position.
    """

    def __init__(self, in_dim: int, hidden: int, out_dim: int, pos_scale: float) -> None:
        super().__init__()
        self.pos_scale = pos_scale
        self.lin_feat = nn.Linear(in_dim, hidden)
        self.lin_pos = nn.Linear(3, hidden, bias=False)
        self.lin_out = nn.Linear(hidden, out_dim)

    def forward(self, q_xyz: Tensor, ref_xyz: Tensor, ref_feat: Tensor, idx: Tensor) -> Tensor:
        """Features (B, N, out_dim) at ``q_xyz`` (B, N, 3) from ``ref_feat`` (B, M, in_dim).

        ``idx`` (B, N, k) holds each query's neighbours in ``ref``, invalid ones filled.
        """
        h_ref = self.lin_feat(ref_feat) + self.lin_pos(ref_xyz / self.pos_scale)  # (B, M, H)
        h_q = self.lin_pos(q_xyz / self.pos_scale)  # (B, N, H)
        h = torch.relu_(gather(h_ref, idx) - h_q[:, :, None, :])  # (B, N, k, H)
        return torch.relu_(self.lin_out(h)).amax(dim=2)  # (B, N, out)


class CostVolume(nn.Module):
    """Point-to-patch matching cost (FlowNet3D flow embedding): for each frame-1 point ``i`` an
    MLP on ``[f1_i, f2_j, p2_j - p1_i]`` over its nearest frame-2 points ``j``, max-pooled.

    Args:
        feat_dim: point feature width (both frames), also the output width.
        pos_scale: metres per unit of relative position.
    """

    def __init__(self, feat_dim: int, pos_scale: float) -> None:
        super().__init__()
        self.pos_scale = pos_scale
        self.lin_f1 = nn.Linear(feat_dim, feat_dim)
        self.lin_f2 = nn.Linear(feat_dim, feat_dim, bias=False)
        self.lin_pos = nn.Linear(3, feat_dim, bias=False)
        self.lin_out = nn.Linear(feat_dim, feat_dim)

    def forward(
        self, xyz1: Tensor, feat1: Tensor, xyz2: Tensor, feat2: Tensor, idx: Tensor
    ) -> Tensor:
        """Cost features (B, N, feat_dim); ``idx`` (B, N, k) indexes frame 2, invalid filled."""
        h2 = self.lin_f2(feat2) + self.lin_pos(xyz2 / self.pos_scale)  # (B, M, C)
        h1 = self.lin_f1(feat1) - self.lin_pos(xyz1 / self.pos_scale)  # (B, N, C)
        h = torch.relu_(gather(h2, idx) + h1[:, :, None, :])  # (B, N, k, C)
        return torch.relu_(self.lin_out(h)).amax(dim=2)  # (B, N, C)
