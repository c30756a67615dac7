"""One training example: a frame pair and whatever targets its supervision gives.

:func:`sample_from_label` and :func:`shard_samples` turn the pairs of a label shard
(:mod:`shared.labels`) into samples; the trainer and the vehicles (federated VISC rounds) both
read shards through them.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal, get_args

import numpy as np
from numpy.typing import NDArray

from shared.labels import RADAR_GAP, LabelPair, LabelShard

DynLabels = Literal["all", "tracked"]
DYN_LABELS: tuple[str, ...] = get_args(DynLabels)  # the --dyn-labels choices


@dataclass(frozen=True)
class PairTargets:
    """Per-pair labels in array form (N frame-1 points); see :mod:`shared.labels.shard`."""

    T_21: NDArray[np.float64]  # (4, 4)
    pose_weight: float
    dynamic: NDArray[np.bool_]  # (N,)
    seg_valid: NDArray[np.bool_]  # (N,)
    dyn_flow: NDArray[np.float32]  # (N, 3), 0 where not valid
    dyn_valid: NDArray[np.bool_]  # (N,)
    optical_flow: NDArray[np.float32]  # (N, 2), 0 where not valid
    optical_valid: NDArray[np.bool_]  # (N,)
    K: NDArray[np.float64]  # (3, 3)
    T_cam_radar: NDArray[np.float64]  # (4, 4)
    confidence: NDArray[np.float32]  # (N,)

    def truncated(self, n: int) -> PairTargets:
        """The targets of the first ``n`` points."""
        keys = ("dynamic", "seg_valid", "dyn_flow", "dyn_valid", "optical_flow", "optical_valid")
        return replace(self, **{k: getattr(self, k)[:n] for k in (*keys, "confidence")})


@dataclass(frozen=True)
class PairSample:
    """Frame pair ``index`` of log ``log``: clouds (N, 5)/(M, 5), interval, optional targets."""

    log: str
    index: int
    pc1: NDArray[np.float32]
    pc2: NDArray[np.float32]
    dt: float
    targets: PairTargets | None = None
    gap: bool = False

    def truncated(self, max_points: int) -> PairSample:
        """At most ``max_points`` per cloud: the first ones (the radar lists them by SNR)."""
        if len(self.pc1) <= max_points and len(self.pc2) <= max_points:
            return self
        t = None if self.targets is None else self.targets.truncated(max_points)
        return PairSample(
            self.log, self.index, self.pc1[:max_points], self.pc2[:max_points], self.dt, t, self.gap
        )


def sample_from_label(pair: LabelPair, log: str, index: int) -> PairSample:
    """A training sample from one pair of a label shard."""
    targets = PairTargets(
        T_21=pair.T_21,
        pose_weight=pair.confidence,
        dynamic=pair.dynamic,
        seg_valid=pair.dynamic_valid,
        dyn_flow=np.where(pair.dynamic_flow_valid[:, None], pair.dynamic_flow, 0.0).astype(
            np.float32
        ),
        dyn_valid=pair.dynamic_flow_valid,
        optical_flow=np.where(pair.optical_flow_valid[:, None], pair.optical_flow, 0.0).astype(
            np.float32
        ),
        optical_valid=pair.optical_flow_valid,
        K=pair.K,
        T_cam_radar=pair.T_cam_radar,
        confidence=pair.point_confidence,
    )
    return PairSample(
        log, index, pair.pc1, pair.pc2, pair.dt, targets, gap=pair.has_flag(RADAR_GAP)
    )


def shard_samples(shard: LabelShard, log: str | None = None) -> list[PairSample]:
    """Every pair of ``shard`` as a sample of log ``log`` (the shard's own log id by default)."""
    name = shard.log_id if log is None else log
    return [sample_from_label(p, name, i) for i, p in enumerate(shard.pairs())]


def with_dyn_labels(sample: PairSample, dyn_labels: DynLabels) -> PairSample:
    """``sample`` with L_dyn's targets chosen by their origin.

    ``all``: the shard's dynamic flows, unchanged. ``tracked``: only the dynamic flows of points
    without an optical-flow target (the radar-tracked movers); the camera-solved ones are
    dropped from L_dyn and keep their L_opt target. Every other target is unchanged.
    """
    tg = sample.targets
    if dyn_labels == "all" or tg is None:
        return sample
    keep = tg.dyn_valid & ~tg.optical_valid
    flow = np.where(keep[:, None], tg.dyn_flow, 0.0).astype(np.float32)
    return replace(sample, targets=replace(tg, dyn_valid=keep, dyn_flow=flow))
