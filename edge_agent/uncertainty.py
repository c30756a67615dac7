"""What the running model gets wrong on a segment, measured without truth, and the upload score.

Per radar pair the live inference (:mod:`edge_agent.inference`) measures four signs that the
model does not know the scene (:func:`pair_uncertainty`):

- ``static_residual_m_s``: the mean absolute difference, on the points the model calls static,
  between the predicted flow's radial component over the frame interval and the measured
  Doppler ``v_r`` of frame 1 (m/s);
- ``l_self``: RaFlow's self-supervised loss (:class:`radarflow.losses.SelfSupervisedLoss`, the
  loss local training lowers) of the predicted flow;
- ``dynamic_share``: the share of points the model calls dynamic;
- ``ego_disagreement_m_s``: the distance (m/s) between the radar velocity implied by the
  model's rigid transform (``-Rᵀ t / Δt``, frame 1) and the classical Doppler ego-velocity of
  frame 1 (:func:`ego_velocity.estimate_ego_velocity`); absent when RANSAC finds no estimate.

A segment's :class:`SegmentUncertainty` is the running mean of each over its pairs, kept in the
segment's sidecar (:class:`edge_agent.state.SpoolLogState`). :func:`uncertainty_score` combines
the four: each mean is divided by its reference scale (:data:`SCORE_SCALES`) and clipped at
:data:`SCORE_CLIP`, and the score is the mean of the available ratios (the ego term is left out
of a segment where the classical estimate never succeeded). The scales are each term's median
over a simulated fleet's training pool under a trained vehicle model (the upload bench's), so
a typical segment scores about 1 and the four terms weigh alike. :func:`segment_uncertainty`
scores a recorded segment after the fact, as live inference would have.

This module imports torch only inside :func:`pair_uncertainty` and
:func:`segment_uncertainty`, so readers of the sidecar (``visc edge status``) do not load it.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:
    from torch import Tensor

    from edge_agent.radar_frames import RadarPair
    from radarflow.losses import SelfSupervisedLoss
    from radarflow.model import FlowOutput, RadarFlowNet

UNCERTAINTY_SCHEMA_VERSION = 1
#: Reference scale of each term: a term's mean divided by it is that term's share of the score.
#: The medians over the 40 training-pool segments of ``bench/bench_upload_selection.py`` under
#: its vehicle model (0.41 m/s, 0.24, 0.18, 0.64 m/s, rounded to 0.05), so that a typical
#: segment scores 1 on each term and the four weigh alike; no held-out drive was read.
SCORE_SCALES: dict[str, float] = {
    "static_residual_m_s": 0.4,
    "l_self": 0.25,
    "dynamic_share": 0.2,
    "ego_disagreement_m_s": 0.65,
}
#: A ratio above this counts as this much, so one wild term cannot drown the other three.
SCORE_CLIP = 4.0


@dataclass(frozen=True)
class PairUncertainty:
    """The four terms on one radar pair (``ego_disagreement_m_s`` None: no Doppler estimate)."""

    static_residual_m_s: float
    l_self: float
    dynamic_share: float
    ego_disagreement_m_s: float | None


class SegmentUncertainty(BaseModel):
    """The mean of each term over a segment's inferred pairs (schema version 1).

    ``pairs`` counts the pairs behind the first three means, ``ego_pairs`` those behind
    ``ego_disagreement_m_s`` (None when zero); ``model`` is the version that saw the last pair.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: int = UNCERTAINTY_SCHEMA_VERSION
    model: str
    pairs: int = Field(ge=1)
    static_residual_m_s: float = Field(ge=0)
    l_self: float
    dynamic_share: float = Field(ge=0, le=1)
    ego_pairs: int = Field(0, ge=0)
    ego_disagreement_m_s: float | None = Field(None, ge=0)

    @classmethod
    def first(cls, pair: PairUncertainty, model: str) -> SegmentUncertainty:
        """The record of a segment with one pair so far."""
        ego = pair.ego_disagreement_m_s
        return cls(
            model=model,
            pairs=1,
            static_residual_m_s=pair.static_residual_m_s,
            l_self=pair.l_self,
            dynamic_share=pair.dynamic_share,
            ego_pairs=int(ego is not None),
            ego_disagreement_m_s=ego,
        )

    def add(self, pair: PairUncertainty, model: str) -> SegmentUncertainty:
        """This record with one more pair in its means."""
        n = self.pairs + 1

        def mean(old: float, new: float) -> float:
            return old + (new - old) / n

        ego, ego_n = self.ego_disagreement_m_s, self.ego_pairs
        if pair.ego_disagreement_m_s is not None:
            ego_n += 1
            new = pair.ego_disagreement_m_s
            ego = new if ego is None else ego + (new - ego) / ego_n
        return self.model_copy(
            update={
                "model": model,
                "pairs": n,
                "static_residual_m_s": mean(self.static_residual_m_s, pair.static_residual_m_s),
                "l_self": mean(self.l_self, pair.l_self),
                "dynamic_share": mean(self.dynamic_share, pair.dynamic_share),
                "ego_pairs": ego_n,
                "ego_disagreement_m_s": ego,
            }
        )

    @property
    def score(self) -> float:
        """:func:`uncertainty_score` of this record."""
        return uncertainty_score(self)


def uncertainty_score(record: SegmentUncertainty) -> float:
    """The mean over the available terms of ``min(mean / scale, SCORE_CLIP)`` (module docs)."""
    terms = {
        "static_residual_m_s": record.static_residual_m_s,
        "l_self": max(record.l_self, 0.0),
        "dynamic_share": record.dynamic_share,
        "ego_disagreement_m_s": record.ego_disagreement_m_s,
    }
    ratios = [min(v / SCORE_SCALES[k], SCORE_CLIP) for k, v in terms.items() if v is not None]
    return float(np.mean(ratios))


def pair_uncertainty(
    pc1: Tensor, pc2: Tensor, out: FlowOutput, dt_s: float, loss: SelfSupervisedLoss
) -> PairUncertainty:
    """The four terms of one pair: ``pc1`` (1, N, 5), ``pc2`` (1, M, 5) as the model got them,
    ``out`` its output, ``dt_s`` the frame interval, ``loss`` the L_self to evaluate."""
    import torch

    from ego_velocity import estimate_ego_velocity

    xyz, vr = pc1[0, :, :3].double(), pc1[0, :, 3].double()  # (N, 3), (N,)
    flow = out.flow[0].double()  # (N, 3)
    static = out.is_static[0]  # (N,)
    unit = xyz / xyz.norm(dim=-1, keepdim=True).clamp_min(1e-6)
    residual = ((flow * unit).sum(dim=-1) / dt_s - vr).abs()  # (N,) m/s
    static_residual = float(residual[static].mean()) if bool(static.any()) else 0.0
    with torch.no_grad():
        l_self = float(loss(pc1[..., :3], pc2[..., :3], out.flow, pc1[..., 3], dt_s).total)
    R, t = out.R[0].double(), out.t[0].double()
    v_model = (-(R.T @ t) / dt_s).numpy()  # the radar's velocity in frame 1 (m/s)
    doppler = estimate_ego_velocity(pc1[0].double().numpy())
    ego = None if doppler is None else float(np.linalg.norm(v_model - doppler.v_radar))
    return PairUncertainty(
        static_residual_m_s=static_residual,
        l_self=l_self,
        dynamic_share=1.0 - float(static.float().mean()),
        ego_disagreement_m_s=ego,
    )


def segment_uncertainty(
    network: RadarFlowNet, pairs: Iterable[RadarPair], model: str
) -> SegmentUncertainty | None:
    """The record live inference would keep for a segment of ``pairs`` (model-ready, as
    :func:`edge_agent.radar_frames.log_pairs` gives them) under ``network``, named ``model``;
    None when no pair could be scored. A pair whose terms cannot be computed is skipped, as
    live inference skips it."""
    import torch

    from ego_velocity import RadarInputError
    from radarflow.losses import LossInputError, SelfSupervisedLoss

    loss = SelfSupervisedLoss()
    record: SegmentUncertainty | None = None
    for pair in pairs:
        pc1 = torch.from_numpy(pair.pc1)[None]  # (1, N, 5)
        pc2 = torch.from_numpy(pair.pc2)[None]  # (1, M, 5)
        try:
            with torch.no_grad():
                out = network(pc1, pc2, interval=pair.dt_s)
                terms = pair_uncertainty(pc1, pc2, out, pair.dt_s, loss)
        except (LossInputError, RadarInputError):
            continue  # too few points for a term: live inference skips the pair too
        if record is None:
            record = SegmentUncertainty.first(terms, model)
        else:
            record = record.add(terms, model)
    return record
