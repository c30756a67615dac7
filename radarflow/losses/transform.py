"""L_trans: the rigid-transformation loss (paper Eq. 6)."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from radarflow.losses.errors import LossInputError
from radarflow.losses.masks import as_weights, check_points, safe_norm, weighted_mean


def _check_transform(R: Tensor, t: Tensor, batch: int, name: str) -> None:
    if R.shape != (batch, 3, 3) or t.shape != (batch, 3):
        raise LossInputError(
            f"TransformLoss: {name} must be R (B, 3, 3) and t (B, 3) with B = {batch}, "
            f"got {tuple(R.shape)} and {tuple(t.shape)}"
        )


class TransformLoss(nn.Module):
    """``L_trans = 1/N Σ_i |(R R̂ᵀ - I) s_i + t - t̂|₂`` (Eq. 6).

    ``(R, t)`` is the pseudo-ground-truth ``T_21`` (from the fused VI trajectory and the radar
    extrinsic) and ``(R̂, t̂)`` the model's estimate, both mapping radar frame-1 coordinates
    into frame 2; ``s_i`` are the real points of frame 1, in frame-1 coordinates, and the mean
    is over them. The loss is 0 exactly at ``R̂ = R, t̂ = t``. It is Eq. 6 as printed, which
    differs from the end-point error of the rigid flow, ``|(R - R̂) s_i + t - t̂|``, only by a
    term of second order (rotation error times the inter-frame rotation).
    """

    def forward(
        self,
        R_pred: Tensor,
        t_pred: Tensor,
        R_gt: Tensor,
        t_gt: Tensor,
        pc1: Tensor,
        mask1: Tensor | None = None,
        frame_weight: Tensor | None = None,
    ) -> Tensor:
        """Scalar loss.

        Args:
            R_pred: estimated rotation (B, 3, 3).
            t_pred: estimated translation (B, 3).
            R_gt: pseudo-ground-truth rotation (B, 3, 3).
            t_gt: pseudo-ground-truth translation (B, 3).
            pc1: frame-1 points (B, N, 3).
            mask1: (B, N) real points.
            frame_weight: (B,) weight per frame (0 where no pose label exists).
        """
        check_points(pc1, "TransformLoss: pc1")
        B = pc1.shape[0]
        _check_transform(R_pred, t_pred, B, "the estimate")
        _check_transform(R_gt, t_gt, B, "the target")
        w = as_weights(mask1, pc1, "TransformLoss: mask1")
        if frame_weight is not None:
            if frame_weight.shape != (B,):
                raise LossInputError(f"TransformLoss: frame_weight must be ({B},)")
            w = w * frame_weight.to(w.dtype)[:, None]
        eye = torch.eye(3, dtype=pc1.dtype, device=pc1.device)
        A = R_gt @ R_pred.mT - eye  # (B, 3, 3)
        residual = pc1 @ A.mT + (t_gt - t_pred)[:, None, :]  # (B, N, 3)
        return weighted_mean(safe_norm(residual), w)
