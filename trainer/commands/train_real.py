"""``visc train real``: fine-tune a simulation-trained model on real radar pairs.

``visc train real --init RUN --data DIR/train --val DIR/val --out OUT [--replay SIM]
[--steps N] [--pseudo-weight W] [--seg-weight W] [--trans-weight W] [--replay-weight W] ...``:
``L_self`` plus the Doppler pseudo-labels' pose and segmentation losses on the real pairs
(``trans`` only with ``--trans-weight``), plus the VISC loss of replayed labelled simulated
pairs from ``--replay``; ``OUT/best.*`` is the checkpoint with the lowest real validation loss
on ``--val`` among those whose held-out simulated VISC loss is within ``--sim-tolerance`` of
the initial model's (the initial model included). See docs/real-radar.md.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from pydantic import ValidationError

from radarflow.model import RIGID_PRIORS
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
    p.add_argument("--trans-weight", type=float, default=0.0, help="weight of L_trans (trans)")
    p.add_argument("--pseudo-weight", type=float, default=1.0, help="weight of L_pose (Doppler)")
    p.add_argument("--seg-weight", type=float, default=1.0, help="weight of L_seg (Doppler)")
    p.add_argument("--replay", type=Path, help="folder of labelled simulated logs to replay")
    p.add_argument("--replay-weight", type=float, default=1.0)
    p.add_argument("--replay-batch-size", type=int, default=4)
    p.add_argument("--replay-val-pairs", type=int, default=32)
    p.add_argument("--sim-tolerance", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--val-every", type=int, default=20)
    p.add_argument("--max-points", type=int, default=512)
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--device", choices=DEVICES, default="auto")
    p.add_argument(
        "--rigid-prior",
        choices=RIGID_PRIORS,
        help="the model's rigid motion for this run (default: the init checkpoint's)",
    )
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
            pseudo_weight=args.pseudo_weight,
            seg_weight=args.seg_weight,
            replay=None if args.replay is None else str(args.replay),
            replay_weight=args.replay_weight,
            replay_batch_size=args.replay_batch_size,
            replay_val_pairs=args.replay_val_pairs,
            sim_tolerance=args.sim_tolerance,
            seed=args.seed,
            val_every=args.val_every,
            max_points=args.max_points,
            log_every=args.log_every,
            device=args.device,
            rigid_prior=args.rigid_prior,
        )
    except ValidationError as err:
        raise fail(f"train real: {err}") from err
    result = finetune(config)
    print(
        f"done: {result.step} steps, best real validation loss {result.best_val:.4f} "
        f"at step {result.best_step}, {result.out}"
    )
    return 0
