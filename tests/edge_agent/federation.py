"""Helpers for the federated-round tests: a short simulated drive, a small running model, and a
fleet (the real ingest service) with an open round whose signed spec is served."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
import zenoh

from edge_agent.federated import FederatedClient
from edge_agent.model_runtime import LoadedModel
from edge_agent.spool import Spool
from radarflow.model import RadarFlowNet, build_model
from shared.federated import RoundSpec, dump_update
from shared.ids import sha256_bytes
from shared.releases import ModelManifest, TrustedKeys, WeightsInfo, utc_stamp
from shared.retry import RetryPolicy
from shared.transport.keys import fed_round_key
from shared.transport.rpc import Service, serve, wait_until_served
from sim import RenderUnavailableError, make_config, simulate_drive
from tests.ingest.conftest import Fleet
from tests.ingest.fed import TRAINER_KEY, install_base, open_round, wait_for_fed_queryable
from tests.system_parts import part_missing
from tests.trainer.publishing.checkpoints import SMALL

MODEL = "radar-flow"


def simulated_log(folder: Path, seconds: float = 3.0, seed: int = 5) -> Path:
    """A simulated urban drive (10 Hz radar: about ``10 * seconds`` frames); skip without GL."""
    try:
        result = simulate_drive(
            make_config(scenario="urban-car", seconds=seconds, seed=seed), folder
        )
    except RenderUnavailableError as err:  # no OpenGL (EGL) on this machine
        part_missing(str(err))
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


FAST_RETRY = RetryPolicy(initial_s=0.05, max_delay_s=0.2, max_time_s=10.0)
RULES: dict[str, Any] = {"local_steps": 4, "learning_rate": 3e-3, "batch_pairs": 4,
                         "min_pairs": 8, "max_delta_norm": 50.0}  # fmt: skip


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_log(tmp_path_factory.mktemp("sim"))


@dataclass
class Round:
    """A fleet with a base model, an open round whose spec is served, and one vehicle."""

    fleet: Fleet
    spec: RoundSpec
    live: LoadedModel
    spool: Spool
    served: Service

    def client(self, **kwargs: Any) -> FederatedClient:
        options: dict[str, Any] = {
            "retry": FAST_RETRY, "round_timeout_s": 1.0, "max_pairs": 12, **kwargs
        }  # fmt: skip
        trusted = options.pop("trusted", TrustedKeys([TRAINER_KEY[1]]))
        live = options.pop("live", self.live)
        signer = self.fleet.signer("car-a")  # it trusts the ingest's replies only
        return FederatedClient(self.fleet.session, signer, MODEL, trusted, self.spool,
                               lambda: live, **options)  # fmt: skip


def serve_spec(session: zenoh.Session, spec: RoundSpec) -> Service:
    service = serve(session, fed_round_key(spec.model_name), lambda *_: spec.to_json())
    assert wait_until_served(session, fed_round_key(spec.model_name))
    return service


@pytest.fixture
def fed_round(
    make_fleet: Callable[..., Fleet], drive: Path, tmp_path: Path
) -> Iterator[Callable[..., Round]]:
    services: list[Service] = []

    def make(**rules: Any) -> Round:
        fleet = make_fleet()
        wait_for_fed_queryable(fleet.session)
        live = running_model("v1")
        digest = install_base(fleet.store, fleet.catalog, weights_of(live.network), "v1")
        assert digest == live.manifest.weights.sha256
        spec = open_round(fleet.catalog, digest, "r1", **{**RULES, **rules})
        services.append(serve_spec(fleet.session, spec))
        spool = Spool(tmp_path / "spool", "car-a", 1 << 20)
        spool.add_file(drive)
        return Round(fleet, spec, live, spool, services[-1])

    yield make
    for service in services:
        service.close()
