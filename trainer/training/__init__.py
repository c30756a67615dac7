"""Training of the radar scene-flow model: configuration, checkpoints and the loop."""

from trainer.training.checkpoint import (
    Checkpoint,
    load_checkpoint,
    load_model,
    manifest_path,
    save_checkpoint,
)
from trainer.training.config import INFERENCE, TrainConfig, model_config_for
from trainer.training.errors import CheckpointError, CheckpointNotFoundError, TrainConfigError
from trainer.training.loop import TrainResult, train, validate
from trainer.training.step import optimizer_step

__all__ = [
    "INFERENCE",
    "Checkpoint",
    "CheckpointError",
    "CheckpointNotFoundError",
    "TrainConfig",
    "TrainConfigError",
    "TrainResult",
    "load_checkpoint",
    "load_model",
    "manifest_path",
    "model_config_for",
    "optimizer_step",
    "save_checkpoint",
    "train",
    "validate",
]
