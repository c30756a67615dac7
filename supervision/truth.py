"""Scoring a shard against the simulator's truth (``visc eval labels``; never used to label).

Keys: ``static_epe_m`` (static flow of the truly static points against their true flow),
``dynamic_epe_m`` (the label of truly dynamic points — dynamic flow where the labeler gave one,
else its static flow — against their true flow), ``dynamic_rigid_only_epe_m`` (the static flow of
the same points: what rigid-only labels would give), ``dynamic_flow_epe_m`` (only the points
with a dynamic-flow target), ``mask_precision`` and ``mask_recall`` (of the dynamic mask over
trusted points), ``labelled_share`` (trusted labelled points over all points of the log's
frames that start a pair), ``optical_epe_px`` (optical-flow targets against the projection of
the true flow, the oracle's definition), plus RTE/RAE of ``T_21``. Metrics come from
:mod:`shared.metrics`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from shared.geometry import se3_inv, transform_points
from shared.labels import LabelShard
from shared.metrics import epe, flow_metrics, transform_metrics
from supervision.errors import SupervisionError


def truth_flows(shard: LabelShard, truth_path: Path | str) -> dict[str, np.ndarray]:
    """True flow, dynamic mask and T_21 aligned with the shard's rows (by radar stamp)."""
    from shared.truth import load_truth

    truth = load_truth(truth_path)
    stamps = {int(t): k for k, t in enumerate(truth["radar_t_ns"])}
    flow, dyn, T = [], [], []
    for i in range(len(shard)):
        pair = shard.pair(i)
        k = stamps.get(pair.t1_ns)
        if k is None or k + 1 >= truth.radar_frames:
            raise SupervisionError(f"{truth_path}: no radar frame at {pair.t1_ns} ns")
        frame = truth.radar(k)
        pts = frame["points"]
        keep = np.isfinite(pts[:, :4]).all(axis=1)
        if int(keep.sum()) != len(pair.pc1):
            raise SupervisionError(f"{truth_path}: frame {k} does not match the shard's points")
        flow.append(frame["flow"][keep])
        dyn.append(frame["dynamic"][keep])
        T.append(se3_inv(truth["radar_pose"][k + 1]) @ truth["radar_pose"][k])
    return {
        "flow": np.concatenate(flow).astype(np.float64) if flow else np.zeros((0, 3)),
        "dynamic": np.concatenate(dyn).astype(bool) if dyn else np.zeros(0, bool),
        "T_21": np.array(T),
        "points_total": np.array(sum(np.diff(truth["radar_offsets"])[:-1])),
    }


def evaluate_shard(shard: LabelShard, truth_path: Path | str) -> dict[str, Any]:
    """The figures of the module docstring."""
    gt = truth_flows(shard, truth_path)
    a = shard.arrays
    static = a["static_flow"].astype(np.float64)
    dyn_valid = a["dynamic_flow_valid"]
    label = np.where(dyn_valid[:, None], np.nan_to_num(a["dynamic_flow"]), static)
    true_dyn, trusted = gt["dynamic"], a["dynamic_valid"]
    pred = a["dynamic"]
    out: dict[str, Any] = {"pairs": len(shard), "points": len(static)}
    s, d = ~true_dyn, true_dyn
    out["static_epe_m"] = epe(static, gt["flow"], s) if s.any() else None
    out["dynamic_epe_m"] = epe(label, gt["flow"], d) if d.any() else None
    out["dynamic_rigid_only_epe_m"] = epe(static, gt["flow"], d) if d.any() else None
    both = d & dyn_valid
    out["dynamic_flow_epe_m"] = epe(label, gt["flow"], both) if both.any() else None
    out["dynamic_flow_points"] = int(both.sum())
    if d.any():
        fm = flow_metrics(label, gt["flow"], d)
        out["dynamic_acc_s"], out["dynamic_acc_r"] = fm.acc_s, fm.acc_r
    tp = int(np.count_nonzero(pred & true_dyn & trusted))
    fp = int(np.count_nonzero(pred & ~true_dyn & trusted))
    fn = int(np.count_nonzero(~pred & true_dyn & trusted))
    out["mask_precision"] = tp / (tp + fp) if tp + fp else None
    out["mask_recall"] = tp / (tp + fn) if tp + fn else None
    out["labelled_share"] = float(trusted.sum()) / max(int(gt["points_total"]), 1)
    opt = a["optical_flow_valid"]
    if opt.any():
        true_px = _true_optical(shard, gt["flow"])
        measured = np.column_stack([a["optical_flow"][opt], np.zeros(int(opt.sum()))])
        out["optical_epe_px"] = epe(measured, np.column_stack([true_px[opt], measured[:, 2]]))
    out["optical_points"] = int(opt.sum())
    if len(shard):
        tm = transform_metrics(gt["T_21"], a["pair_T_21"])
        out["rte_m"], out["rae_deg"] = tm.rte_m, tm.rae_deg
    return {k: (round(v, 6) if isinstance(v, float) else v) for k, v in out.items()}


def _true_optical(shard: LabelShard, flow: np.ndarray) -> np.ndarray:
    """(N1, 2) the optical-flow target the true flow gives (the oracle's definition)."""
    a = shard.arrays
    out = np.zeros((len(a["pc1"]), 2))
    off = a["pc1_offsets"]
    for i in range(len(shard)):
        lo, hi = int(off[i]), int(off[i + 1])
        p = a["pc1"][lo:hi, :3].astype(np.float64)
        T, K = a["pair_T_cam_radar"][i], a["pair_K"][i]
        c1 = transform_points(T, p) @ K.T
        c2 = transform_points(T, p + flow[lo:hi]) @ K.T
        z1, z2 = np.maximum(c1[:, 2:], 1e-6), np.maximum(c2[:, 2:], 1e-6)
        out[lo:hi] = c2[:, :2] / z2 - c1[:, :2] / z1
    return out
