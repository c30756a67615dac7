"""``visc train flow``: train the radar scene-flow model.

``visc train flow --data DIR --supervision {visc,self,depth,oracle} --out RUN [--steps N |
--epochs E | --patience P --min-delta D --min-steps N --max-steps N --max-minutes M]
[--batch-size B] [--lr LR] [--seed S] [--resume] [--device D] [--lambda-opt L]
[--opt-normalisation {metric,focal,pixels}] [--inference {plain,refined}]
[--dyn-labels {all,tracked}] [--lr-drop FACTOR [--drop-steps N]
[--drop-dyn-labels {all,tracked}]]``. Without ``--steps``/``--epochs`` it trains until
validation on the held-out logs stops improving (early stopping). Distributed:
``torchrun --nproc-per-node 2 -m visc train flow ...`` (gloo on CPU, NCCL on CUDA).
``--inference`` is the model's inference setting (``radarflow.model.with_inference``; default
``trainer.training.INFERENCE``; with ``--resume`` the run's own): the manifest carries it, so
validation and every later scorer of the run (``visc eval flow``, the gate, fine-tuning, the edge,
federated rounds) run the model under it. ``--dyn-labels tracked`` keeps L_dyn on the
radar-tracked movers only (default off); ``--lr-drop F`` goes on once from ``best`` at ``lr * F``
when the run stops; ``--drop-steps N`` makes that phase N steps (after patience or the cap),
``best`` its own lowest validation, with L_dyn on ``--drop-dyn-labels``
(``trainer.training.TrainConfig``). Under early stopping the command's default is that phase
(issue 17; ``trainer.training.config.LR_DROP``, ``DROP_STEPS``, ``DROP_DYN_LABELS``): ``--lr-drop
0.1 --drop-steps 300 --drop-dyn-labels tracked`` (``all`` beside a ``--supervision`` other than
``visc``: the oracle's labels are the truth); ``--no-lr-drop`` stops at once (the default
before; a run trained so resumes only with it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pydantic import ValidationError

from radarflow.data import DYN_LABELS
from radarflow.losses import OPTICAL_NORMALISATIONS, LossConfig, LossConfigError
from radarflow.model import INFERENCES
from shared.cli import fail
from trainer.data import SUPERVISIONS
from trainer.training import INFERENCE, TrainConfig, model_config_for, train
from trainer.training.config import (
    DEVICES,
    DROP_DYN_LABELS,
    DROP_STEPS,
    LR_DROP,
    MAX_STEPS,
    MIN_DELTA,
    MIN_STEPS,
    PATIENCE,
)

# The drop phase's defaults under early stopping.
_DROP = {"lr_drop": LR_DROP, "drop_steps": DROP_STEPS, "drop_dyn_labels": DROP_DYN_LABELS}
# Early-stopping flags: they mean nothing beside a fixed budget.
_STOPPING = (
    "patience",
    "min_delta",
    "min_steps",
    "max_steps",
    "max_minutes",
    "lr_drop",
    "drop_steps",
    "drop_dyn_labels",
)


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``flow`` under ``visc train``."""
    p = subparsers.add_parser("flow", help="train the radar scene-flow model")
    p.add_argument("--data", type=Path, required=True, help="folder of <vehicle>/<log>.mcap")
    p.add_argument("--supervision", choices=SUPERVISIONS, required=True)
    p.add_argument("--out", type=Path, required=True, help="run folder (checkpoints)")
    steps = p.add_mutually_exclusive_group()
    steps.add_argument("--steps", type=int, help="a fixed budget of optimiser steps")
    steps.add_argument("--epochs", type=int, help="a fixed budget of passes over the data")
    stop = p.add_argument_group("early stopping (the default: neither --steps nor --epochs)")
    stop.add_argument(
        "--patience", type=int, help=f"validations without improvement (default {PATIENCE})"
    )
    stop.add_argument(
        "--min-delta", type=float, help=f"relative fall that counts (default {MIN_DELTA})"
    )
    stop.add_argument("--min-steps", type=int, help=f"never stop before (default {MIN_STEPS})")
    stop.add_argument("--max-steps", type=int, help=f"the cap in steps (default {MAX_STEPS})")
    stop.add_argument("--max-minutes", type=float, help="a wall-clock cap (default none)")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-fraction", type=float, default=0.2, help="share of logs held out")
    p.add_argument("--val-every", type=int, help="steps between validations (default: epoch)")
    p.add_argument("--max-points", type=int, default=512, help="points kept per cloud")
    p.add_argument("--log-every", type=int, default=10, help="steps between progress lines")
    p.add_argument("--device", choices=DEVICES, default="auto")
    p.add_argument("--resume", action="store_true", help="continue from RUN/last.json")
    p.add_argument("--lambda-opt", type=float, default=0.1, help="λ_opt of L_flow (paper: 0.1)")
    p.add_argument(
        "--opt-normalisation",
        choices=OPTICAL_NORMALISATIONS,
        default="metric",
        help="units of L_opt's errors: metric (px * depth / focal, m²; default), focal, pixels",
    )
    p.add_argument(
        "--inference",
        choices=INFERENCES,
        help=f"the model's inference setting, carried by its manifest (default {INFERENCE}; "
        "with --resume: the run's own)",
    )
    p.add_argument(
        "--dyn-labels",
        choices=DYN_LABELS,
        default="all",
        help="L_dyn's targets: all (default) or tracked (the radar-tracked movers' only)",
    )
    stop.add_argument(
        "--lr-drop",
        type=float,
        help=f"when the run stops, go on once from best at lr times this (default {LR_DROP})",
    )
    stop.add_argument(
        "--no-lr-drop",
        action="store_true",
        help="stop when patience or the cap ends the run (no drop phase)",
    )
    stop.add_argument(
        "--drop-steps",
        type=int,
        help="the drop phase's steps, after patience or the cap; best is its own lowest "
        f"validation (default {DROP_STEPS})",
    )
    stop.add_argument(
        "--drop-dyn-labels",
        choices=DYN_LABELS,
        help=f"L_dyn's targets in the drop phase (default {DROP_DYN_LABELS} under visc "
        "supervision, else all)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Parse the configuration once and train."""
    given = {k: getattr(args, k) for k in _STOPPING if getattr(args, k) is not None}
    fixed = args.steps is not None or args.epochs is not None
    if given and fixed:
        flags = ", ".join("--" + k.replace("_", "-") for k in given)
        raise fail(f"train flow: {flags} apply to early stopping, not beside --steps/--epochs")
    if args.no_lr_drop and any(k in given for k in _DROP):
        raise fail("train flow: --no-lr-drop beside --lr-drop/--drop-steps/--drop-dyn-labels")
    if not fixed and not args.no_lr_drop:  # the oracle's camera-seen labels are the truth: kept
        labels = DROP_DYN_LABELS if args.supervision == "visc" else "all"
        given = {**_DROP, "drop_dyn_labels": labels, **given}
    try:
        config = TrainConfig(
            data=str(args.data),
            supervision=args.supervision,
            out=str(args.out),
            steps=args.steps,
            epochs=args.epochs,
            **given,
            batch_size=args.batch_size,
            lr=args.lr,
            seed=args.seed,
            val_fraction=args.val_fraction,
            val_every=args.val_every,
            max_points=args.max_points,
            log_every=args.log_every,
            device=args.device,
            resume=args.resume,
            dyn_labels=args.dyn_labels,
        )
    except ValidationError as err:
        raise fail(f"train flow: {err}") from err
    try:
        loss_config = LossConfig(
            lambda_opt=args.lambda_opt, opt_normalisation=args.opt_normalisation
        )
    except LossConfigError as err:
        raise fail(f"train flow: {err}") from err
    model_config = None if args.inference is None else model_config_for(args.inference)
    result = train(config, model_config, loss_config=loss_config)
    print(
        f"done: {result.step} steps ({result.stop_reason}), "
        f"best validation loss {result.best_val:.4f}, {result.out}"
    )
    return 0
