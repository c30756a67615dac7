"""Scores of scene-flow methods on real pairs: against ``trans`` always, against truth when given.

Per pair and pooled over a folder:

* always: RTE (m) / RAE (°) of the predicted ``T_21`` against ``inv(trans)``; the self-supervised
  loss ``L_self`` of the predicted flow; and a **proxy** EPE / AccS / AccR against the rigid flow
  ``inv(trans) p - p``, i.e. as if every point were static (moving points and odometry noise both
  count as error, so it is an upper bound of nothing; compare methods with it, not datasets);
* the share of points the method calls dynamic (the model: static score under its threshold);
* where the files carry ``gt`` / ``mask``: EPE, AccS, AccR against the true flow and the
  static/dynamic IoUs and their mean.

Every figure comes from :mod:`shared.metrics`; flow figures are pooled over points, RTE, RAE and
``L_self`` are means over pairs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np
import torch

from radarflow.losses import SelfSupervisedConfig, SelfSupervisedLoss
from radarflow.model import RadarFlowNet
from radarflow.model.doppler import align_cost
from shared.geometry import rotation_angle
from shared.metrics import class_iou, flow_metrics, miou, transform_metrics
from trainer.evaluation import (
    DopplerConfig,
    EvalPair,
    Prediction,
    Predictor,
    baseline_predictor,
    model_predictor,
)
from trainer.realradar.pairs import RealPair

RealPredictor = Callable[[RealPair], Prediction]
MOVING_MPS = 0.5  # a pair whose trans moves the radar faster than this counts as moving


@dataclass(frozen=True)
class PairScore:
    """One method on one pair; truth fields are None where the file has no ``gt``/``mask``."""

    name: str
    points: int
    l_self: float
    rte_m: float
    rae_deg: float
    proxy_epe_m: float
    epe_m: float | None = None
    acc_s: float | None = None
    acc_r: float | None = None
    miou: float | None = None


@dataclass(frozen=True)
class RealMetrics:
    """One method pooled over a folder (the ``--json`` keys)."""

    pairs: int
    points: int
    l_self: float
    rte_m: float
    rae_deg: float
    proxy_epe_m: float
    proxy_acc_s: float
    proxy_acc_r: float
    dynamic_share: float
    truth_pairs: int = 0
    epe_m: float | None = None
    acc_s: float | None = None
    acc_r: float | None = None
    miou: float | None = None
    iou_static: float | None = None
    iou_dynamic: float | None = None

    def to_dict(self) -> dict[str, float | int | None]:
        return asdict(self)


@dataclass(frozen=True)
class RealEvaluation:
    """A method's pooled figures and its per-pair scores."""

    metrics: RealMetrics
    per_pair: list[PairScore]

    def to_dict(self) -> dict[str, object]:
        return {**self.metrics.to_dict(), "per_pair": [asdict(s) for s in self.per_pair]}


def as_eval_pair(pair: RealPair) -> EvalPair:
    """``pair`` as the harness's :class:`EvalPair`, for its predictors (which read no truth).

    The truth fields are placeholders (zero flow, nothing dynamic); ``T_21`` is ``inv(trans)``.
    """
    n = len(pair.pc1)
    flow, dynamic = np.zeros((n, 3), np.float32), np.zeros(n, bool)
    return EvalPair(pair.name, 0, pair.pc1, pair.pc2, pair.dt, flow, pair.T_21, dynamic)


def on_real_pairs(predictor: Predictor) -> RealPredictor:
    """A harness predictor answering real pairs through :func:`as_eval_pair`."""

    def predict(pair: RealPair) -> Prediction:
        return predictor(as_eval_pair(pair))

    return predict


def real_model_predictor(model: RadarFlowNet, device: torch.device | str = "cpu") -> RealPredictor:
    """The learned model on one real pair (every point, no padding)."""
    return on_real_pairs(model_predictor(model, device))


def real_baseline_predictor(config: DopplerConfig | None = None) -> RealPredictor:
    """The classical baseline of :mod:`trainer.evaluation` (Doppler ego-velocity + rigid flow)."""
    return on_real_pairs(baseline_predictor(config))


class SelfLossMeter:
    """``L_self`` of a flow on one pair, unpadded (the value model selection compares)."""

    def __init__(self, config: SelfSupervisedConfig | None = None) -> None:
        self.loss = SelfSupervisedLoss(config)

    @torch.no_grad()
    def __call__(self, pair: RealPair, flow: np.ndarray | torch.Tensor) -> float:
        pc1 = torch.from_numpy(np.ascontiguousarray(pair.pc1))[None]  # (1, N, 5)
        pc2 = torch.from_numpy(np.ascontiguousarray(pair.pc2))[None]  # (1, M, 5)
        f = torch.as_tensor(flow, dtype=torch.float32).cpu()[None]  # (1, N, 3)
        out = self.loss(pc1[..., :3], pc2[..., :3], f, pc1[..., 3], pair.dt)
        return float(out.total)


def _pair_score(pair: RealPair, pred: Prediction, l_self: float) -> PairScore:
    poses = transform_metrics(pair.T_21, pred.T_21)
    proxy = flow_metrics(pred.flow, pair.rigid_flow)
    truth: dict[str, float] = {}
    if pair.flow is not None and pair.static is not None:
        f = flow_metrics(pred.flow, pair.flow)
        seg = miou(np.asarray(pred.dynamic, bool), ~pair.static)
        truth = {"epe_m": f.epe_m, "acc_s": f.acc_s, "acc_r": f.acc_r, "miou": seg}
    return PairScore(
        pair.name, len(pair.pc1), l_self, poses.rte_m, poses.rae_deg, proxy.epe_m, **truth
    )


def score_real(
    predictions: Sequence[Prediction],
    pairs: Sequence[RealPair],
    meter: SelfLossMeter | None = None,
) -> RealEvaluation:
    """Score ``predictions`` (same order as ``pairs``); see the module docstring."""
    meter = meter or SelfLossMeter()
    per_pair = [
        _pair_score(pair, pred, meter(pair, pred.flow))
        for pair, pred in zip(pairs, predictions, strict=True)
    ]
    poses = transform_metrics(
        np.stack([p.T_21 for p in pairs]), np.stack([p.T_21 for p in predictions])
    )
    proxy = flow_metrics(
        np.concatenate([p.flow for p in predictions]),
        np.concatenate([p.rigid_flow for p in pairs]),
    )
    truth: dict[str, float | int] = {}
    with_truth = [i for i, p in enumerate(pairs) if p.has_truth]
    if with_truth:
        gt = np.concatenate([pairs[i].flow for i in with_truth])
        pred_flow = np.concatenate([predictions[i].flow for i in with_truth])
        dyn_pred = np.concatenate([np.asarray(predictions[i].dynamic, bool) for i in with_truth])
        dyn_gt = ~np.concatenate([pairs[i].static for i in with_truth])
        f = flow_metrics(pred_flow, gt)
        iou_s, iou_d = class_iou(dyn_pred, dyn_gt)
        truth = {
            "truth_pairs": len(with_truth),
            "epe_m": f.epe_m,
            "acc_s": f.acc_s,
            "acc_r": f.acc_r,
            "miou": miou(dyn_pred, dyn_gt),
            "iou_static": iou_s,
            "iou_dynamic": iou_d,
        }
    metrics = RealMetrics(
        pairs=len(pairs),
        points=proxy.n_points,
        l_self=float(np.mean([s.l_self for s in per_pair])),
        rte_m=poses.rte_m,
        rae_deg=poses.rae_deg,
        proxy_epe_m=proxy.epe_m,
        proxy_acc_s=proxy.acc_s,
        proxy_acc_r=proxy.acc_r,
        dynamic_share=float(
            np.mean(np.concatenate([np.asarray(p.dynamic, bool) for p in predictions]))
        ),
        **truth,  # type: ignore[arg-type]
    )
    return RealEvaluation(metrics, per_pair)


def evaluate_real(
    predictor: RealPredictor, pairs: Sequence[RealPair], meter: SelfLossMeter | None = None
) -> RealEvaluation:
    """Run ``predictor`` on every pair and score it."""
    return score_real([predictor(p) for p in pairs], pairs, meter)


def motion_subsets(pairs: Sequence[RealPair]) -> dict[str, list[int]]:
    """Indices of the pairs whose ``trans`` moves at least :data:`MOVING_MPS`, and of the rest.

    The split follows the label alone (not any method), so every method is scored on the same
    pairs; a pair whose odometry froze while the car moved counts as ``still``.
    """
    speed = [float(np.linalg.norm(p.T_12[:3, 3])) / p.dt for p in pairs]
    return {
        "moving": [i for i, v in enumerate(speed) if v >= MOVING_MPS],
        "still": [i for i, v in enumerate(speed) if v < MOVING_MPS],
    }


def _align_cost(pair: RealPair, T_21: np.ndarray, cap: float) -> float:
    """Mean truncated squared nearest-neighbour distance from ``T_21 pc1`` to ``pc2`` (m²)."""
    src = pair.pc1[:, :3].astype(np.float64) @ T_21[:3, :3].T + T_21[:3, 3]
    return align_cost(src, pair.pc2[:, :3].astype(np.float64), cap)


def label_check(pairs: Sequence[RealPair], cap_m: float = 1.0) -> dict[str, float | int]:
    """How well ``trans`` fits the radar's own data, as a check on the target itself.

    * Doppler: for the rigid flow of ``trans``, ``|f · p/|p| / Δt - v_r|`` is the radial-velocity
      misfit a static point would have; its median over a frame's points is small when ``trans``
      is right (most points are static). Reported as the median and mean over pairs.
    * Geometry, on the moving pairs (:func:`motion_subsets`): the mean truncated (``cap_m``)
      squared nearest-neighbour distance from the warped frame-1 cloud to frame 2, for no motion,
      for ``inv(trans)`` and for ``inv(trans)`` with its rotation transposed (the other reading
      of the convention); the right reading should align best.
    * How many pairs have exactly the identity as ``trans``.
    """
    residuals, identity = [], 0
    for p in pairs:
        xyz = p.pc1[:, :3].astype(np.float64)
        unit = xyz / np.maximum(np.linalg.norm(xyz, axis=1, keepdims=True), 1e-6)
        radial = (p.rigid_flow * unit).sum(axis=1) / p.dt
        residuals.append(float(np.median(np.abs(radial - p.pc1[:, 3]))))
        still = np.linalg.norm(p.T_12[:3, 3]) < 1e-6 and rotation_angle(p.T_12[:3, :3]) < 1e-9
        identity += int(still)
    moving = [pairs[i] for i in motion_subsets(pairs)["moving"]]
    costs: dict[str, float] = {}
    if moving:
        flipped = [p.T_21.copy() for p in moving]
        for T, p in zip(flipped, moving, strict=True):
            T[:3, :3] = p.T_21[:3, :3].T
        costs = {
            "align_identity_m2": float(np.mean([_align_cost(p, np.eye(4), cap_m) for p in moving])),
            "align_trans_m2": float(np.mean([_align_cost(p, p.T_21, cap_m) for p in moving])),
            "align_trans_transposed_m2": float(
                np.mean([_align_cost(p, T, cap_m) for p, T in zip(moving, flipped, strict=True)])
            ),
        }
    return {
        "pairs": len(pairs),
        "moving_pairs": len(moving),
        "identity_trans_pairs": identity,
        "trans_vr_residual_median_mps": float(np.median(residuals)),
        "trans_vr_residual_mean_mps": float(np.mean(residuals)),
        **costs,
    }
