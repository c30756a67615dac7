"""The training loop for the radar scene-flow model (nanoGPT style: reads top to bottom).

Switches in plain sight: the supervision mode (which targets the pairs carry), the device, and
distributed data parallel when launched by ``torchrun`` (gloo on CPU, NCCL on CUDA; rank 0
validates nothing extra, it only writes checkpoints and progress lines). Validation uses the
same supervision as training on held-out logs, never the simulator's truth (except ``oracle``,
whose labels are the truth).

How long: ``steps`` or ``epochs`` fix the budget; with neither, the run stops when validation
stops improving (:class:`~trainer.training.stopping.EarlyStopping`: patience, a minimum and a cap
in steps, optionally wall time). Either way ``best`` is the checkpoint of the lowest validation
loss, and the last progress line says why the run stopped.

The model's inference setting (``radarflow.model.INFERENCES``; default
:data:`~trainer.training.config.INFERENCE`) is part of its config, so the manifest carries it and
validation (eval mode) scores what every later user of the checkpoint runs.

Opt-in (issue 17; default off, and then absent from the manifest): ``dyn_labels`` ``tracked``
keeps L_dyn on the radar-tracked movers only (training and validation pairs alike), and
``lr_drop`` goes on once after early stopping from ``best`` at a lower learning rate: the step
count keeps rising (the manifest's ``lr_drop`` says at which step it restarted from which).
With ``drop_steps`` that phase is a fixed budget (made after patience or the cap) whose own
lowest validation is ``best``, and ``drop_dyn_labels`` names L_dyn's targets in it.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import torch
import torch.distributed as dist
from torch.nn.parallel import DistributedDataParallel
from torch.utils.data import DistributedSampler

from radarflow.data import DynLabels, batch_loss, with_dyn_labels
from radarflow.losses import LossConfig, VISCObjective
from radarflow.model import ModelConfig, RadarFlowNet, build_model, count_parameters, inference_name
from trainer.data import PairDataset, PairSample, collate, find_logs, split_by_log
from trainer.training.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from trainer.training.config import TrainConfig, model_config_for
from trainer.training.errors import CheckpointNotFoundError, TrainConfigError
from trainer.training.process_group import join_process_group
from trainer.training.step import optimizer_step


@dataclass
class TrainResult:
    """What a run did: its steps, validation history ``[(step, loss)]``, best loss, why it ended."""

    out: Path
    step: int
    best_val: float
    history: list[tuple[int, float]] = field(default_factory=list)
    stop_reason: str = ""


def _device(choice: str, rank: int) -> torch.device:
    if choice == "cpu" or (choice == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise TrainConfigError("--device cuda: no CUDA device is available")
    return torch.device("cuda", rank % torch.cuda.device_count())


def _epoch_batches(
    sampler: DistributedSampler[PairSample], epoch: int, size: int
) -> list[list[int]]:
    sampler.set_epoch(epoch)  # the shuffle is seeded by (seed, epoch): same order on resume
    order = [int(i) for i in sampler]  # type: ignore[call-overload]  # yields indices
    return [order[i : i + size] for i in range(0, len(order), size)]


@torch.no_grad()
def validate(
    model: torch.nn.Module,
    objective: VISCObjective,
    dataset: PairDataset,
    batch_size: int,
    device: torch.device,
) -> float:
    """Mean loss per pair over ``dataset`` (in order, no gradient)."""
    model.eval()
    total, count = 0.0, 0
    for i in range(0, len(dataset), batch_size):
        batch = collate([dataset[j] for j in range(i, min(i + batch_size, len(dataset)))])
        total += float(batch_loss(model, objective, batch.to(device)).total) * len(batch)
        count += len(batch)
    model.train()
    return total / max(count, 1)


def _resume_point(out: Path) -> Checkpoint:
    try:
        return load_checkpoint(out, "last")
    except CheckpointNotFoundError as err:
        raise TrainConfigError(f"--resume: {err}") from err


def train(
    config: TrainConfig,
    model_config: ModelConfig | None = None,
    loss_config: LossConfig | None = None,
    stream: TextIO | None = None,
) -> TrainResult:
    """Run (or resume) the training described by ``config``; see the module docstring.

    ``model_config`` None: a resumed run keeps its checkpoint's, a new run takes
    :func:`~trainer.training.config.model_config_for`'s default (its inference setting).
    """
    stream = stream or sys.stdout
    out = Path(config.out)

    # -- distributed: torchrun sets the rendezvous environment, init_process_group reads it
    distributed = join_process_group(
        config.device == "cuda" or (config.device == "auto" and torch.cuda.is_available())
    )
    rank = dist.get_rank() if distributed else 0
    world = dist.get_world_size() if distributed else 1
    master = rank == 0
    device = _device(config.device, rank)

    def say(line: str) -> None:
        if master:
            print(line, file=stream, flush=True)

    # -- data: a split by whole logs, then pairs with the supervision's targets
    logs = find_logs(config.data)
    train_logs, val_logs = split_by_log(logs, config.val_fraction, config.seed)
    if config.val_fraction > 0 and not val_logs:
        raise TrainConfigError(
            f"{config.data}: {len(logs)} log(s) cannot be split by log for validation; "
            "add logs or pass --val-fraction 0 (then validation uses the training logs)"
        )
    train_set = PairDataset.from_logs(train_logs, config.supervision, config.max_points)
    val_set = (
        PairDataset.from_logs(val_logs, config.supervision, config.max_points)
        if val_logs
        else train_set
    )
    base_sets = (train_set, val_set)

    def labelled(labels: DynLabels) -> tuple[PairDataset, PairDataset]:  # L_dyn's targets
        if labels == "all":
            return base_sets
        train_l, val_l = (
            PairDataset([with_dyn_labels(s, labels) for s in d.samples], d.max_points)
            for d in base_sets
        )
        return train_l, val_l

    train_set, val_set = labelled(config.dyn_labels)
    if len(train_set) == 0:
        raise TrainConfigError(f"{config.data}: no training pairs")
    data_summary = {"train": train_set.summary(), "val": val_set.summary(), "world": world}
    sampler: DistributedSampler[PairSample] = DistributedSampler(
        train_set, num_replicas=world, rank=rank, shuffle=True, seed=config.seed
    )
    per_epoch = math.ceil(sampler.num_samples / config.batch_size)
    stopping = config.early_stopping()
    if config.steps is not None:
        total_steps = config.steps
    elif config.epochs is not None:
        total_steps = config.epochs * per_epoch
    else:
        total_steps = config.max_steps
    val_every = config.val_every or per_epoch

    # -- model, objective, optimizer (seeded: the same seed gives the same run); no model
    # config given: a resumed run's own, a new run's the default (its inference setting)
    resumed = _resume_point(out) if config.resume else None
    if model_config is None:
        model_config = resumed.model_config if resumed is not None else model_config_for()
    torch.manual_seed(config.seed)
    loss_config = loss_config or LossConfig()
    raw_model: RadarFlowNet = build_model(model_config).to(device)
    objective = VISCObjective(loss_config).to(device)
    optimizer = torch.optim.Adam(
        raw_model.parameters(), lr=config.lr, weight_decay=config.weight_decay
    )
    step, best_val = 0, math.inf
    history: list[tuple[int, float]] = []
    drop: dict[str, float] | None = None  # the lr drop once made: at_step, from_step, lr

    # -- resume: weights, optimizer state, step and best validation loss of `last`
    if resumed is not None:
        ckpt = resumed
        saved = TrainConfig.model_validate(ckpt.manifest["train_config"])
        changed = saved.differences(config)
        if ckpt.model_config != model_config:
            changed.append("model_config")
        if LossConfig.from_dict(ckpt.manifest["loss_config"]) != loss_config:
            changed.append("loss_config")
        if changed:
            raise TrainConfigError(f"--resume: {ckpt.path} differs in {changed}")
        raw_model.load_state_dict(ckpt.weights)
        optimizer.load_state_dict(ckpt.optimizer)
        step, best_val = ckpt.step, float(ckpt.manifest["best_val"])
        history = [(int(s), float(v)) for s, v in ckpt.manifest["history"]]
        drop = ckpt.manifest.get("lr_drop")
        if drop is not None:
            train_set, val_set = labelled(config.labels_after_drop)
            if config.drop_steps is not None:
                total_steps = int(drop["at_step"]) + config.drop_steps
        say(f"resumed {ckpt.path} at step {step}")
    model: torch.nn.Module = DistributedDataParallel(raw_model) if distributed else raw_model

    if stopping is None:
        budget = f"{total_steps} steps (fixed)"
    else:
        watched = "held-out logs" if val_logs else "the training logs (no held-out share)"
        budget = (
            f"until validation on {watched} stops improving by {config.min_delta:.1%} for "
            f"{config.patience} validations, every {val_every} steps, at least "
            f"{config.min_steps} and at most {config.max_steps} steps"
        )
        if config.max_minutes is not None:
            budget += f" or {config.max_minutes:g} minutes"
        if config.lr_drop is not None:
            budget += f"; then once from best at lr x {config.lr_drop:g}"
            if config.drop_steps is not None:
                budget += f", {config.drop_steps} steps, L_dyn on {config.labels_after_drop} labels"
    say(
        f"train {config.supervision}: {len(train_set)} pairs from {len(train_logs)} logs, "
        f"val {len(val_set)} pairs from {len(val_logs) or len(train_logs)} logs, "
        f"{count_parameters(raw_model)} parameters ({inference_name(model_config)} inference), "
        f"{world} process(es) on {device}, "
        f"{budget}"
    )

    def checkpoint(name: str, val: float) -> None:
        manifest = {
            "model_config": model_config.to_dict(),
            "loss_config": loss_config.to_dict(),
            "train_config": config.manifest_dump(),
            "step": step,
            "epoch": step // per_epoch,
            "val_loss": val,
            "best_val": best_val,
            "history": history,
            "data": data_summary,
        }
        if drop is not None:
            manifest["lr_drop"] = drop
        save_checkpoint(out, name, raw_model, optimizer, manifest)

    def since_drop() -> list[tuple[int, float]]:  # after an lr drop: its best and what followed
        if drop is None:
            return history
        return [h for h in history if h[0] == drop["from_step"] or h[0] > drop["at_step"]]

    def why_stop() -> str | None:
        if drop is not None and config.drop_steps is not None:  # a fixed budget after the drop
            done = step >= total_steps
            return f"the {config.drop_steps} steps after the lr drop are done" if done else None
        if stopping is not None and history:
            reason = stopping.reason(since_drop(), step)
            if reason is not None:
                return reason
        if step >= total_steps:
            return f"the fixed budget of {total_steps} steps is done"
        return None

    def out_of_time() -> bool:  # rank 0's clock decides, so every process stops together
        if config.max_minutes is None or stopping is None:
            return False
        late = torch.tensor(float(time.monotonic() >= deadline))
        if distributed:
            dist.broadcast(late, src=0)
        return bool(late.item())

    def drop_lr(stop: str | None) -> str | None:
        """Once, when patience (with ``drop_steps`` also the cap) ends the run: go on from
        ``best`` at ``lr * lr_drop``."""
        nonlocal drop, total_steps, best_val, train_set, val_set
        if stop is None or config.lr_drop is None or drop is not None or stopping is None:
            return stop
        if config.drop_steps is None and (
            not stopping.out_of_patience(history, step) or step >= total_steps
        ):
            return stop  # the cap leaves no step for it (a resume with a higher cap drops)
        best = load_checkpoint(out, "best")
        raw_model.load_state_dict(best.weights)
        optimizer.load_state_dict(best.optimizer)
        for group in optimizer.param_groups:
            group["lr"] *= config.lr_drop
        lr = float(optimizer.param_groups[0]["lr"])
        drop = {"at_step": step, "from_step": best.step, "lr": lr}
        say(f"lr drop at step {step} ({stop}): from best (step {best.step}) at lr {lr:g}")
        if config.drop_steps is not None:  # its own budget, labels and best
            total_steps, best_val = step + config.drop_steps, math.inf
            train_set, val_set = labelled(config.labels_after_drop)
            say(f"then {config.drop_steps} steps, L_dyn on {config.labels_after_drop} labels")
        return why_stop()

    # -- the loop
    model.train()
    epoch, batches = -1, []
    t0, pairs_seen = time.perf_counter(), 0
    deadline = time.monotonic() + 60.0 * (config.max_minutes or 0.0)
    stop = drop_lr(why_stop())  # a resumed run that had already stopped stays stopped
    while stop is None:
        if step // per_epoch != epoch:
            epoch = step // per_epoch
            batches = _epoch_batches(sampler, epoch, config.batch_size)
        batch = collate([train_set[i] for i in batches[step % per_epoch]]).to(device)
        loss = batch_loss(model, objective, batch)
        optimizer_step(optimizer, loss.total, raw_model.parameters(), config.grad_clip)
        step += 1
        pairs_seen += len(batch) * world

        if step % config.log_every == 0 or step == total_steps:
            rate = pairs_seen / max(time.perf_counter() - t0, 1e-9)
            terms = " ".join(f"{k} {float(v.detach()):.4f}" for k, v in loss.terms.items())
            head = f"step {step}/{total_steps} loss {float(loss.total.detach()):.4f}"
            say(f"{head} {terms} pairs/s {rate:.1f}")
            t0, pairs_seen = time.perf_counter(), 0

        if step % val_every == 0 or step == total_steps:
            val = validate(raw_model, objective, val_set, config.batch_size, device)
            history.append((step, val))
            improved = val < best_val
            best_val = min(best_val, val)
            if master:
                checkpoint("last", val)
                if improved:
                    checkpoint("best", val)
            say(f"val step {step} loss {val:.4f}{' (best)' if improved else ''}")
            if distributed:
                dist.barrier()
            stop = drop_lr(why_stop())
            if stop is None and out_of_time():
                stop = f"reached the cap of {config.max_minutes:g} minutes"

    ranked = history
    if drop is not None and config.drop_steps is not None:
        ranked = [h for h in history if h[0] > drop["at_step"]]
    best_step = min(ranked, key=lambda h: h[1])[0] if ranked else step
    say(f"stopped at step {step}: {stop}; best validation loss {best_val:.4f} at step {best_step}")
    return TrainResult(out, step, best_val, history, stop or "")
