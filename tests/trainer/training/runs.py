"""A tiny training run's network and config, shared by the training-loop tests."""

from __future__ import annotations

from pathlib import Path

from radarflow.model import ModelConfig
from trainer.training import TrainConfig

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
