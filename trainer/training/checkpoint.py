"""Checkpoints of the radar flow network, in the one checkpoint format (:mod:`shared.checkpoints`).

A checkpoint ``NAME`` in a run folder is three files: ``NAME.safetensors`` (model weights),
``NAME.optim.safetensors`` (optimizer tensors) and ``NAME.json`` (the manifest: model config,
loss config, training config, step, the optimizer's non-tensor state, data summary, code
version, validation loss, and each tensor file's size, sha256 and tensor list). No pickle
anywhere. The manifest is written last and the reader checks all it says, so a crash mid-write
never passes for a good checkpoint. Checkpoints of schema 1 (before the shared format: sha256
but no tensor lists) still load.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torch import Tensor, nn

from radarflow.model import ModelConfig, RadarFlowNet, build_model
from radarflow.model.errors import ModelConfigError
from shared.checkpoints import (
    CheckpointErrors,
    flatten_optimizer,
    read_checkpoint,
    unflatten_optimizer,
    write_checkpoint,
)
from trainer.training.errors import CheckpointError, CheckpointNotFoundError

KIND = "visc-radar-flow-checkpoint"
_ERRORS = CheckpointErrors(invalid=CheckpointError, missing=CheckpointNotFoundError)


def save_checkpoint(
    folder: Path,
    name: str,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    manifest: dict[str, Any],
) -> Path:
    """Write checkpoint ``name`` into ``folder``; returns the manifest's path."""
    opt_tensors, opt_rest = flatten_optimizer(optimizer.state_dict())
    files = {
        "weights": (f"{name}.safetensors", model.state_dict()),
        "optimizer": (f"{name}.optim.safetensors", opt_tensors),
    }
    fields = {**manifest, "optimizer": opt_rest}
    return write_checkpoint(folder / f"{name}.json", KIND, files, fields)


@dataclass(frozen=True)
class Checkpoint:
    """A loaded checkpoint: its manifest and tensors (CPU)."""

    path: Path
    manifest: dict[str, Any]
    weights: dict[str, Tensor]
    optimizer: dict[str, Any]

    @property
    def step(self) -> int:
        return int(self.manifest["step"])

    @property
    def model_config(self) -> ModelConfig:
        try:
            return ModelConfig.from_dict(self.manifest["model_config"])
        except (KeyError, ModelConfigError) as err:
            raise CheckpointError(f"{self.path}: bad model_config: {err}") from err


def manifest_path(where: Path | str, name: str = "best") -> Path:
    """``where`` itself if it is a manifest, else ``where/NAME.json`` (a run folder)."""
    p = Path(where)
    return p if p.suffix == ".json" else p / f"{name}.json"


def load_checkpoint(where: Path | str, name: str = "best") -> Checkpoint:
    """Read and check a checkpoint (a run folder and a name, or a manifest path)."""
    stored = read_checkpoint(manifest_path(where, name), KIND, errors=_ERRORS)
    missing = {"weights", "optimizer"} - stored.tensors.keys()
    if missing:
        raise CheckpointError(f"{stored.path}: the manifest names no {sorted(missing)} file")
    try:
        optimizer = unflatten_optimizer(
            stored.tensors["optimizer"], stored.manifest.get("optimizer", {})
        )
    except (KeyError, ValueError, TypeError, AttributeError) as err:
        raise CheckpointError(f"{stored.path}: bad optimizer state: {err}") from err
    return Checkpoint(stored.path, stored.manifest, stored.tensors["weights"], optimizer)


def load_model(where: Path | str, name: str = "best") -> tuple[RadarFlowNet, Checkpoint]:
    """A model rebuilt from a checkpoint's config and weights (CPU, eval mode)."""
    ckpt = load_checkpoint(where, name)
    model = build_model(ckpt.model_config)
    try:
        model.load_state_dict(ckpt.weights)
    except RuntimeError as err:
        raise CheckpointError(f"{ckpt.path}: weights do not fit the model: {err}") from err
    return model.eval(), ckpt
