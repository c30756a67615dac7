"""``visc train real``: fine-tune a simulation-trained model on real radar pairs.

``visc train real --init RUN --data DIR/train --val DIR/val --out OUT [--steps N]
[--batch-size B] [--lr LR] [--trans-weight W] [--seed S] [--val-every N] [--device D]``:
``L_self + W · L_trans`` with each pair's ``trans`` as the rigid target; ``OUT/best.*`` is the
checkpoint with the lowest mean ``L_self`` on ``--val`` (the initial model included).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pydantic import ValidationError

from shared.cli import fail
from trainer.realradar import FinetuneConfig, finetune
from trainer.training.config import DEVICES


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``real`` under ``visc train``."""
    p = subparsers.add_parser("real", help="fine-tune a model on real radar pairs (raflow-demo)")
    p.add_argument("--init", type=Path, required=True, help="run folder or checkpoint manifest")
    p.add_argument("--data", type=Path, required=True, help="folder of training pair files")
    p.add_argument("--val", type=Path, required=True, help="folder of validation pair files")
    p.add_argument("--out", type=Path, required=True, help="run folder (checkpoints)")
    p.add_argument("--steps", type=int, default=200)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--trans-weight", type=float, default=1.0, help="weight of L_trans")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-every", type=int, default=20)
    p.add_argument("--max-points", type=int, default=512)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--device", choices=DEVICES, default="auto")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Parse the configuration once and fine-tune."""
    try:
        config = FinetuneConfig(
            init=str(args.init),
            data=str(args.data),
            val=str(args.val),
            out=str(args.out),
            steps=args.steps,
            batch_size=args.batch_size,
            lr=args.lr,
            trans_weight=args.trans_weight,
            seed=args.seed,
            val_every=args.val_every,
            max_points=args.max_points,
            log_every=args.log_every,
            device=args.device,
        )
    except ValidationError as err:
        raise fail(f"train real: {err}") from err
    result = finetune(config)
    print(
        f"done: {result.step} steps, best validation L_self {result.best_val:.4f} "
        f"at step {result.best_step}, {result.out}"
    )
    return 0
