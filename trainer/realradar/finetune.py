"""Fine-tuning a simulation-trained checkpoint on real pairs (``visc train real``).

The objective is ``L_self + w_trans L_trans`` with ``trans`` as the rigid target
(:mod:`.objective`). Model selection compares the mean per-pair ``L_self`` on the validation
folder only (no truth, no ``trans``), the figure ``visc eval real`` reports as ``l_self``.
Checkpoints use :mod:`trainer.training`'s format, so ``visc eval flow``, ``visc eval real`` and
the edge read them like any other run.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from radarflow.model import RadarFlowNet, count_parameters
from trainer.realradar.evaluation import SelfLossMeter
from trainer.realradar.objective import RealObjective, real_batch
from trainer.realradar.pairs import RealPair, read_pairs
from trainer.training import load_model, optimizer_step, save_checkpoint
from trainer.training.config import Device

SCHEMA_VERSION = 1
SUPERVISION = "real:self+trans"  # what the manifest's train_config.supervision says


class FinetuneConfig(BaseModel):
    """Everything that decides a fine-tuning run.

    Attributes:
        init: run folder or checkpoint manifest to start from (its ``best`` by default).
        data: folder of training pair files.
        val: folder of validation pair files (model selection by ``L_self``).
        out: run folder for ``last.*`` and ``best.*``.
        steps: optimiser steps.
        batch_size: pairs per step.
        lr: Adam learning rate.
        trans_weight: weight of ``L_trans``.
        grad_clip: gradient-norm clip (0: none).
        seed: shuffling and any random initialisation.
        val_every: steps between validations (and at step 0, the initial model).
        max_points: points kept per cloud in training (validation scores every point).
        log_every: steps between progress lines.
        device: ``cpu`` or ``cuda`` (``auto``: CUDA when present).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: int = SCHEMA_VERSION
    supervision: str = SUPERVISION
    init: str
    data: str
    val: str
    out: str
    steps: int = Field(200, ge=1)
    batch_size: int = Field(8, ge=1)
    lr: float = Field(3e-4, gt=0)
    trans_weight: float = Field(1.0, ge=0)
    grad_clip: float = Field(10.0, ge=0)
    seed: int = 0
    val_every: int = Field(20, ge=1)
    max_points: int = Field(512, ge=8)
    log_every: int = Field(10, ge=1)
    device: Device = "auto"


@dataclass
class FinetuneResult:
    """What a run did: steps, validation history ``[(step, L_self)]``, best step and loss."""

    out: Path
    step: int
    best_step: int
    best_val: float
    history: list[tuple[int, float]] = field(default_factory=list)


@torch.no_grad()
def validation_loss(
    model: RadarFlowNet, pairs: list[RealPair], device: torch.device, meter: SelfLossMeter
) -> float:
    """Mean per-pair ``L_self`` of the model's flow (one pair at a time, every point)."""
    was_training = model.training
    model.eval()
    values = []
    for p in pairs:
        pc1 = torch.from_numpy(np.ascontiguousarray(p.pc1))[None].to(device)
        pc2 = torch.from_numpy(np.ascontiguousarray(p.pc2))[None].to(device)
        values.append(meter(p, model(pc1, pc2).flow[0]))
    model.train(was_training)
    return float(np.mean(values))


def _summary(pairs: list[RealPair], folder: str) -> dict[str, object]:
    return {
        "folder": folder,
        "pairs": len(pairs),
        "names": [p.name for p in pairs],
        "points_mean": float(np.mean([len(p.pc1) for p in pairs])),
    }


def finetune(config: FinetuneConfig, stream: TextIO | None = None) -> FinetuneResult:
    """Run the fine-tuning described by ``config``."""
    stream = stream or sys.stdout

    def say(line: str) -> None:
        print(line, file=stream, flush=True)

    use_cuda = config.device == "cuda" or (config.device == "auto" and torch.cuda.is_available())
    device = torch.device("cuda" if use_cuda else "cpu")
    train_pairs, val_pairs = read_pairs(config.data), read_pairs(config.val)
    torch.manual_seed(config.seed)
    model, init = load_model(config.init)
    model = model.to(device).train()
    objective = RealObjective(config.trans_weight).to(device)
    meter = SelfLossMeter(objective.self_config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    rng = np.random.default_rng(config.seed)
    out = Path(config.out)
    data_summary = {
        "train": _summary(train_pairs, config.data),
        "val": _summary(val_pairs, config.val),
    }
    init_info = {
        "checkpoint": str(init.path),
        "step": init.step,
        "train_config": init.manifest.get("train_config"),
    }
    say(
        f"fine-tune {init.path} (step {init.step}): {len(train_pairs)} train pairs, "
        f"{len(val_pairs)} val pairs, {count_parameters(model)} parameters on {device}, "
        f"{config.steps} steps"
    )

    step, best_step, best_val = 0, 0, math.inf
    history: list[tuple[int, float]] = []

    def checkpoint(name: str, val: float) -> None:
        manifest = {
            "model_config": model.config.to_dict(),
            "objective": objective.to_dict(),
            "train_config": config.model_dump(mode="json"),
            "init": init_info,
            "step": step,
            "val_loss": val,
            "val_metric": "mean per-pair L_self on the val folder",
            "best_val": best_val,
            "best_step": best_step,
            "history": history,
            "data": data_summary,
        }
        save_checkpoint(out, name, model, optimizer, manifest)

    def validate() -> None:
        nonlocal best_val, best_step
        val = validation_loss(model, val_pairs, device, meter)
        history.append((step, val))
        improved = val < best_val
        if improved:
            best_val, best_step = val, step
        checkpoint("last", val)
        if improved:
            checkpoint("best", val)
        say(f"val step {step} L_self {val:.4f}{' (best)' if improved else ''}")

    validate()  # step 0: the zero-shot model is a candidate too
    order: list[int] = []
    t0, seen = time.perf_counter(), 0
    while step < config.steps:
        if len(order) < config.batch_size:
            order += rng.permutation(len(train_pairs)).tolist()
        idx, order = order[: config.batch_size], order[config.batch_size :]
        rb = real_batch([train_pairs[i] for i in idx], config.max_points).to(device)
        b = rb.batch
        loss = objective(model(b.pc1, b.pc2, b.mask1, b.mask2), rb)
        optimizer_step(optimizer, loss.total, model.parameters(), config.grad_clip)
        step += 1
        seen += len(idx)
        if step % config.log_every == 0 or step == config.steps:
            rate = seen / max(time.perf_counter() - t0, 1e-9)
            terms = " ".join(f"{k} {float(v.detach()):.4f}" for k, v in loss.terms.items())
            say(
                f"step {step}/{config.steps} loss {float(loss.total.detach()):.4f} {terms} "
                f"pairs/s {rate:.1f}"
            )
            t0, seen = time.perf_counter(), 0
        if step % config.val_every == 0 or step == config.steps:
            validate()
    return FinetuneResult(out, step, best_step, best_val, history)
