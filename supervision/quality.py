"""Label-quality figures of a shard for the catalog (computed without any truth)."""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.labels import CAMERA_BLIND, NO_DYNAMIC, RADAR_GAP, LabelShard


def shard_quality(shard: LabelShard) -> dict[str, Any]:
    """Label-quality figures of a shard, for the catalog (no truth needed)."""
    a = shard.arrays
    flags = a["pair_flags"]
    n = max(len(a["pc1"]), 1)
    dyn = int(a["dynamic"].sum())
    return {
        "pairs": len(shard),
        "points": len(a["pc1"]),
        "dynamic_share": round(dyn / n, 4),
        "dynamic_flow_share": round(int(a["dynamic_flow_valid"].sum()) / max(dyn, 1), 4),
        "trusted_share": round(float(a["dynamic_valid"].mean()) if len(a["pc1"]) else 0.0, 4),
        "camera_blind_pairs": int(np.count_nonzero(flags & int(CAMERA_BLIND))),
        "radar_gap_pairs": int(np.count_nonzero(flags & int(RADAR_GAP))),
        "no_dynamic_pairs": int(np.count_nonzero(flags & int(NO_DYNAMIC))),
        "pair_confidence_mean": round(float(a["pair_confidence"].mean()), 4),
        "config_hash": shard.config_hash,
    }
