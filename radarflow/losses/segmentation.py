"""Class-balanced static/dynamic segmentation loss on the model's static score."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.nn import functional

from radarflow.losses.errors import LossInputError
from radarflow.losses.masks import as_weights, combine, weighted_mean


class StaticSegmentationLoss(nn.Module):
    """Binary cross-entropy of the static logit against the labeler's mask, balanced by class:
    the mean over static points and the mean over dynamic points, averaged.

    A class absent from the batch drops out (the other class's mean is returned), and an empty
    batch gives 0, where a per-class ``BCELoss`` of an empty selection would give NaN.
    """

    def forward(
        self,
        static_logit: Tensor,
        dynamic: Tensor,
        mask: Tensor | None = None,
        weights: Tensor | None = None,
    ) -> Tensor:
        """Scalar loss.

        Args:
            static_logit: (B, N) logits of the static probability.
            dynamic: (B, N) bool, the labeler's dynamic mask (True = moving).
            mask: (B, N) bool, real (and labelled) points.
            weights: optional (B, N) confidences >= 0.
        """
        if static_logit.dim() != 2 or dynamic.shape != static_logit.shape:
            raise LossInputError(
                f"StaticSegmentationLoss: logits {tuple(static_logit.shape)} and dynamic mask "
                f"{tuple(dynamic.shape)} must both be (B, N)"
            )
        is_dyn = dynamic.to(static_logit.dtype)
        bce = functional.binary_cross_entropy_with_logits(
            static_logit, 1.0 - is_dyn, reduction="none"
        )
        w = as_weights(combine(mask, weights), static_logit[..., None], "StaticSegmentationLoss")
        w_static, w_dyn = w * (1.0 - is_dyn), w * is_dyn
        present = (w_static.sum() > 0).to(bce.dtype) + (w_dyn.sum() > 0).to(bce.dtype)
        total = weighted_mean(bce, w_static) + weighted_mean(bce, w_dyn)
        return total / torch.clamp_min(present, 1.0)
