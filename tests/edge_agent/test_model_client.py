"""The edge model client end to end over Zenoh on loopback: a real router, the real model
server on a file store and a SQLite catalog, real published (signed) models."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import pytest
import zenoh
from safetensors.torch import save as save_tensors

from edge_agent.agent import EdgeAgent
from edge_agent.inference import Inference, RadarTap
from edge_agent.model_client import ModelClient
from edge_agent.model_runtime import LoadedModel, ModelSlot, load_network
from edge_agent.sources import ReplaySource
from radarflow.model import FlowOutput, ModelConfig, RadarFlowNet, build_model
from shared.catalog import Catalog, open_catalog
from shared.config import CatalogSettings
from shared.errors import ConfigError, InvalidInputError
from shared.ids import sha256_bytes, sha256_file
from shared.protocol import Signer, generate_keypair
from shared.releases import ModelManifest, TrustedKeys, WeightsInfo, sign_manifest, utc_stamp
from shared.store import FileStore, model_key, model_manifest_key
from shared.transport.keys import fleet_key
from shared.transport.keys import model_manifest_key as manifest_topic
from shared.transport.rpc import wait_until_served
from tests.edge_agent.conftest import VEHICLE, client_session
from tests.edge_agent.logs import write_log
from tests.edge_agent.test_agent import FAST_RETRY, running
from tests.edge_agent.test_agent import settings as agent_settings
from tests.trainer.publishing.checkpoints import make_run
from tests.waiting import wait_until
from trainer.publishing import ModelServer, issue_release, publish
from visc.cli import main

NAME = "radar-flow"
BLOB = 1024  # small blobs: a model (~6 KiB) is several requests


class CorruptingServer(ModelServer):
    """A model server whose blob 1 arrives with one byte flipped (a broken link or disk)."""

    def blob(self, name: str, version: str, index: int) -> bytes:
        data = super().blob(name, version, index)
        if index == 1:
            flipped = bytearray(data)
            flipped[0] ^= 0xFF
            return bytes(flipped)
        return data


@dataclass
class Fleet:
    store: FileStore
    catalog: Catalog
    keys: tuple[bytes, bytes]
    runs: Path

    def publish(self, version: str, seed: int, epe: float, key: bytes | None = None) -> None:
        publish(make_run(self.runs / version, seed=seed), name=NAME,
                private_key=key or self.keys[0], store=self.store, catalog=self.catalog,
                metrics={"epe_m": epe}, version=version)  # fmt: skip

    def publish_raw(self, version: str, weights: bytes, config: ModelConfig) -> None:
        """A correctly signed manifest whose weights do not make a working network."""
        manifest = sign_manifest(
            ModelManifest(NAME, version, WeightsInfo(sha256_bytes(weights), len(weights)),
                          config.to_dict(), created_at=utc_stamp(0)),
            self.keys[0],
        )  # fmt: skip
        self.store.put_bytes(model_key(NAME, version), weights)
        self.store.put_bytes(model_manifest_key(NAME, version), manifest.to_json())
        self.catalog.add_model(NAME, version, sha256_bytes(weights), model_key(NAME, version),
                               {"epe_m": 0.0}, manifest.to_dict())  # fmt: skip
        self.catalog.promote_model(NAME, version)
        issue_release(self.catalog, self.store, NAME, self.keys[0], version=version)


def open_fleet(tmp_path: Path) -> Iterator[Fleet]:
    """A fleet on a SQLite catalog and a file store in ``tmp_path``, closed afterwards."""
    catalog = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'catalog.sqlite'}"))
    try:
        yield Fleet(FileStore(tmp_path / "store"), catalog, generate_keypair(), tmp_path / "runs")
    finally:
        catalog.close()


def served_vehicle(endpoint: str) -> Iterator[zenoh.Session]:
    """A vehicle's session that sees the model server answering, closed afterwards."""
    with client_session(endpoint) as session:
        assert wait_until_served(session, manifest_topic(NAME))
        yield session


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[Fleet]:
    yield from open_fleet(tmp_path)


ServerT = TypeVar("ServerT", bound=ModelServer)


def serve_models(endpoint: str, fleet: Fleet, cls: type[ServerT]) -> Iterator[ServerT]:
    """A started ``cls`` model server on its own session, closed afterwards."""
    with client_session(endpoint) as session:
        server = cls(session, fleet.store, fleet.catalog, blob_size=BLOB).start()
        try:
            yield server
        finally:
            server.close()


@pytest.fixture
def server(endpoint: str, fleet: Fleet) -> Iterator[ModelServer]:
    yield from serve_models(endpoint, fleet, ModelServer)


@pytest.fixture
def vehicle(endpoint: str, server: ModelServer) -> Iterator[zenoh.Session]:
    yield from served_vehicle(endpoint)


def client(
    session: zenoh.Session | None, fleet: Fleet, folder: Path, slot: ModelSlot
) -> ModelClient:
    return ModelClient(session, NAME, TrustedKeys([fleet.keys[1]]), folder, slot, timeout_s=5.0)


def test_vehicle_fetches_verifies_installs_and_swaps_in_the_latest_model(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    assert client(vehicle, fleet, tmp_path / "m", ModelSlot()).step().outcome == "none"
    fleet.publish("v1", seed=1, epe=0.3)
    slot = ModelSlot()
    own = client(vehicle, fleet, tmp_path / "models", slot)
    update = own.step()
    assert (update.outcome, update.version) == ("updated", "v1")
    assert slot.current is not None
    assert slot.current.version == "v1"
    installed = tmp_path / "models" / NAME / "v1" / "model.safetensors"
    assert sha256_file(installed) == fleet.store.head(model_key(NAME, "v1")).sha256  # type: ignore[union-attr]
    assert (tmp_path / "models" / NAME / "current").read_text().strip() == "v1"
    assert fleet.store.head(model_key(NAME, "v1")).size > 3 * BLOB  # type: ignore[union-attr]
    assert own.step().outcome == "current"
    fleet.publish("v2", seed=2, epe=0.2)
    assert own.step().version == "v2"
    assert slot.current.version == "v2"
    assert slot.previous is not None
    assert slot.previous.version == "v1"
    # After a reboot, offline, the installed model is verified and loaded from disk.
    rebooted = ModelSlot()
    assert client(None, fleet, tmp_path / "models", rebooted).step().outcome == "failed"
    assert rebooted.current is not None
    assert rebooted.current.version == "v2"


def test_a_manifest_signed_by_an_untrusted_key_is_refused_and_v1_keeps_running(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    slot = ModelSlot()
    own = client(vehicle, fleet, tmp_path / "models", slot)
    assert own.step().outcome == "updated"
    fleet.publish("v2", seed=2, epe=0.2, key=generate_keypair()[0])
    update = own.step()
    assert update.outcome == "refused"
    assert "not trusted" in update.error
    assert slot.current is not None
    assert slot.current.version == "v1"
    assert not (tmp_path / "models" / NAME / "v2").exists()


def test_a_model_that_does_not_load_is_refused_and_the_previous_keeps_running(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    slot = ModelSlot()
    own = client(vehicle, fleet, tmp_path / "models", slot)
    assert own.step().outcome == "updated"
    # Signed and intact, but the weights are of another architecture.
    other = ModelConfig(hidden=4, feat_dim=4, encoder_k=(4,), encoder_radius=(2.0,),
                        cost_k=4, local_k=4)  # fmt: skip
    wrong = save_tensors(build_model(other).state_dict())
    fleet.publish_raw("v2", wrong, ModelConfig())
    update = own.step()
    assert (update.outcome, update.version) == ("refused", "v2")
    assert "cannot load" in update.error
    # NaN weights load but fail the smoke inference.
    nan = build_model(other)
    for p in nan.parameters():
        p.data.fill_(float("nan"))
    fleet.publish_raw("v3", save_tensors(nan.state_dict()), other)
    update = own.step()
    assert (update.outcome, update.version) == ("refused", "v3")
    assert "smoke" in update.error
    assert slot.current is not None
    assert slot.current.version == "v1"
    assert set(own.status.refused) == {"v2", "v3"}
    assert own.step().outcome == "refused"  # not fetched again
    assert (tmp_path / "models" / NAME / "current").read_text().strip() == "v1"


def test_a_corrupted_blob_is_refused_and_the_previous_model_keeps_running(
    endpoint: str, fleet: Fleet, tmp_path: Path
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    slot = ModelSlot()
    folder = tmp_path / "models"
    with client_session(endpoint) as session:
        server = ModelServer(session, fleet.store, fleet.catalog, blob_size=BLOB).start()
        with client_session(endpoint) as own_session:
            assert wait_until_served(own_session, manifest_topic(NAME))
            assert client(own_session, fleet, folder, slot).step().outcome == "updated"
        server.close()
    fleet.publish("v2", seed=2, epe=0.2)
    for _corrupting in serve_models(endpoint, fleet, CorruptingServer):
        with client_session(endpoint) as own_session:
            assert wait_until_served(own_session, manifest_topic(NAME))
            update = client(own_session, fleet, folder, slot).step()
    assert (update.outcome, update.version) == ("refused", "v2")
    assert "sha256" in update.error
    assert slot.current is not None
    assert slot.current.version == "v1"
    assert not (folder / NAME / "v2").exists()
    # A transfer fault is not held against the version: from a sound server it installs.
    for _sound in serve_models(endpoint, fleet, ModelServer):
        with client_session(endpoint) as own_session:
            assert wait_until_served(own_session, manifest_topic(NAME))
            assert client(own_session, fleet, folder, slot).step().outcome == "updated"
    assert slot.current.version == "v2"


def test_hot_swap_while_inference_runs_never_mixes_models(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    slot_a, slot_b = ModelSlot(), ModelSlot()
    client(vehicle, fleet, tmp_path / "a", slot_a).step()
    fleet.publish("v2", seed=2, epe=0.2)
    client(vehicle, fleet, tmp_path / "b", slot_b).step()
    v1, v2 = slot_a.current, slot_b.current
    assert v1 is not None
    assert v2 is not None
    rng = np.random.default_rng(0)
    tap = RadarTap(())
    cloud = rng.uniform(-10, 10, (80, 5)).astype(np.float32)
    tap.add(1_000_000_000, cloud)
    tap.add(1_100_000_000, cloud + np.float32(0.1))
    # What each version answers on this pair, alone.
    reference = {}
    for loaded in (v1, v2):
        solo = ModelSlot()
        solo.swap(loaded)
        reference[loaded.version] = Inference(solo, tap, "car-1").step().summary["mean_flow_m"]
    assert reference["v1"] != reference["v2"]
    slot = ModelSlot()
    slot.swap(v1)
    results: list[dict[str, object]] = []
    failures: list[str] = []
    done = threading.Event()

    def infer() -> None:
        inference = Inference(slot, tap, "car-1")
        while not done.is_set():
            inference._done = None  # infer on the same pair again and again
            result = inference.step()
            if result.outcome == "failed":
                failures.append(result.error)
            elif result.outcome == "ran":
                results.append(result.summary)

    worker = threading.Thread(target=infer)
    worker.start()
    try:
        for i in range(60):
            slot.swap(v2 if i % 2 == 0 else v1)
            threading.Event().wait(0.002)
    finally:
        done.set()
        worker.join()
    assert not failures
    assert len(results) > 1
    for summary in results:  # each answer is exactly one version's answer, never a mixture
        assert summary["mean_flow_m"] == reference[str(summary["version"])]


def test_the_agent_runs_the_model_on_live_radar_and_hot_swaps_an_announced_one(
    tmp_path: Path,
    fleet: Fleet,
    server: ModelServer,
    edge_session: zenoh.Session,
    signer: Signer,
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    drive = write_log(tmp_path / "drive.mcap", seconds=3)
    agent = EdgeAgent(
        agent_settings(tmp_path, model_name=NAME, model_keys=[fleet.keys[1].hex()],
                       model_poll_s=600.0, inference_s=0.05),
        tmp_path / "spool",
        edge_session,
        signer,
        ReplaySource([drive], realtime=True),
        retry=FAST_RETRY,
    )  # fmt: skip
    summaries: list[dict[str, object]] = []
    subscriber = edge_session.declare_subscriber(
        fleet_key(VEHICLE, "inference"),
        lambda s: summaries.append(json.loads(s.payload.to_bytes())),
    )
    try:
        with running(agent):
            wait_until(
                lambda: any(s["version"] == "v1" for s in summaries), message="an inference with v1"
            )
            fleet.publish("v2", seed=2, epe=0.2)
            # Polling is 10 minutes away: the server's announcement is what brings v2.
            assert server.step().announced == (NAME,)
            wait_until(
                lambda: any(s["version"] == "v2" for s in summaries), message="an inference with v2"
            )
            report = agent.report()["model"]
    finally:
        subscriber.undeclare()
    assert report["version"] == "v2"
    assert report["previous"] == "v1"
    assert report["release"] == 2  # the sequence of the release record accepted
    assert report["last_error"] == ""
    last = summaries[-1]
    assert last["vehicle"] == VEHICLE
    assert last["model"] == NAME
    assert {"ego_speed_m_s", "mean_flow_m", "latency_ms", "points"} <= set(last)


def test_model_name_without_usable_trusted_keys_fails_at_start(
    tmp_path: Path, edge_session: zenoh.Session, signer: Signer
) -> None:
    with pytest.raises(ConfigError, match="model_keys"):
        EdgeAgent(agent_settings(tmp_path, model_name=NAME), tmp_path / "spool", edge_session,
                  signer)  # fmt: skip
    with pytest.raises(InvalidInputError, match="trusted model key"):  # at start, not online
        EdgeAgent(agent_settings(tmp_path, model_name=NAME, model_keys=["nope"]),
                  tmp_path / "spool", None, signer, connect=lambda: edge_session)  # fmt: skip


def test_slot_rollback_returns_to_the_previous_model_only_for_the_running_version() -> None:
    slot = ModelSlot()
    config = ModelConfig(hidden=4, feat_dim=4, encoder_k=(4,), encoder_radius=(2.0,),
                         cost_k=4, local_k=4)  # fmt: skip
    weights = save_tensors(build_model(config).state_dict())
    info = WeightsInfo(sha256_bytes(weights), len(weights))
    a, b = (load_network(ModelManifest(NAME, v, info, config.to_dict()), weights)
            for v in ("a", "b"))  # fmt: skip
    slot.swap(a)
    slot.swap(b)
    assert slot.rollback("a") is b  # not the running one: nothing changes
    assert slot.rollback("b") is a
    assert slot.rollback("a") is None  # nothing left to fall back to: nothing runs
    assert slot.current is None


def test_edge_model_update_command_installs_the_latest_model(
    tmp_path: Path, endpoint: str, fleet: Fleet, server: ModelServer
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    pub = tmp_path / "signing.pub"
    pub.write_text(fleet.keys[1].hex() + "\n")
    spool = tmp_path / "spool"
    args = ["--data-dir", str(tmp_path / "data"), "edge", "model-update", "--vehicle", VEHICLE,
            "--spool", str(spool), "--connect", endpoint, "--model", NAME,
            "--model-key", str(pub)]  # fmt: skip
    assert main(args) == 0
    assert (spool / "models" / NAME / "current").read_text().strip() == "v1"
    other = tmp_path / "other.pub"
    other.write_text(generate_keypair()[1].hex())
    assert main([*args[:-1], str(other), "--spool", str(tmp_path / "spool2")]) == 6


class BreaksOnRealData(RadarFlowNet):
    """A network that passed its smoke test but fails on the vehicle's own radar."""

    def forward(self, *args: object, **kwargs: object) -> FlowOutput:
        raise RuntimeError("kernel failed on this input")


def test_a_model_failing_at_inference_is_rolled_back_to_the_previous_one() -> None:
    config = ModelConfig(hidden=4, feat_dim=4, encoder_k=(4,), encoder_radius=(2.0,),
                         cost_k=4, local_k=4)  # fmt: skip
    weights = save_tensors(build_model(config).state_dict())
    info = WeightsInfo(sha256_bytes(weights), len(weights))
    good = load_network(ModelManifest(NAME, "good", info, config.to_dict()), weights)
    bad = LoadedModel(ModelManifest(NAME, "bad", info, config.to_dict()),
                      BreaksOnRealData(config), 0)  # fmt: skip
    slot = ModelSlot()
    slot.swap(good)
    slot.swap(bad)
    tap = RadarTap(())
    cloud = np.random.default_rng(1).uniform(-10, 10, (40, 5)).astype(np.float32)
    tap.add(0, cloud)
    tap.add(100_000_000, cloud)
    inference = Inference(slot, tap, VEHICLE)
    failed = inference.step()
    assert failed.outcome == "failed"
    assert "bad failed at inference" in failed.error
    assert slot.current is good
    ran = inference.step()
    assert ran.outcome == "ran"
    assert ran.summary["version"] == "good"
