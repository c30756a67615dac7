"""The fine-tuning objective on real pairs: ``L_self + w_trans L_trans`` with ``trans`` as target.

``L_self`` is RaFlow's self-supervised loss on the final flow and ``L_trans`` the paper's Eq. 6
against ``T_21 = inv(trans)`` (the recorded odometry). Real pairs have no dynamic, optical-flow
or segmentation labels, so no other term applies.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import Tensor, nn

from radarflow.losses import LossResult, SelfSupervisedConfig, SelfSupervisedLoss, TransformLoss
from radarflow.model import FlowOutput
from trainer.data import Batch, collate
from trainer.realradar.pairs import RealPair


@dataclass(frozen=True)
class RealBatch:
    """Padded clouds of some pairs (:class:`trainer.data.Batch`) and their ``T_21`` targets."""

    batch: Batch
    R: Tensor  # (B, 3, 3)
    t: Tensor  # (B, 3)

    def to(self, device: torch.device | str) -> RealBatch:
        return RealBatch(self.batch.to(device), self.R.to(device), self.t.to(device))


def real_batch(pairs: Sequence[RealPair], max_points: int | None = None) -> RealBatch:
    """Pad ``pairs`` into one batch (clouds cut to ``max_points``)."""
    batch = collate([p.sample(max_points) for p in pairs])
    T = np.stack([p.T_21 for p in pairs])  # (B, 4, 4)
    R = torch.from_numpy(T[:, :3, :3]).to(torch.float32)
    t = torch.from_numpy(T[:, :3, 3]).to(torch.float32)
    return RealBatch(batch, R, t)


class RealObjective(nn.Module):
    """``L = L_self + trans_weight · L_trans``; ``terms`` holds ``self``, ``trans`` and L_self's."""

    def __init__(
        self, trans_weight: float = 1.0, self_config: SelfSupervisedConfig | None = None
    ) -> None:
        super().__init__()
        self.trans_weight = trans_weight
        self.self_config = self_config or SelfSupervisedConfig()
        self.self_supervised = SelfSupervisedLoss(self.self_config)
        self.transform = TransformLoss()

    def forward(self, out: FlowOutput, rb: RealBatch) -> LossResult:
        """The losses of ``out`` on the batch it was computed from."""
        b = rb.batch
        xyz1, xyz2 = b.pc1[..., :3], b.pc2[..., :3]
        ls = self.self_supervised(xyz1, xyz2, out.flow, b.pc1[..., 3], b.dt, b.mask1, b.mask2)
        lt = self.transform(out.R, out.t, rb.R, rb.t, xyz1, b.mask1)
        total = ls.total + self.trans_weight * lt
        return LossResult(total, {"self": ls.total, "trans": lt, **ls.terms})

    def to_dict(self) -> dict[str, object]:
        """For checkpoint manifests."""
        return {
            "kind": "L_self + trans_weight * L_trans",
            "trans_weight": self.trans_weight,
            "self_supervised": asdict(self.self_config),
        }
