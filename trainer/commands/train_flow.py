"""``visc train flow``: train the radar scene-flow model.

``visc train flow --data DIR --supervision {visc,self,depth,oracle} --out RUN [--steps N |
--epochs E] [--batch-size B] [--lr LR] [--seed S] [--resume] [--device D]
[--lambda-opt L] [--opt-normalisation {metric,focal,pixels}]``. Distributed:
``torchrun --nproc-per-node 2 -m visc train flow ...`` (gloo on CPU, NCCL on CUDA).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pydantic import ValidationError

from radarflow.losses import OPTICAL_NORMALISATIONS, LossConfig, LossConfigError
from shared.cli import fail
from trainer.data import SUPERVISIONS
from trainer.training import TrainConfig, train
from trainer.training.config import DEVICES


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``flow`` under ``visc train``."""
    p = subparsers.add_parser("flow", help="train the radar scene-flow model")
    p.add_argument("--data", type=Path, required=True, help="folder of <vehicle>/<log>.mcap")
    p.add_argument("--supervision", choices=SUPERVISIONS, required=True)
    p.add_argument("--out", type=Path, required=True, help="run folder (checkpoints)")
    steps = p.add_mutually_exclusive_group()
    steps.add_argument("--steps", type=int, help="optimiser steps in all")
    steps.add_argument("--epochs", type=int, default=1, help="passes over the data (default 1)")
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
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Parse the configuration once and train."""
    try:
        config = TrainConfig(
            data=str(args.data),
            supervision=args.supervision,
            out=str(args.out),
            steps=args.steps,
            epochs=args.epochs,
            batch_size=args.batch_size,
            lr=args.lr,
            seed=args.seed,
            val_fraction=args.val_fraction,
            val_every=args.val_every,
            max_points=args.max_points,
            log_every=args.log_every,
            device=args.device,
            resume=args.resume,
        )
    except ValidationError as err:
        raise fail(f"train flow: {err}") from err
    try:
        loss_config = LossConfig(
            lambda_opt=args.lambda_opt, opt_normalisation=args.opt_normalisation
        )
    except LossConfigError as err:
        raise fail(f"train flow: {err}") from err
    result = train(config, loss_config=loss_config)
    print(f"done: {result.step} steps, best validation loss {result.best_val:.4f}, {result.out}")
    return 0
