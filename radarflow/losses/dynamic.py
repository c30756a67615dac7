"""L_dyn: supervision of the scene flow of dynamic points (paper Eq. 7)."""

from __future__ import annotations

from torch import Tensor, nn

from radarflow.losses.masks import as_weights, check_points, check_same, combine, weighted_mean


class DynamicFlowLoss(nn.Module):
    """``L_dyn = 1/N Σ_{i ∈ D} |f_i - f̂_i|²`` (Eq. 7), over the dynamic points ``D`` that have a
    flow target (from optical flow + RRV + depth); optional per-point confidence weights."""

    def forward(
        self,
        flow_pred: Tensor,
        flow_target: Tensor,
        selected: Tensor,
        weights: Tensor | None = None,
    ) -> Tensor:
        """Scalar loss.

        Args:
            flow_pred: estimated flow (B, N, 3); the paper applies Eq. 7 to the coarse flow.
            flow_target: target flow (B, N, 3); ignored where not selected.
            selected: (B, N) bool, dynamic points with a target (False at padding).
            weights: optional (B, N) confidences >= 0.
        """
        check_points(flow_pred, "DynamicFlowLoss: flow_pred")
        check_same(flow_pred, flow_target, "DynamicFlowLoss: flow_pred and flow_target")
        w = as_weights(combine(selected, weights), flow_pred, "DynamicFlowLoss: selected")
        return weighted_mean((flow_pred - flow_target).square().sum(dim=-1), w)
