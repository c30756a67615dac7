"""Fine-tune a trained run a few hundred steps with one change, to test a cause cheaply.

``python bench/finetune_probe.py --run RUN --out OUT [--steps 300] [--lr 1e-4]
[--loss '{"seg_weight": 0}'] [--dyn-labels all|tracked|moving] [--truth-tracked] [--data DIR]
[--seed 1]``

Starts from ``RUN``'s best weights and Adam state, on the training logs of its own split (the
run's ``--data``, seed and validation share: never its validation logs), batch size, gradient
clip and ``max_points`` as it trained; shuffled by ``--seed`` (1). Changes, one at a time:

- ``--lr``: the step size (default the run's);
- ``--loss``: LossConfig fields over the run's (``self_supervised`` merged field by field);
- ``--dyn-labels``: L_dyn's targets: ``all`` (the shards'), ``tracked`` (only the dynamic flows
  without an optical-flow target: the radar-tracked movers, ``radarflow.data.with_dyn_labels``,
  as ``visc train flow --dyn-labels tracked``; the camera-solved ones keep L_opt),
  ``moving`` (a diagnosis: only on the truly moving points, by the simulator truth);
- ``--truth-tracked`` (a diagnosis): the tracked movers' dynamic flows replaced by the truth.

Writes ``OUT/best.*`` (a checkpoint ``visc eval flow`` and the benches read; its manifest keeps
the run's model config and says what was changed under ``probe``). Score it on a validation
drive only (``bench/moving_errors.py --data VAL``), never to choose on evaluation drives.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from mover_fit import Truthed, log_pairs

from radarflow.data import PairSample, batch_loss, collate, with_dyn_labels
from radarflow.losses import LossConfig, VISCObjective
from trainer.data import PairDataset, find_logs, split_by_log
from trainer.training import TrainConfig
from trainer.training.checkpoint import load_model, save_checkpoint
from trainer.training.step import optimizer_step

DYN_LABELS = ("all", "tracked", "moving")
SEED = 1


def loss_config(base: dict[str, Any], override: dict[str, Any]) -> LossConfig:
    """The run's loss config (a manifest dict) with ``override``'s fields."""
    inner = {**base.get("self_supervised", {}), **override.get("self_supervised", {})}
    return LossConfig.from_dict({**base, **override, "self_supervised": inner})


def relabelled(t: Truthed, dyn_labels: str, truth_tracked: bool) -> PairSample:
    """``t``'s sample with L_dyn's targets changed as ``--dyn-labels``/``--truth-tracked`` say."""
    sample = with_dyn_labels(t.sample, "tracked") if dyn_labels == "tracked" else t.sample
    tg = sample.targets
    if tg is None:
        return sample
    keep = tg.dyn_valid & t.moving if dyn_labels == "moving" else tg.dyn_valid
    flow = tg.dyn_flow.copy()
    if truth_tracked:
        tracked = tg.dyn_valid & ~tg.optical_valid & t.moving
        flow[tracked] = t.flow[tracked]
    targets = dataclasses.replace(tg, dyn_valid=keep, dyn_flow=flow.astype(np.float32))
    return dataclasses.replace(sample, targets=targets)


def batches(n: int, size: int, steps: int, seed: int = SEED) -> list[list[int]]:
    """``steps`` batches of ``size`` indices of ``range(n)``, a fresh seeded shuffle per pass."""
    torch.manual_seed(seed)
    out: list[list[int]] = []
    order: list[int] = []
    while len(out) < steps:
        if not order:
            order = torch.randperm(n).tolist()
        out.append(order[:size])
        order = order[size:]
    return out


def probe(
    run: Path,
    out: Path,
    steps: int,
    lr: float | None,
    override: dict[str, Any],
    dyn_labels: str,
    truth_tracked: bool,
    data: Path | None = None,
    seed: int = SEED,
) -> dict[str, Any]:
    """Fine-tune and write ``out``; returns what was done (CPU and wall seconds included)."""
    model, ckpt = load_model(run)
    tc = TrainConfig.model_validate(ckpt.manifest["train_config"])
    config = loss_config(ckpt.manifest["loss_config"], override)
    logs = find_logs(data if data is not None else Path(tc.data))
    train_logs, _ = split_by_log(logs, tc.val_fraction, tc.seed)
    if dyn_labels == "all" and not truth_tracked:
        ds = PairDataset.from_logs(train_logs, tc.supervision, tc.max_points)
    else:
        pairs = [t for f in train_logs for t in log_pairs(f, tc.max_points)[0]]
        ds = PairDataset([relabelled(t, dyn_labels, truth_tracked) for t in pairs], tc.max_points)
    objective = VISCObjective(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    optimizer.load_state_dict(ckpt.optimizer)
    if lr is not None:
        for group in optimizer.param_groups:
            group["lr"] = lr
    model.train()
    t0, c0 = time.perf_counter(), time.process_time()
    for idx in batches(len(ds), tc.batch_size, steps, seed):
        loss = batch_loss(model, objective, collate([ds[i] for i in idx]))
        optimizer_step(optimizer, loss.total, model.parameters(), tc.grad_clip)
    done = {
        "from": str(run),
        "steps": steps,
        "seed": seed,
        "lr": optimizer.param_groups[0]["lr"],
        "loss": override,
        "dyn_labels": dyn_labels,
        "truth_tracked": truth_tracked,
        "train_logs": [f.log for f in train_logs],
        "cpu_s": time.process_time() - c0,
        "wall_s": time.perf_counter() - t0,
    }
    skip = ("optimizer", "files", "kind", "schema_version")
    manifest = {k: v for k, v in ckpt.manifest.items() if k not in skip}
    manifest.update(loss_config=config.to_dict(), step=ckpt.step + steps, probe=done)
    save_checkpoint(out, "best", model.eval(), optimizer, manifest)
    return done


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawTextHelpFormatter
    )
    parser.add_argument("--run", type=Path, required=True)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--steps", type=int, default=300)
    parser.add_argument("--lr", type=float, default=None, help="default: the run's")
    parser.add_argument("--loss", type=json.loads, default={}, help="LossConfig fields (JSON)")
    parser.add_argument("--dyn-labels", choices=DYN_LABELS, default="all")
    parser.add_argument("--truth-tracked", action="store_true")
    parser.add_argument("--data", type=Path, default=None, help="default: the run's --data")
    parser.add_argument("--seed", type=int, default=SEED, help="the shuffle's")
    args = parser.parse_args(argv)
    done = probe(
        args.run,
        args.out,
        args.steps,
        args.lr,
        args.loss,
        args.dyn_labels,
        args.truth_tracked,
        args.data,
        args.seed,
    )
    print(json.dumps(done, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
