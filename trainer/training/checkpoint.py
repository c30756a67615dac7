"""Checkpoints: weights and optimizer state in safetensors, everything else in a JSON manifest.

A checkpoint ``NAME`` in a run folder is three files: ``NAME.safetensors`` (model weights),
``NAME.optim.safetensors`` (optimizer tensors) and ``NAME.json`` (the manifest: model config,
loss config, training config, step, the optimizer's non-tensor state, data summary, code
version, validation loss and the sha256 of both tensor files). No pickle anywhere. Each file is
written atomically and durably (:mod:`shared.files`); the manifest goes last, and a reader
checks the checksums, so a crash mid-write never passes for a good checkpoint.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import Tensor, nn

from shared import __version__
from shared.files import atomic_path, write_text_atomic
from shared.ids import sha256_file
from trainer.model import ModelConfig, RadarFlowNet, build_model
from trainer.model.errors import ModelConfigError
from trainer.training.errors import CheckpointError, CheckpointNotFoundError

SCHEMA_VERSION = 1
KIND = "visc-radar-flow-checkpoint"


def flatten_optimizer(state: dict[str, Any]) -> tuple[dict[str, Tensor], dict[str, Any]]:
    """An optimizer ``state_dict`` as tensors (``"{param}.{key}"``) plus a JSON-ready rest."""
    tensors: dict[str, Tensor] = {}
    scalars: dict[str, dict[str, Any]] = {}
    for pid, entries in state["state"].items():
        for key, value in entries.items():
            if isinstance(value, Tensor):
                tensors[f"{pid}.{key}"] = value.detach().cpu().contiguous()
            else:
                scalars.setdefault(str(pid), {})[key] = value
    return tensors, {"param_groups": state["param_groups"], "scalars": scalars}


def unflatten_optimizer(tensors: dict[str, Tensor], rest: dict[str, Any]) -> dict[str, Any]:
    """The inverse of :func:`flatten_optimizer`."""
    state: dict[int, dict[str, Any]] = {}
    for name, value in tensors.items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = value
    for pid, entries in rest.get("scalars", {}).items():
        state.setdefault(int(pid), {}).update(entries)
    return {"state": state, "param_groups": rest["param_groups"]}


def save_checkpoint(
    folder: Path,
    name: str,
    model: nn.Module,
    optimizer: torch.optim.Optimizer,
    manifest: dict[str, Any],
) -> Path:
    """Write checkpoint ``name`` into ``folder``; returns the manifest's path."""
    folder.mkdir(parents=True, exist_ok=True)
    weights = folder / f"{name}.safetensors"
    optim = folder / f"{name}.optim.safetensors"
    state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(weights) as tmp:
        save_file(state, str(tmp))
    opt_tensors, opt_rest = flatten_optimizer(optimizer.state_dict())
    with atomic_path(optim) as tmp:
        save_file(opt_tensors, str(tmp))
    full = {
        "schema_version": SCHEMA_VERSION,
        "kind": KIND,
        "code_version": __version__,
        **manifest,
        "optimizer": opt_rest,
        "files": {
            "weights": {"name": weights.name, "sha256": sha256_file(weights)},
            "optimizer": {"name": optim.name, "sha256": sha256_file(optim)},
        },
    }
    path = folder / f"{name}.json"
    text = json.dumps(full, indent=2, sort_keys=True)
    write_text_atomic(path, text + "\n")
    return path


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


def _tensors(folder: Path, entry: dict[str, str], source: Path) -> dict[str, Tensor]:
    path = folder / entry["name"]
    if not path.is_file():
        raise CheckpointError(f"{source}: {path} is missing")
    if sha256_file(path) != entry["sha256"]:
        raise CheckpointError(f"{source}: {path} does not match its sha256 (torn or altered)")
    try:
        return load_file(str(path))
    except (SafetensorError, OSError) as err:
        raise CheckpointError(f"{path}: not a readable safetensors file: {err}") from err


def load_checkpoint(where: Path | str, name: str = "best") -> Checkpoint:
    """Read and check a checkpoint (a run folder and a name, or a manifest path)."""
    path = manifest_path(where, name)
    if not path.is_file():
        raise CheckpointNotFoundError(f"{path}: no such checkpoint manifest")
    try:
        manifest = json.loads(path.read_text())
        files = manifest["files"]
        if manifest.get("kind") != KIND or manifest.get("schema_version") != SCHEMA_VERSION:
            raise CheckpointError(f"{path}: not a version-{SCHEMA_VERSION} {KIND} manifest")
    except (json.JSONDecodeError, KeyError, TypeError, AttributeError) as err:
        raise CheckpointError(f"{path}: unreadable checkpoint manifest: {err}") from err
    weights = _tensors(path.parent, files["weights"], path)
    opt_tensors = _tensors(path.parent, files["optimizer"], path)
    optimizer = unflatten_optimizer(opt_tensors, manifest.get("optimizer", {}))
    return Checkpoint(path, manifest, weights, optimizer)


def load_model(where: Path | str, name: str = "best") -> tuple[RadarFlowNet, Checkpoint]:
    """A model rebuilt from a checkpoint's config and weights (CPU, eval mode)."""
    ckpt = load_checkpoint(where, name)
    model = build_model(ckpt.model_config)
    try:
        model.load_state_dict(ckpt.weights)
    except RuntimeError as err:
        raise CheckpointError(f"{ckpt.path}: weights do not fit the model: {err}") from err
    return model.eval(), ckpt
