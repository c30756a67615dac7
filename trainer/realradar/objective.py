"""The fine-tuning objective on real pairs.

``L = L_self + w_pseudo L_pose(pseudo) + w_seg L_seg(pseudo) + w_trans L_trans(trans)``:
``L_self`` is RaFlow's self-supervised loss on the final flow; ``L_pose`` the paper's Eq. 6
against the Doppler pseudo-label's ``T_21`` (:mod:`.pseudo`) and ``L_seg`` the class-balanced
segmentation loss against its static/dynamic split, so the rigid and static heads learn on
real points; ``L_trans`` is Eq. 6 against ``T_21 = inv(trans)`` (the recorded odometry).
A batch without pseudo-labels leaves ``L_pose`` and ``L_seg`` at 0.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import Tensor, nn

from radarflow.losses import (
    LossResult,
    SelfSupervisedConfig,
    SelfSupervisedLoss,
    StaticSegmentationLoss,
    TransformLoss,
)
from radarflow.model import FlowOutput
from trainer.data import Batch, collate
from trainer.realradar.pairs import RealPair
from trainer.realradar.pseudo import PseudoLabel, pseudo_sample


@dataclass(frozen=True)
class RealBatch:
    """Padded clouds of some pairs (:class:`trainer.data.Batch`, pseudo-labels as its targets
    when given) and their ``inv(trans)`` targets."""

    batch: Batch
    R: Tensor  # (B, 3, 3)
    t: Tensor  # (B, 3)

    def to(self, device: torch.device | str) -> RealBatch:
        return RealBatch(self.batch.to(device), self.R.to(device), self.t.to(device))


def real_batch(
    pairs: Sequence[RealPair],
    max_points: int | None = None,
    labels: Sequence[PseudoLabel] | None = None,
) -> RealBatch:
    """Pad ``pairs`` into one batch (clouds cut to ``max_points``), with ``labels`` as targets."""
    if labels is not None and len(labels) != len(pairs):
        raise ValueError(f"real_batch: {len(pairs)} pairs but {len(labels)} pseudo-labels")
    samples = [
        p.sample() if labels is None else pseudo_sample(p, labels[i]) for i, p in enumerate(pairs)
    ]
    if max_points is not None:
        samples = [s.truncated(max_points) for s in samples]
    batch = collate(samples)
    T = np.stack([p.T_21 for p in pairs])  # (B, 4, 4)
    R = torch.from_numpy(T[:, :3, :3]).to(torch.float32)
    t = torch.from_numpy(T[:, :3, 3]).to(torch.float32)
    return RealBatch(batch, R, t)


class RealObjective(nn.Module):
    """The module docstring's ``L``; ``terms`` holds ``self``, ``pose``, ``seg``, ``trans`` and
    L_self's own terms."""

    def __init__(
        self,
        trans_weight: float = 1.0,
        self_config: SelfSupervisedConfig | None = None,
        pseudo_weight: float = 0.0,
        seg_weight: float = 0.0,
    ) -> None:
        super().__init__()
        self.trans_weight = trans_weight
        self.pseudo_weight = pseudo_weight
        self.seg_weight = seg_weight
        self.self_config = self_config or SelfSupervisedConfig()
        self.self_supervised = SelfSupervisedLoss(self.self_config)
        self.transform = TransformLoss()
        self.segmentation = StaticSegmentationLoss()

    def forward(self, out: FlowOutput, rb: RealBatch) -> LossResult:
        """The losses of ``out`` on the batch it was computed from."""
        b = rb.batch
        xyz1, xyz2 = b.pc1[..., :3], b.pc2[..., :3]
        ls = self.self_supervised(xyz1, xyz2, out.flow, b.pc1[..., 3], b.dt, b.mask1, b.mask2)
        lt = self.transform(out.R, out.t, rb.R, rb.t, xyz1, b.mask1)
        lp = ls.total.new_zeros(())
        lseg = ls.total.new_zeros(())
        tg = b.targets
        if tg is not None and tg.R is not None and tg.t is not None and tg.dynamic is not None:
            lp = self.transform(out.R, out.t, tg.R, tg.t, xyz1, b.mask1, tg.pose_weight)
            lseg = self.segmentation(out.static_logit, tg.dynamic, tg.seg_selected)
        total = ls.total + self.trans_weight * lt + self.pseudo_weight * lp + self.seg_weight * lseg
        terms = {"self": ls.total, "pose": lp, "seg": lseg, "trans": lt, **ls.terms}
        return LossResult(total, terms)

    def to_dict(self) -> dict[str, object]:
        """For checkpoint manifests."""
        return {
            "kind": "L_self + pseudo_weight * L_pose + seg_weight * L_seg + trans_weight * L_trans",
            "trans_weight": self.trans_weight,
            "pseudo_weight": self.pseudo_weight,
            "seg_weight": self.seg_weight,
            "self_supervised": asdict(self.self_config),
        }
