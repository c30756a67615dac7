"""Validation-split check of L_opt's units: runs trained alike but for ``--opt-normalisation``.

``python bench/flow_lopt.py RUN...`` scores each run's model on its own validation logs (the
seeded split of its training data, never evaluation drives) against the labeler's pseudo-labels
(``<log>.labels.npz``): EPE of static points against the shard's rigid flow, EPE of dynamic
points against its dynamic-flow targets, the pose error against the shard's ``T_21``, and the
self-supervised L_self. No simulator truth is read.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch

from radarflow.losses import SelfSupervisedLoss
from shared.geometry import static_flow
from trainer.data import PairDataset, find_logs, split_by_log
from trainer.training import load_model


def check(run: Path, name: str) -> dict[str, float | str]:
    """Pseudo-label and self-supervised validation figures of ``run``'s ``name`` checkpoint."""
    model, ckpt = load_model(run, name)
    model.eval()
    cfg = ckpt.manifest["train_config"]
    _, val_logs = split_by_log(find_logs(cfg["data"]), cfg["val_fraction"], cfg["seed"])
    val = PairDataset.from_logs(val_logs, "visc", cfg["max_points"])
    l_self = SelfSupervisedLoss()
    static_err: list[np.ndarray] = []
    dyn_err: list[np.ndarray] = []
    rte, selfs = [], []
    with torch.no_grad():
        for s in val.samples:
            t = s.targets
            if t is None or not len(s.pc1):
                continue
            pc1, pc2 = torch.from_numpy(s.pc1)[None], torch.from_numpy(s.pc2)[None]
            out = model(pc1, pc2)
            flow = out.flow[0].numpy()
            rigid = static_flow(t.T_21, s.pc1[:, :3].astype(np.float64))
            static = t.seg_valid & ~t.dynamic
            static_err.append(np.linalg.norm(flow[static] - rigid[static], axis=1))
            dyn_err.append(np.linalg.norm(flow[t.dyn_valid] - t.dyn_flow[t.dyn_valid], axis=1))
            rte.append(float(np.linalg.norm(out.t[0].numpy() - t.T_21[:3, 3])))
            loss = l_self(pc1[..., :3], pc2[..., :3], out.flow, pc1[..., 3], s.dt)
            selfs.append(float(loss.total))
    return {
        "run": str(run),
        "checkpoint": name,
        "step": ckpt.step,
        "val_logs": ",".join(f.log for f in val_logs),
        "static_epe_vs_labels": float(np.concatenate(static_err).mean()),
        "dynamic_epe_vs_labels": float(np.concatenate(dyn_err).mean()),
        "rte_vs_labels": float(np.mean(rte)),
        "l_self": float(np.mean(selfs)),
    }


def main() -> None:
    """Print one JSON line per run and checkpoint."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("runs", nargs="+", type=Path)
    parser.add_argument("--checkpoints", nargs="+", default=["best", "last"])
    args = parser.parse_args()
    torch.set_num_threads(1)
    for run in args.runs:
        for name in args.checkpoints:
            print(json.dumps(check(run, name)), flush=True)


if __name__ == "__main__":
    main()
