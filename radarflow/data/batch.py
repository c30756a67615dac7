"""Padded batches of frame pairs: the one collate from samples to tensors and SupervisionTargets.

Batches are padded to fixed point counts (the smallest bucket that holds the largest cloud),
so the model sees a few shapes only; masks mark the real points. The trainer and the vehicles'
federated VISC training both batch through :func:`collate`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
import torch
from torch import Tensor

from radarflow.data.errors import BatchError
from radarflow.data.sample import PairSample
from radarflow.losses import LossResult, SupervisionTargets, VISCObjective

BUCKETS = (128, 256, 384, 512)


@dataclass(frozen=True)
class Batch:
    """Padded frame pairs (B pairs, N/M points after padding) and their targets.

    ``pc1`` (B, N, 5), ``pc2`` (B, M, 5), ``mask1`` (B, N), ``mask2`` (B, M); ``targets`` holds
    ``dt`` (B,) always and the supervision fields (None where the pairs carry none).
    """

    pc1: Tensor
    pc2: Tensor
    mask1: Tensor
    mask2: Tensor
    targets: SupervisionTargets

    def __len__(self) -> int:
        return int(self.pc1.shape[0])

    @property
    def dt(self) -> Tensor:
        """(B,) frame intervals in seconds."""
        return torch.as_tensor(self.targets.dt)

    def to(self, device: torch.device | str) -> Batch:
        """The batch on ``device``."""
        moved = {
            f.name: value.to(device)
            for f in fields(self.targets)
            if isinstance(value := getattr(self.targets, f.name), Tensor)
        }
        return Batch(
            self.pc1.to(device),
            self.pc2.to(device),
            self.mask1.to(device),
            self.mask2.to(device),
            replace(self.targets, **moved),
        )


def bucket(n: int, buckets: Sequence[int] = BUCKETS) -> int:
    """The smallest bucket holding ``n`` points (``n`` itself beyond the largest)."""
    return next((b for b in buckets if b >= n), n)


def _pad(arrays: list[np.ndarray], length: int, dtype: torch.dtype) -> Tensor:
    tail = arrays[0].shape[1:]
    out = np.zeros((len(arrays), length, *tail), dtype=arrays[0].dtype)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
    return torch.from_numpy(out).to(dtype)


def collate(samples: Sequence[PairSample], buckets: Sequence[int] = BUCKETS) -> Batch:
    """Pad a list of samples into a :class:`Batch`.

    Targets are present when any sample has them; a sample without gets zero weights.
    """
    if not samples:
        raise BatchError("collate: empty batch")
    N = bucket(max(len(s.pc1) for s in samples), buckets)
    M = bucket(max(len(s.pc2) for s in samples), buckets)
    f32 = torch.float32
    pc1 = _pad([s.pc1 for s in samples], N, f32)  # (B, N, 5)
    pc2 = _pad([s.pc2 for s in samples], M, f32)  # (B, M, 5)
    mask1 = _pad([np.ones(len(s.pc1), bool) for s in samples], N, torch.bool)  # (B, N)
    mask2 = _pad([np.ones(len(s.pc2), bool) for s in samples], M, torch.bool)  # (B, M)
    dt = torch.tensor([s.dt for s in samples], dtype=f32)  # (B,)
    if all(s.targets is None for s in samples):
        return Batch(pc1, pc2, mask1, mask2, SupervisionTargets(dt=dt))

    def per_point(name: str, tail: tuple[int, ...], dtype: np.dtype) -> list[np.ndarray]:
        return [
            getattr(s.targets, name)
            if s.targets is not None
            else np.zeros((len(s.pc1), *tail), dtype)
            for s in samples
        ]

    eye4 = np.eye(4)
    T = np.stack([s.targets.T_21 if s.targets is not None else eye4 for s in samples])
    K = np.stack([s.targets.K if s.targets is not None else np.eye(3) for s in samples])
    Tcr = np.stack([s.targets.T_cam_radar if s.targets is not None else eye4 for s in samples])
    weight = [s.targets.pose_weight if s.targets is not None else 0.0 for s in samples]
    b, f = np.dtype(bool), np.dtype(np.float32)
    conf = _pad(per_point("confidence", (), f), N, f32) * mask1
    targets = SupervisionTargets(
        dt=dt,
        R=torch.from_numpy(T[:, :3, :3]).to(f32),  # (B, 3, 3)
        t=torch.from_numpy(T[:, :3, 3]).to(f32),  # (B, 3)
        pose_weight=torch.tensor(weight, dtype=f32),  # (B,)
        dynamic=_pad(per_point("dynamic", (), b), N, torch.bool),  # (B, N)
        seg_selected=_pad(per_point("seg_valid", (), b), N, torch.bool),
        dyn_flow=_pad(per_point("dyn_flow", (3,), f), N, f32),  # (B, N, 3)
        dyn_selected=_pad(per_point("dyn_valid", (), b), N, torch.bool),
        optical_flow=_pad(per_point("optical_flow", (2,), f), N, f32),  # (B, N, 2)
        optical_selected=_pad(per_point("optical_valid", (), b), N, torch.bool),
        K=torch.from_numpy(K).to(f32),  # (B, 3, 3)
        T_cam_radar=torch.from_numpy(Tcr).to(f32),  # (B, 4, 4)
        confidence=conf,  # (B, N)
    )
    return Batch(pc1, pc2, mask1, mask2, targets)


def batch_loss(model: torch.nn.Module, objective: VISCObjective, batch: Batch) -> LossResult:
    """The objective on ``model``'s output for ``batch`` (differentiable; the model's mode kept)."""
    out = model(batch.pc1, batch.pc2, batch.mask1, batch.mask2, interval=batch.dt)
    return objective(out, batch.pc1, batch.pc2, batch.targets, batch.mask1, batch.mask2)
