"""Optical-flow settings of the labeler: labelling time against label quality, per drive.

Each drive is labelled with the simulator's true trajectory (so only the optical flow differs)
under several DIS settings, then scored with ``evaluate_shard``. Use TRAINING drives (seeds
kept apart from the evaluation drives) to pick the default.

    python bench/bench_label_flow.py LOG.mcap... [--variants medium,medium@2,fast,ultrafast]

A variant is ``PRESET``, ``PRESET@FINEST_SCALE``, optionally followed by ``:FIELD=VALUE;...``
(other ``SupervisionConfig`` fields, e.g. ``medium@2:texture_gradient_min=0;min_textured_share=0``
for no texture gate). Prints a Markdown table (``--json``: rows).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.geometry import quat_to_rot, se3
from shared.logs import read_log
from shared.truth import load_truth
from supervision import SupervisionConfig, Trajectory, evaluate_shard, label_log

KEYS = ("dynamic_epe_m", "mask_precision", "mask_recall", "labelled_share", "optical_epe_px")


def truth_trajectory(gt: Path) -> Trajectory:
    """The simulator's body trajectory."""
    truth = load_truth(gt)
    T = se3(quat_to_rot(truth["body_quaternion"]), truth["body_position"])
    return Trajectory(truth["body_t_ns"], T, source="truth")


def variant_config(text: str) -> SupervisionConfig:
    """``medium``, ``medium@2`` or ``medium@2:field=value;...`` → the config."""
    flow, _, extra = text.partition(":")
    preset, _, scale = flow.partition("@")
    fields: dict[str, Any] = {
        "flow_preset": preset,
        "flow_finest_scale": int(scale) if scale else None,
    }
    for item in filter(None, extra.split(";")):
        key, _, value = item.partition("=")
        fields[key] = json.loads(value)
    return SupervisionConfig.model_validate(fields)


def measure(log_path: Path, variants: list[str]) -> list[dict[str, Any]]:
    """One row per variant: seconds to label (trajectory given) and the scores."""
    gt = log_path.with_name(log_path.name.removesuffix(".mcap") + ".gt.npz")
    traj = truth_trajectory(gt)
    log = read_log(log_path)
    drive_s = (log.radar[-1].t_ns - log.radar[0].t_ns) / 1e9
    rows = []
    for name in variants:
        started = time.perf_counter()
        shard = label_log(log_path, traj, variant_config(name), log=log)
        seconds = time.perf_counter() - started
        scores = evaluate_shard(shard, gt)
        row = {"drive": log_path.stem, "variant": name, "drive_s": round(drive_s, 2)}
        row["label_s"] = round(seconds, 2)
        row.update({k: scores.get(k, float("nan")) for k in KEYS})
        rows.append(row)
        print(json.dumps(row), file=sys.stderr, flush=True)
    return rows


def markdown(rows: list[dict[str, Any]]) -> str:
    """The table."""
    head = ["drive", "variant", "drive s", "label s", *KEYS]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for r in rows:
        vals = [f"{r[k]:.4f}" if np.isfinite(r[k]) else "nan" for k in KEYS]
        lines.append(
            f"| {r['drive']} | {r['variant']} | {r['drive_s']} | {r['label_s']} | "
            + " | ".join(vals)
            + " |"
        )
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", type=Path, nargs="+")
    parser.add_argument("--variants", default="medium,medium@2,fast,ultrafast", help="comma list")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = [r for log in args.logs for r in measure(log, args.variants.split(","))]
    print(json.dumps(rows, indent=2) if args.json else markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
