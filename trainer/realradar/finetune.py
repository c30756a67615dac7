"""Fine-tuning a simulation-trained checkpoint on real pairs (``visc train real``).

The sim-to-real recipe (docs/real-radar.md): the objective of :mod:`.objective` on real pairs
(``L_self`` and the Doppler pseudo-labels of :mod:`.pseudo`; ``L_trans`` against ``trans`` only
when asked), plus ``replay_weight ·`` the VISC loss of a replayed simulated batch
(:mod:`.replay`). Model selection uses validation data only: the mean per-pair real objective
(without ``L_trans``) on the ``val`` folder, and, with replay, only among checkpoints whose VISC
loss on the held-out simulated logs of the replay folder is within ``sim_tolerance`` of the
initial model's. Checkpoints use :mod:`trainer.training`'s format, so ``visc eval flow``,
``visc eval real`` and the edge read them like any other run.
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field

from radarflow.losses import LossConfig, VISCObjective
from radarflow.model import RadarFlowNet, count_parameters, rebuilt
from radarflow.model.config import RigidPrior
from trainer.data import PairDataset, collate, find_logs, split_by_log
from trainer.realradar.objective import RealObjective, real_batch
from trainer.realradar.pairs import RealPair, read_pairs
from trainer.realradar.pseudo import PseudoLabel, doppler_pseudo_label
from trainer.realradar.replay import ReplayStream
from trainer.training import load_model, optimizer_step, save_checkpoint
from trainer.training.config import Device

SCHEMA_VERSION = 2


class FinetuneConfig(BaseModel):
    """Everything that decides a fine-tuning run.

    Attributes:
        init: run folder or checkpoint manifest to start from (its ``best`` by default).
        data: folder of training pair files.
        val: folder of validation pair files (model selection by ``L_self``).
        out: run folder for ``last.*`` and ``best.*``.
        steps: optimiser steps (0: the initial model, validated and saved as ``best``).
        batch_size: pairs per step.
        lr: Adam learning rate.
        trans_weight: weight of ``L_trans`` against ``trans`` (0: ``trans`` is not read).
        pseudo_weight: weight of ``L_pose`` against the Doppler pseudo-label's ``T_21``.
        seg_weight: weight of ``L_seg`` against the Doppler static/dynamic split.
        replay: folder of labelled simulated logs to replay (None: no replay).
        replay_weight: weight of the replayed batch's VISC loss.
        replay_batch_size: simulated pairs per step.
        replay_val_fraction: share of the replay logs held out (whole logs, split by ``seed``
            as ``visc train flow`` splits) to measure forgetting; never replayed.
        replay_val_pairs: at most this many held-out simulated pairs per validation (evenly
            spaced).
        sim_tolerance: a checkpoint is eligible as ``best`` only if its held-out simulated VISC
            loss is at most ``1 + sim_tolerance`` times the initial model's.
        grad_clip: gradient-norm clip (0: none).
        seed: shuffling and any random initialisation.
        val_every: steps between validations (and at step 0, the initial model).
        max_points: points kept per cloud in training (validation scores every point).
        log_every: steps between progress lines.
        device: ``cpu`` or ``cuda`` (``auto``: CUDA when present).
        rigid_prior: the model's ``ModelConfig.rigid_prior`` for this run (None: the init
            checkpoint's); the weights carry over, as the option adds none.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    schema_version: int = SCHEMA_VERSION
    init: str
    data: str
    val: str
    out: str
    steps: int = Field(200, ge=0)
    batch_size: int = Field(8, ge=1)
    lr: float = Field(3e-4, gt=0)
    trans_weight: float = Field(0.0, ge=0)
    pseudo_weight: float = Field(1.0, ge=0)
    seg_weight: float = Field(1.0, ge=0)
    replay: str | None = None
    replay_weight: float = Field(1.0, ge=0)
    replay_batch_size: int = Field(4, ge=1)
    replay_val_fraction: float = Field(0.2, gt=0, lt=1)
    replay_val_pairs: int = Field(32, ge=1)
    sim_tolerance: float = Field(0.1, ge=0)
    grad_clip: float = Field(10.0, ge=0)
    seed: int = 0
    val_every: int = Field(20, ge=1)
    max_points: int = Field(512, ge=8)
    log_every: int = Field(10, ge=1)
    device: Device = "auto"
    rigid_prior: RigidPrior | None = None

    @property
    def supervision(self) -> str:
        """What the manifest's ``train_config.supervision`` says, e.g. ``real:self+pseudo+seg``."""
        parts = ["self"]
        for name, w in (("pseudo", self.pseudo_weight), ("seg", self.seg_weight)):
            parts += [name] if w > 0 else []
        parts += ["trans"] if self.trans_weight > 0 else []
        parts += ["replay:visc"] if self.replay is not None and self.replay_weight > 0 else []
        return "real:" + "+".join(parts)


@dataclass
class FinetuneResult:
    """What a run did: steps, validation history ``[(step, real val, sim val or None)]``, best
    step and its real validation loss."""

    out: Path
    step: int
    best_step: int
    best_val: float
    history: list[tuple[int, float, float | None]] = field(default_factory=list)


@torch.no_grad()
def validation_loss(
    model: RadarFlowNet,
    pairs: list[RealPair],
    device: torch.device,
    objective: RealObjective,
    labels: list[PseudoLabel] | None = None,
) -> float:
    """Mean per-pair real objective of the model (one pair at a time, every point)."""
    was_training = model.training
    model.eval()
    values = []
    for i, p in enumerate(pairs):
        rb = real_batch([p], None, None if labels is None else [labels[i]]).to(device)
        b = rb.batch
        out = model(b.pc1, b.pc2, b.mask1, b.mask2, interval=b.dt)
        values.append(float(objective(out, rb).total))
    model.train(was_training)
    return float(np.mean(values))


@torch.no_grad()
def sim_validation_loss(
    model: RadarFlowNet, data: PairDataset, device: torch.device, objective: VISCObjective
) -> float:
    """Mean per-pair VISC loss on held-out simulated pairs (one pair at a time)."""
    was_training = model.training
    model.eval()
    values = []
    for s in data.samples:
        b = collate([s]).to(device)
        out = model(b.pc1, b.pc2, b.mask1, b.mask2, interval=b.dt)
        values.append(float(objective(out, b.pc1, b.pc2, b.targets, b.mask1, b.mask2).total))
    model.train(was_training)
    return float(np.mean(values))


def with_rigid_prior(model: RadarFlowNet, rigid_prior: str | None) -> RadarFlowNet:
    """``model`` with ``ModelConfig.rigid_prior`` set (the same weights); itself when None/same."""
    if rigid_prior is None or rigid_prior == model.config.rigid_prior:
        return model
    return rebuilt(model, dataclasses.replace(model.config, rigid_prior=rigid_prior))


def select_best(
    history: list[tuple[int, float, float | None]], sim_tolerance: float
) -> tuple[int, float]:
    """The step with the lowest real validation loss among the eligible ones, and that loss.

    Eligible: every entry without a simulated figure, or whose simulated validation loss is at
    most ``1 + sim_tolerance`` times the first entry's (the initial model, always eligible).
    """
    if not history:
        raise ValueError("select_best: empty history")
    sim0 = history[0][2]
    best_step, best_val = history[0][0], history[0][1]
    for step, real, sim in history:
        ok = sim is None or sim0 is None or sim <= (1.0 + sim_tolerance) * sim0
        if ok and real < best_val:
            best_step, best_val = step, real
    return best_step, best_val


def _summary(pairs: list[RealPair], folder: str) -> dict[str, object]:
    return {
        "folder": folder,
        "pairs": len(pairs),
        "names": [p.name for p in pairs],
        "points_mean": float(np.mean([len(p.pc1) for p in pairs])),
    }


def _replay_data(
    config: FinetuneConfig, loss_config: LossConfig
) -> tuple[ReplayStream, PairDataset, dict[str, object]] | None:
    if config.replay is None or config.replay_weight == 0:
        return None
    logs = find_logs(config.replay)
    train_logs, val_logs = split_by_log(logs, config.replay_val_fraction, config.seed)
    train_set = PairDataset.from_logs(train_logs, "visc", config.max_points)
    val_all = PairDataset.from_logs(val_logs or train_logs, "visc", config.max_points)
    keep = np.unique(np.linspace(0, len(val_all) - 1, config.replay_val_pairs).round().astype(int))
    val_set = PairDataset([val_all[int(i)] for i in keep], config.max_points)
    stream = ReplayStream(train_set.samples, config.replay_batch_size, config.seed)
    summary: dict[str, object] = {"train": train_set.summary(), "val": val_set.summary()}
    return stream, val_set, summary


def finetune(config: FinetuneConfig, stream: TextIO | None = None) -> FinetuneResult:
    """Run the fine-tuning described by ``config``."""
    stream = stream or sys.stdout

    def say(line: str) -> None:
        print(line, file=stream, flush=True)

    use_cuda = config.device == "cuda" or (config.device == "auto" and torch.cuda.is_available())
    device = torch.device("cuda" if use_cuda else "cpu")
    train_pairs, val_pairs = read_pairs(config.data), read_pairs(config.val)
    pseudo = config.pseudo_weight > 0 or config.seg_weight > 0
    train_labels = [doppler_pseudo_label(p) for p in train_pairs] if pseudo else None
    val_labels = [doppler_pseudo_label(p) for p in val_pairs] if pseudo else None
    torch.manual_seed(config.seed)
    model, init = load_model(config.init)
    model = with_rigid_prior(model, config.rigid_prior)
    model = model.to(device).train()
    objective = RealObjective(
        config.trans_weight, pseudo_weight=config.pseudo_weight, seg_weight=config.seg_weight
    ).to(device)
    val_objective = RealObjective(  # no trans: selection never reads the odometry
        0.0, pseudo_weight=config.pseudo_weight, seg_weight=config.seg_weight
    ).to(device)
    raw_loss = init.manifest.get("loss_config")
    loss_config = LossConfig.from_dict(raw_loss) if isinstance(raw_loss, dict) else LossConfig()
    sim_objective = VISCObjective(loss_config).to(device)
    replay = _replay_data(config, loss_config)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr)
    rng = np.random.default_rng(config.seed)
    out = Path(config.out)
    data_summary: dict[str, object] = {
        "train": _summary(train_pairs, config.data),
        "val": _summary(val_pairs, config.val),
    }
    if replay is not None:
        data_summary["replay"] = replay[2]
    init_info = {
        "checkpoint": str(init.path),
        "step": init.step,
        "train_config": init.manifest.get("train_config"),
    }
    say(
        f"fine-tune {init.path} (step {init.step}): {len(train_pairs)} train pairs, "
        f"{len(val_pairs)} val pairs, {count_parameters(model)} parameters on {device}, "
        f"{config.steps} steps, {config.supervision}"
        + (f", replay {len(replay[0].samples)} sim pairs" if replay is not None else "")
    )

    step, best_step, best_val = 0, 0, math.inf
    history: list[tuple[int, float, float | None]] = []

    def checkpoint(name: str, val: float, sim_val: float | None) -> None:
        manifest = {
            "model_config": model.config.to_dict(),
            "loss_config": loss_config.to_dict(),
            "objective": objective.to_dict(),
            "train_config": config.model_dump(mode="json") | {"supervision": config.supervision},
            "init": init_info,
            "step": step,
            "val_loss": val,
            "sim_val_loss": sim_val,
            "val_metric": "mean per-pair real objective (no L_trans) on the val folder",
            "selection": "lowest val_loss among checkpoints whose sim_val_loss is within "
            f"{config.sim_tolerance:g} of step 0's",
            "best_val": best_val,
            "best_step": best_step,
            "history": history,
            "data": data_summary,
        }
        save_checkpoint(out, name, model, optimizer, manifest)

    def validate() -> None:
        nonlocal best_val, best_step
        val = validation_loss(model, val_pairs, device, val_objective, val_labels)
        sim_val = None
        if replay is not None:
            sim_val = sim_validation_loss(model, replay[1], device, sim_objective)
        history.append((step, val, sim_val))
        new_step, new_val = select_best(history, config.sim_tolerance)
        improved = new_step == step
        best_step, best_val = new_step, new_val
        checkpoint("last", val, sim_val)
        if improved:
            checkpoint("best", val, sim_val)
        sim = "" if sim_val is None else f" sim VISC {sim_val:.4f}"
        say(f"val step {step} real {val:.4f}{sim}{' (best)' if improved else ''}")

    validate()  # step 0: the initial model is a candidate too
    order: list[int] = []
    t0, seen = time.perf_counter(), 0
    while step < config.steps:
        if len(order) < config.batch_size:
            order += rng.permutation(len(train_pairs)).tolist()
        idx, order = order[: config.batch_size], order[config.batch_size :]
        labels = None if train_labels is None else [train_labels[i] for i in idx]
        rb = real_batch([train_pairs[i] for i in idx], config.max_points, labels).to(device)
        b = rb.batch
        loss = objective(model(b.pc1, b.pc2, b.mask1, b.mask2, interval=b.dt), rb)
        total, terms = loss.total, dict(loss.terms)
        if replay is not None:
            sb = replay[0].next_batch().to(device)
            sim_out = model(sb.pc1, sb.pc2, sb.mask1, sb.mask2, interval=sb.dt)
            sim_loss = sim_objective(sim_out, sb.pc1, sb.pc2, sb.targets, sb.mask1, sb.mask2)
            total = total + config.replay_weight * sim_loss.total
            terms["replay"] = sim_loss.total
        optimizer_step(optimizer, total, model.parameters(), config.grad_clip)
        step += 1
        seen += len(idx)
        if step % config.log_every == 0 or step == config.steps:
            rate = seen / max(time.perf_counter() - t0, 1e-9)
            line = " ".join(f"{k} {float(v.detach()):.4f}" for k, v in terms.items())
            say(
                f"step {step}/{config.steps} loss {float(total.detach()):.4f} {line} "
                f"pairs/s {rate:.1f}"
            )
            t0, seen = time.perf_counter(), 0
        if step % config.val_every == 0 or step == config.steps:
            validate()
    return FinetuneResult(out, step, best_step, best_val, history)
