"""Scoring on the fleet's held-out logs, and the promoted model's weights from the store.

Fleet logs carry no simulator truth, so a model is scored by the training objective (VISC
supervision: the label shards of the held-out logs) as the mean loss per frame pair; candidate
and promoted model are scored by the same function on the same logs, so their figures compare.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch

from radarflow.losses import LossConfig, VISCObjective
from radarflow.model import ModelConfig, RadarFlowNet, build_model
from shared.catalog import ModelRecord
from shared.federated import load_update
from shared.ids import sha256_bytes
from shared.releases import ModelManifest
from shared.store import ObjectStore, model_key, model_manifest_key
from trainer.data import LogFiles, PairDataset
from trainer.fleet.errors import CacheIntegrityError
from trainer.training import TrainConfig, save_checkpoint, validate


def holdout_loss(
    model: torch.nn.Module,
    logs: Sequence[LogFiles],
    *,
    batch_size: int,
    max_points: int,
    device: torch.device | str = "cpu",
    loss_config: LossConfig | None = None,
) -> tuple[float, int]:
    """The mean VISC loss per pair of ``model`` on ``logs``, and the number of pairs."""
    dataset = PairDataset.from_logs(logs, "visc", max_points)
    target = torch.device(device)
    objective = VISCObjective(loss_config or LossConfig()).to(target)
    loss = validate(model.to(target), objective, dataset, batch_size, target)
    return loss, len(dataset)


def promoted_model(store: ObjectStore, record: ModelRecord) -> RadarFlowNet:
    """The published model ``record`` rebuilt from its stored manifest and weights (eval mode).

    Raises:
        CacheIntegrityError: the stored weights are not the sha256 the catalog holds.
    """
    what = f"model {record.name} {record.version}"
    key = model_manifest_key(record.name, record.version)
    manifest = ModelManifest.from_json(store.get_bytes(key), f"stored manifest {key}")
    data = store.get_bytes(model_key(record.name, record.version))
    if sha256_bytes(data) != record.sha256:
        raise CacheIntegrityError(f"{what}: stored weights are not sha256 {record.sha256}")
    model = build_model(ModelConfig.from_dict(manifest.model_config))
    weights = load_update(data, what)
    model.load_state_dict({k: torch.from_numpy(v.copy()) for k, v in weights.items()})
    return model.eval()


def warm_start(
    model: RadarFlowNet, model_config: ModelConfig, config: TrainConfig, loss_config: LossConfig
) -> None:
    """Write ``model`` as the step-0 ``last`` checkpoint of run ``config.out``, so that training
    with ``config.resume`` starts from its weights (a fresh optimizer, no history)."""
    optimizer = torch.optim.Adam(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    fields = {
        "model_config": model_config.to_dict(), "loss_config": loss_config.to_dict(),
        "train_config": config.model_dump(mode="json"), "step": 0, "epoch": 0,
        "val_loss": None, "best_val": float("inf"), "history": [], "data": {},
    }  # fmt: skip
    save_checkpoint(Path(config.out), "last", model, optimizer, fields)
