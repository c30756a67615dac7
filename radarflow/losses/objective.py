"""The whole training objective on a :class:`~radarflow.model.FlowOutput`.

``L = L_flow + w_trans L_trans + w_seg L_seg`` with ``L_flow = λ_opt L_opt + L_self + L_dyn``
(paper Eqs. 6-9; the segmentation term trains the static score the rigid head weights by).
"""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor, nn

from radarflow.losses.config import LossConfig
from radarflow.losses.flow import FlowLoss
from radarflow.losses.result import LossResult
from radarflow.losses.segmentation import StaticSegmentationLoss
from radarflow.losses.transform import TransformLoss
from radarflow.model import FlowOutput


@dataclass(frozen=True)
class SupervisionTargets:
    """The labeler's pseudo-labels for a batch of frame pairs; None where not available.

    Attributes:
        dt: frame interval in seconds (scalar or (B,)), for the radial displacement loss.
        R: pseudo-ground-truth rotation of ``T_21`` (B, 3, 3).
        t: pseudo-ground-truth translation of ``T_21`` (B, 3).
        pose_weight: (B,) weight of each frame's pose label (0 = none).
        dynamic: (B, N) bool, the labeler's dynamic mask.
        seg_selected: (B, N) bool, points whose static/dynamic label is trusted.
        dyn_flow: (B, N, 3) flow targets of dynamic points.
        dyn_selected: (B, N) bool, points with a dynamic flow target.
        optical_flow: (B, N, 2) optical-flow targets (pixels).
        optical_selected: (B, N) bool, points with an optical-flow target.
        K: camera intrinsics (3, 3) or (B, 3, 3).
        T_cam_radar: radar-to-camera extrinsic (4, 4) or (B, 4, 4).
        confidence: (B, N) per-point confidence for L_dyn, L_opt and L_seg.
    """

    dt: Tensor | float
    R: Tensor | None = None
    t: Tensor | None = None
    pose_weight: Tensor | None = None
    dynamic: Tensor | None = None
    seg_selected: Tensor | None = None
    dyn_flow: Tensor | None = None
    dyn_selected: Tensor | None = None
    optical_flow: Tensor | None = None
    optical_selected: Tensor | None = None
    K: Tensor | None = None
    T_cam_radar: Tensor | None = None
    confidence: Tensor | None = None


class VISCObjective(nn.Module):
    """Every loss of the paper on one model output; returns the total and each term."""

    def __init__(self, config: LossConfig | None = None) -> None:
        super().__init__()
        self.config = config or LossConfig()
        self.flow = FlowLoss(self.config)
        self.transform = TransformLoss()
        self.segmentation = StaticSegmentationLoss()

    def forward(
        self,
        out: FlowOutput,
        pc1: Tensor,
        pc2: Tensor,
        targets: SupervisionTargets,
        mask1: Tensor | None = None,
        mask2: Tensor | None = None,
    ) -> LossResult:
        """Losses of ``out`` for raw clouds ``pc1`` (B, N, 5) and ``pc2`` (B, M, 5)."""
        cfg = self.config
        xyz1, xyz2 = pc1[..., :3], pc2[..., :3]
        flow = self.flow(
            flow=out.flow,
            coarse_flow=out.coarse_flow,
            pc1=xyz1,
            pc2=xyz2,
            radial_velocity=pc1[..., 3],
            dt=targets.dt,
            mask1=mask1,
            mask2=mask2,
            dyn_flow=targets.dyn_flow,
            dyn_selected=targets.dyn_selected,
            optical_flow=targets.optical_flow,
            optical_selected=targets.optical_selected,
            K=targets.K,
            T_cam_radar=targets.T_cam_radar,
            weights=targets.confidence,
        )
        zero = out.flow.new_zeros(())
        trans = zero
        if targets.R is not None and targets.t is not None:
            trans = self.transform(
                out.R, out.t, targets.R, targets.t, xyz1, mask1, targets.pose_weight
            )
        seg = zero
        if targets.dynamic is not None:
            selected = mask1 if targets.seg_selected is None else targets.seg_selected
            seg = self.segmentation(out.static_logit, targets.dynamic, selected, targets.confidence)
        total = flow.total + cfg.trans_weight * trans + cfg.seg_weight * seg
        return LossResult(total, {"flow": flow.total, "trans": trans, "seg": seg, **flow.terms})
