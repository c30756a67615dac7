"""The rigid motion and segmentation of trained models at a standstill against at speed.

``python bench/bench_standstill.py --data DIR --compare NAME=RUN... [--slow 1.0] [--json]``

For every ``<vehicle>/<log>.gt.npz`` under ``DIR`` (the simulator's truth: each radar frame's
points, their moving flags and the radar's poses) and each model (the best checkpoint of
``RUN``), every consecutive frame pair is run through the network as the vehicle runs it, under
four settings of the same weights: its manifest's, the same with the refinement started from
the rigid head's fit alone (``refine_classical_start`` off, the refinement before 2026-12-21
15:30 UTC), the same without ``doppler_refine``, and ``plain``
(``radarflow.model.plain_inference``). Per setting, over the pairs whose true radar
speed is under ``--slow`` m/s and over the others: the median error of the network's rigid
speed ``|t| / dt`` against the truth's (m/s), the median share of points it calls static, and
the median share of points whose static/moving call is right. A diagnosis for validation and
training drives (never to choose anything on evaluation drives).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np
import torch

from radarflow.model import RadarFlowNet, plain_inference, rebuilt
from trainer.training import load_model


def pair_rows(model: RadarFlowNet, truth: Path) -> tuple[np.ndarray, np.ndarray]:
    """Per pair of ``truth``'s drive: (true speed, [rigid speed, static share, accuracy])."""
    g = np.load(truth)
    pts, off, dyn = g["radar_points"], g["radar_offsets"], g["radar_dynamic"]
    pose, t = g["radar_pose"], g["radar_t_ns"]
    dt = np.diff(t) * 1e-9
    speed = np.linalg.norm(np.diff(pose[:, :3, 3], axis=0), axis=1) / dt
    rows = []
    for i in range(len(t) - 1):
        p1 = torch.from_numpy(pts[off[i] : off[i + 1]].astype(np.float32))[None]
        p2 = torch.from_numpy(pts[off[i + 1] : off[i + 2]].astype(np.float32))[None]
        with torch.no_grad():
            out = model(p1, p2, interval=float(dt[i]))
        static = out.is_static[0].numpy()
        right = static == (dyn[off[i] : off[i + 1]] == 0)
        rows.append((float(torch.linalg.norm(out.t[0])) / dt[i], static.mean(), right.mean()))
    return speed, np.array(rows)


def settings(model: RadarFlowNet) -> dict[str, RadarFlowNet]:
    """The four settings of ``model``'s weights this bench compares."""
    cfg = model.config
    return {
        "manifest": model,
        "single start": rebuilt(model, dataclasses.replace(cfg, refine_classical_start=False)),
        "without doppler_refine": rebuilt(model, dataclasses.replace(cfg, doppler_refine=False)),
        "plain": rebuilt(model, plain_inference(cfg)),
    }


def summary(speed: np.ndarray, rows: np.ndarray, slow_mps: float) -> dict[str, float | int]:
    """Medians over the slow pairs and over the others."""
    out: dict[str, float | int] = {}
    for name, sel in (("slow", speed < slow_mps), ("fast", speed >= slow_mps)):
        out[f"{name} pairs"] = int(sel.sum())
        if not sel.any():
            continue
        error = np.abs(rows[sel, 0] - speed[sel])
        out[f"{name} speed error m/s"] = round(float(np.median(error)), 3)
        out[f"{name} static share"] = round(float(np.median(rows[sel, 1])), 3)
        out[f"{name} segmentation accuracy"] = round(float(np.median(rows[sel, 2])), 3)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--data", type=Path, required=True, help="folder of <log>.gt.npz")
    parser.add_argument("--compare", nargs="+", required=True, metavar="NAME=RUN")
    parser.add_argument("--slow", type=float, default=1.0, help="m/s: a pair slower is slow")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(1)
    truths = sorted(args.data.rglob("*.gt.npz"))
    if not truths:
        parser.error(f"no .gt.npz under {args.data}")
    table = {}
    for spec in args.compare:
        name, _, run = spec.partition("=")
        for setting, model in settings(load_model(run)[0]).items():
            parts = [pair_rows(model, truth) for truth in truths]
            speed = np.concatenate([p[0] for p in parts])
            rows = np.concatenate([p[1] for p in parts])
            table[f"{name}, {setting}"] = summary(speed, rows, args.slow)
    if args.json:
        print(json.dumps(table, indent=1))
        return 0
    keys = sorted({k for figures in table.values() for k in figures})
    print("| model, setting | " + " | ".join(keys) + " |")
    print("| --- | " + " | ".join("---:" for _ in keys) + " |")
    for name, figures in table.items():
        print(f"| {name} | " + " | ".join(str(figures.get(k, "")) for k in keys) + " |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
