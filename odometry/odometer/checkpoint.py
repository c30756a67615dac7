"""Odometer checkpoints, in the one checkpoint format (:mod:`shared.checkpoints`): a directory
with ``model.safetensors``, ``optimizer.safetensors`` (when training state was kept) and
``checkpoint.json``, the manifest (model config, training config, step, losses, data summary,
code version, calibration, and each tensor file's size, sha256 and tensor list).

The manifest is written last and the reader checks all it says, so a crash mid-write never
passes for a good checkpoint. No pickle anywhere: the optimizer state is flattened into
tensors. Checkpoints of schema 1 (before the shared format: no ``files`` in the JSON, Adam's
step kept as a JSON number) still load.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch

from odometry.odometer.errors import OdometerCheckpointError, OdometerCheckpointInvalidError
from odometry.odometer.model import InertialOdometer, OdometerConfig
from shared.checkpoints import (
    CheckpointErrors,
    StoredCheckpoint,
    flatten_optimizer,
    read_checkpoint,
    unflatten_optimizer,
    write_checkpoint,
)
from shared.files import write_text_atomic

KIND = "odometry.odometer"
MODEL_FILE, OPTIMIZER_FILE, META_FILE = (
    "model.safetensors",
    "optimizer.safetensors",
    "checkpoint.json",
)
_LEGACY_FILES = {"weights": MODEL_FILE, "optimizer": OPTIMIZER_FILE}
_ERRORS = CheckpointErrors(invalid=OdometerCheckpointInvalidError, missing=OdometerCheckpointError)


def save_checkpoint(
    out_dir: Path,
    model: InertialOdometer,
    optimizer: torch.optim.Optimizer | None,
    meta: dict[str, Any],
) -> None:
    """Write the checkpoint into ``out_dir`` (created if needed)."""
    files: dict[str, tuple[str, dict[str, torch.Tensor]]] = {
        "weights": (MODEL_FILE, model.state_dict())
    }
    opt_meta: dict[str, Any] = {}
    if optimizer is not None:
        tensors, opt_meta = flatten_optimizer(optimizer.state_dict())
        files["optimizer"] = (OPTIMIZER_FILE, tensors)
    doc = {"model_config": model.config.to_dict(), "optimizer": opt_meta, **meta}
    write_checkpoint(out_dir / META_FILE, KIND, files, doc)


def _read(path: Path) -> StoredCheckpoint:
    if not (path / META_FILE).is_file():
        raise OdometerCheckpointError(f"{path}: not an odometer checkpoint (need {META_FILE})")
    stored = read_checkpoint(path / META_FILE, KIND, legacy_files=_LEGACY_FILES, errors=_ERRORS)
    if "weights" not in stored.tensors:
        raise OdometerCheckpointError(
            f"{path}: not an odometer checkpoint (need {META_FILE}, {MODEL_FILE})"
        )
    return stored


def load_checkpoint(path: Path) -> tuple[InertialOdometer, dict[str, Any]]:
    """The model (eval mode) and the checkpoint's metadata.

    Raises:
        OdometerCheckpointError: missing files (or OdometerCheckpointInvalidError: unknown
            kind or schema, torn or altered files, weights that do not fit the config).
    """
    stored = _read(path)
    meta = stored.manifest
    names = {f.name for f in fields(OdometerConfig)}
    try:
        config = OdometerConfig(**{k: v for k, v in meta["model_config"].items() if k in names})
        model = InertialOdometer(config)
        model.load_state_dict(stored.tensors["weights"])
    except (KeyError, TypeError, AttributeError, ValueError, RuntimeError) as err:
        raise OdometerCheckpointInvalidError(
            f"{path / MODEL_FILE}: weights do not fit the config: {err}"
        ) from err
    model.eval()
    return model, meta


def load_optimizer_state(
    path: Path, optimizer: torch.optim.Optimizer, meta: dict[str, Any]
) -> None:
    """Restore ``optimizer`` from a checkpoint (to resume training)."""
    stored = _read(path)
    if "optimizer" not in stored.tensors:
        raise OdometerCheckpointError(f"{path / OPTIMIZER_FILE}: no optimizer state to resume from")
    rest = dict(meta["optimizer"])
    rest.setdefault("param_groups", optimizer.state_dict()["param_groups"])
    state = unflatten_optimizer(
        stored.tensors["optimizer"], rest, scalars_as_tensors=stored.schema_version == 1
    )
    optimizer.load_state_dict(state)


def save_calibration(path: Path, calibration: dict[str, Any]) -> None:
    """Store ``calibration`` in the checkpoint at ``path`` (its JSON rewritten atomically).

    Raises:
        OdometerCheckpointError: ``path`` is not an odometer checkpoint.
    """
    _model, meta = load_checkpoint(path)
    meta["calibration"] = calibration
    write_text_atomic(path / META_FILE, json.dumps(meta, indent=2, sort_keys=True))
