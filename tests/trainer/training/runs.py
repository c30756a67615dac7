"""A tiny training run's network, config and command, shared by the training-loop tests."""

from __future__ import annotations

import json
from pathlib import Path

from radarflow.model import ModelConfig
from trainer.training import TrainConfig
from visc.cli import build_parser

SMALL = ModelConfig(encoder_k=(4, 8), hidden=8, feat_dim=16, cost_k=8, local_k=4)


def tiny_config(data: Path, out: Path, **fields: object) -> TrainConfig:
    """A fast CPU run on ``data`` into ``out`` (validated every step); ``fields`` override."""
    values: dict[str, object] = {
        "data": str(data),
        "supervision": "visc",
        "out": str(out),
        "batch_size": 4,
        "lr": 3e-3,
        "seed": 3,
        "val_fraction": 0.5,
        "val_every": 1,
        "max_points": 64,
        "log_every": 1,
        "device": "cpu",
        "patience": 1,
        "min_steps": 0,
        "max_steps": 30,
    }
    values.update(fields)
    return TrainConfig.model_validate(values)


def tiny_command(data: Path, run: Path, supervision: str, *extra: str) -> dict[str, object]:
    """``visc train flow`` run small and fast on ``data`` into ``run``, under early stopping
    unless ``extra`` names ``--steps`` (a flag repeated in ``extra`` wins); its last manifest."""
    argv = ["train", "flow", "--data", str(data), "--supervision", supervision]
    argv += ["--out", str(run), "--device", "cpu", "--max-points", "64", "--batch-size", "4"]
    argv += ["--val-every", "1", "--seed", "3", "--val-fraction", "0.5"]
    if "--steps" not in extra:
        argv += ["--patience", "1", "--min-steps", "0", "--max-steps", "2"]
    args = build_parser().parse_args([*argv, *extra])
    assert args.func(args) == 0
    manifest: dict[str, object] = json.loads((run / "last.json").read_text())
    return manifest
