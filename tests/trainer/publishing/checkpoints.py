"""Small real checkpoints for the publishing and edge model tests."""

from __future__ import annotations

from pathlib import Path

import torch

from radarflow.model import ModelConfig, build_model
from trainer.training import save_checkpoint

SMALL = ModelConfig(
    hidden=8, feat_dim=8, encoder_k=(4,), encoder_radius=(2.0,), cost_k=4, local_k=4
)


def make_run(folder: Path, seed: int = 0, config: ModelConfig = SMALL) -> Path:
    """A run folder with a ``best`` checkpoint of a freshly initialised model (seeded)."""
    torch.manual_seed(seed)
    model = build_model(config)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    manifest = {
        "model_config": config.to_dict(),
        "train_config": {"supervision": "self"},
        "step": 1,
        "val_loss": 0.5,
        "data": {"logs": 1, "pairs": 10},
    }
    save_checkpoint(folder, "best", model, optimizer, manifest)
    return folder
