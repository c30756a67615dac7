"""Odometer checkpoints: a directory with ``model.safetensors``, ``optimizer.safetensors`` and
``checkpoint.json`` (model config, training config, step, losses, data summary, code version).

Every file is written atomically and durably (:mod:`shared.files`), the JSON last, so a
directory whose ``checkpoint.json`` parses is complete. No pickle anywhere: the optimizer state
is flattened into tensors.
"""

from __future__ import annotations

import json
from dataclasses import fields
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

from labeler.odometer.errors import OdometerCheckpointError
from labeler.odometer.model import InertialOdometer, OdometerConfig
from shared import __version__
from shared.files import atomic_path, write_text_atomic

CHECKPOINT_SCHEMA = 1
MODEL_FILE, OPTIMIZER_FILE, META_FILE = (
    "model.safetensors",
    "optimizer.safetensors",
    "checkpoint.json",
)


def save_checkpoint(
    out_dir: Path,
    model: InertialOdometer,
    optimizer: torch.optim.Optimizer | None,
    meta: dict[str, Any],
) -> None:
    """Write the checkpoint into ``out_dir`` (created if needed)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    weights = {k: v.detach().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(out_dir / MODEL_FILE) as tmp:
        save_file(weights, str(tmp))
    opt_meta: dict[str, Any] = {}
    if optimizer is not None:
        tensors, opt_meta = _flatten_optimizer(optimizer)
        with atomic_path(out_dir / OPTIMIZER_FILE) as tmp:
            save_file(tensors, str(tmp))
    doc = {
        "schema_version": CHECKPOINT_SCHEMA,
        "kind": "labeler.odometer",
        "code_version": __version__,
        "model_config": model.config.to_dict(),
        "optimizer": opt_meta,
        **meta,
    }
    write_text_atomic(out_dir / META_FILE, json.dumps(doc, indent=2, sort_keys=True))


def load_checkpoint(path: Path) -> tuple[InertialOdometer, dict[str, Any]]:
    """The model (eval mode) and the checkpoint's metadata.

    Raises:
        OdometerCheckpointError: missing files, unknown schema or weights that do not fit the
            config.
    """
    meta_path, model_path = path / META_FILE, path / MODEL_FILE
    if not meta_path.is_file() or not model_path.is_file():
        raise OdometerCheckpointError(
            f"{path}: not an odometer checkpoint (need {META_FILE}, {MODEL_FILE})"
        )
    try:
        meta = json.loads(meta_path.read_text())
    except (OSError, ValueError) as err:
        raise OdometerCheckpointError(f"{meta_path}: unreadable: {err}") from err
    if meta.get("schema_version") != CHECKPOINT_SCHEMA or meta.get("kind") != "labeler.odometer":
        raise OdometerCheckpointError(
            f"{meta_path}: not a schema-{CHECKPOINT_SCHEMA} odometer checkpoint"
        )
    names = {f.name for f in fields(OdometerConfig)}
    config = OdometerConfig(**{k: v for k, v in meta["model_config"].items() if k in names})
    model = InertialOdometer(config)
    try:
        model.load_state_dict(load_file(str(model_path)))
    except (RuntimeError, OSError) as err:
        raise OdometerCheckpointError(
            f"{model_path}: weights do not fit the config: {err}"
        ) from err
    model.eval()
    return model, meta


def load_optimizer_state(
    path: Path, optimizer: torch.optim.Optimizer, meta: dict[str, Any]
) -> None:
    """Restore ``optimizer`` from a checkpoint (to resume training)."""
    file = path / OPTIMIZER_FILE
    if not file.is_file():
        raise OdometerCheckpointError(f"{file}: no optimizer state to resume from")
    tensors = load_file(str(file))
    state: dict[int, dict[str, Any]] = {}
    for key, value in tensors.items():
        idx, name = key.split(".", 1)
        state.setdefault(int(idx), {})[name] = value
    for idx, scalars in meta["optimizer"].get("scalars", {}).items():
        restored = {k: torch.tensor(v, dtype=torch.float32) for k, v in scalars.items()}
        state.setdefault(int(idx), {}).update(restored)
    sd = optimizer.state_dict()
    sd["state"] = state
    sd["param_groups"] = meta["optimizer"].get("param_groups", sd["param_groups"])
    optimizer.load_state_dict(sd)


def _flatten_optimizer(
    optimizer: torch.optim.Optimizer,
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    sd = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, dict[str, float]] = {}
    for idx, st in sd["state"].items():
        for name, value in st.items():
            if isinstance(value, torch.Tensor) and value.ndim > 0:
                tensors[f"{idx}.{name}"] = value.detach().contiguous()
            else:
                scalars.setdefault(str(idx), {})[name] = float(value)
    return tensors, {"scalars": scalars, "param_groups": sd["param_groups"]}


def save_calibration(path: Path, calibration: dict[str, Any]) -> None:
    """Store ``calibration`` in the checkpoint at ``path`` (its JSON rewritten atomically).

    Raises:
        OdometerCheckpointError: ``path`` is not an odometer checkpoint.
    """
    _model, meta = load_checkpoint(path)
    meta["calibration"] = calibration
    write_text_atomic(path / META_FILE, json.dumps(meta, indent=2, sort_keys=True))
