"""Helpers for the federated-round tests: a short simulated drive and a small running model."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from edge_agent.model_runtime import LoadedModel
from shared.federated import dump_update
from shared.ids import sha256_bytes
from shared.models import ModelManifest, WeightsInfo, utc_stamp
from shared.sim import RenderUnavailableError, make_config, simulate_drive
from tests.trainer.publishing.checkpoints import SMALL
from trainer.model import RadarFlowNet, build_model

MODEL = "radar-flow"


def simulated_log(folder: Path, seconds: float = 3.0, seed: int = 5) -> Path:
    """A simulated urban drive (10 Hz radar: about ``10 * seconds`` frames); skip without GL."""
    try:
        result = simulate_drive(
            make_config(scenario="urban-car", seconds=seconds, seed=seed), folder
        )
    except RenderUnavailableError as err:  # no OpenGL (EGL) on this machine
        pytest.skip(str(err))
    return result.mcap


def weights_of(network: RadarFlowNet) -> dict[str, np.ndarray]:
    """The network's state dict as numpy arrays (copies)."""
    return {k: v.detach().numpy().copy() for k, v in network.state_dict().items()}


def running_model(version: str = "v1", seed: int = 0) -> LoadedModel:
    """A small freshly initialised network, as the model slot would hold it after a verify."""
    torch.manual_seed(seed)
    network = build_model(SMALL)
    network.eval()
    data = dump_update(weights_of(network))
    manifest = ModelManifest(MODEL, version, WeightsInfo(sha256_bytes(data), len(data)),
                             SMALL.to_dict(), created_at=utc_stamp(0))  # fmt: skip
    return LoadedModel(manifest, network, 0)
