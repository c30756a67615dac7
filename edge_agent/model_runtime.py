"""The model the vehicle runs: loading verified weights, a smoke test, and an atomic swap.

Weights are read with safetensors only (never pickle), into a network rebuilt from the
manifest's architecture config (:mod:`radarflow.model`, the network the trainer trains).
A new model must also pass a smoke inference (a fixed synthetic cloud pair, every output finite)
before it replaces the running one. :class:`ModelSlot` holds the running model as one immutable
:class:`LoadedModel`, replaced by a single reference assignment under a lock, so an inference
that read the slot keeps a whole model (weights and manifest together) however many swaps
happen meanwhile; the previous model is kept for :meth:`ModelSlot.rollback`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import torch
from safetensors import SafetensorError
from safetensors.torch import load as load_tensors

from edge_agent.errors import ModelLoadError
from radarflow.model import (
    ModelConfig,
    ModelConfigError,
    ModelInputError,
    RadarFlowNet,
    build_model,
)
from shared.releases import ModelManifest

SMOKE_POINTS = 64


@dataclass(frozen=True)
class LoadedModel:
    """A network ready for inference and the manifest it was verified against."""

    manifest: ModelManifest
    network: RadarFlowNet
    loaded_ns: int

    @property
    def version(self) -> str:
        return self.manifest.version


def smoke_clouds(n: int = SMOKE_POINTS) -> tuple[torch.Tensor, torch.Tensor]:
    """A fixed pair of synthetic radar clouds (1, n, 5): frame 2 is frame 1 moved 0.5 m back."""
    gen = torch.Generator().manual_seed(0)
    xyz = torch.rand(1, n, 3, generator=gen) * torch.tensor([40.0, 20.0, 3.0]) - torch.tensor(
        [0.0, 10.0, 1.0]
    )
    extra = torch.rand(1, n, 2, generator=gen) * torch.tensor([2.0, 20.0])  # v_r, rcs
    pc1 = torch.cat([xyz, extra], dim=-1)  # (1, n, 5)
    pc2 = pc1.clone()
    pc2[..., 0] -= 0.5
    return pc1, pc2


def smoke_test(network: RadarFlowNet, what: str) -> None:
    """Run the fixed synthetic pair through ``network``; every output must be finite."""
    pc1, pc2 = smoke_clouds()
    try:
        with torch.no_grad():
            out = network(pc1, pc2)
    except (ModelInputError, RuntimeError, ValueError) as err:
        raise ModelLoadError(f"{what}: smoke inference failed: {err}") from err
    for field, value in (("flow", out.flow), ("R", out.R), ("t", out.t)):
        if not torch.isfinite(value).all():
            raise ModelLoadError(f"{what}: smoke inference gave a non-finite {field}")


def load_network(manifest: ModelManifest, weights: bytes) -> LoadedModel:
    """Build the manifest's network from safetensors ``weights`` and smoke-test it.

    The caller has verified the manifest's signature and the weights' sha256.
    """
    what = f"model {manifest.name} {manifest.version}"
    try:
        config = ModelConfig.from_dict(manifest.model_config)
        tensors = load_tensors(weights)
        network = build_model(config)
        network.load_state_dict(tensors, strict=True)
    except (ModelConfigError, SafetensorError, RuntimeError, ValueError, KeyError) as err:
        raise ModelLoadError(f"{what}: cannot load: {err}") from err
    network.eval()
    smoke_test(network, what)
    return LoadedModel(manifest, network, time.time_ns())


class ModelSlot:
    """The running model and the one before it; safe to share between threads."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._current: LoadedModel | None = None
        self._previous: LoadedModel | None = None
        self.swaps = 0
        self.rollbacks = 0

    @property
    def current(self) -> LoadedModel | None:
        """The running model (one reference: a reader never sees half a swap)."""
        return self._current

    @property
    def previous(self) -> LoadedModel | None:
        return self._previous

    def swap(self, new: LoadedModel, *, keep_previous: bool = True) -> LoadedModel | None:
        """Run ``new`` from now on; returns the model it replaced, kept as ``previous`` unless
        ``keep_previous`` is false (a release withdrew it: it must not come back by rollback)."""
        with self._lock:
            old = self._current
            self._previous, self._current = (old if keep_previous else None), new
            self.swaps += 1
            return old

    def rollback(self, failed_version: str) -> LoadedModel | None:
        """Go back to the previous model if ``failed_version`` is the one running.

        Returns the model running afterwards (None when there was nothing to go back to: the
        failed model is then dropped, so nothing runs rather than a broken model).
        """
        with self._lock:
            if self._current is None or self._current.version != failed_version:
                return self._current
            self._current, self._previous = self._previous, None
            self.rollbacks += 1
            return self._current
