"""Model delivery through the production router config (TLS, passwords, ACL): the real model
server on the trainer's session, the real model client and inference on a vehicle's session."""

from __future__ import annotations

import json
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import zenoh

from edge_agent.inference import Inference, RadarTap
from edge_agent.model_client import ModelClient
from edge_agent.model_runtime import ModelSlot
from shared.catalog import open_catalog
from shared.config import CatalogSettings
from shared.protocol import generate_keypair
from shared.releases import TrustedKeys
from shared.store import FileStore
from shared.transport.keys import fleet_selector
from shared.transport.keys import model_manifest_key as manifest_topic
from shared.transport.rpc import wait_until_served
from tests.shared.transport.test_acl import WAIT_S, Fleet
from tests.trainer.publishing.checkpoints import make_run
from trainer.publishing import ModelServer, publish

NAME = "radar-flow"


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Fleet]:
    fleet = Fleet(tmp_path_factory.mktemp("model-acl"))
    try:
        yield fleet
    finally:
        fleet.close()


def test_a_vehicle_gets_the_trainers_model_and_reports_inference_under_its_own_key(
    fleet: Fleet, tmp_path: Path
) -> None:
    private, public = generate_keypair()
    store = FileStore(tmp_path / "store")
    catalog = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'catalog.sqlite'}"))
    vehicle, watcher = fleet.sessions["veh-0001"], fleet.sessions["ingest"]
    summaries: list[dict[str, object]] = []
    heard = threading.Event()

    def on_summary(sample: zenoh.Sample) -> None:
        summaries.append(json.loads(sample.payload.to_bytes()))
        heard.set()

    try:
        publish(make_run(tmp_path / "run"), name=NAME, private_key=private, store=store,
                catalog=catalog, metrics={"epe_m": 0.3}, version="v1")  # fmt: skip
        server = ModelServer(fleet.sessions["trainer"], store, catalog, blob_size=2048).start()
        subscriber = watcher.declare_subscriber(fleet_selector("inference"), on_summary)
        try:
            assert wait_until_served(vehicle, manifest_topic(NAME))
            slot = ModelSlot()
            own = ModelClient(vehicle, NAME, TrustedKeys([public]), tmp_path / "models", slot)
            assert own.step().outcome == "updated"
            tap = RadarTap(())
            cloud = np.random.default_rng(0).uniform(-10, 10, (50, 5)).astype(np.float32)
            tap.add(0, cloud)
            tap.add(100_000_000, cloud)

            def put(key: str, data: bytes) -> None:
                vehicle.put(key, data)

            inference = Inference(slot, tap, "veh-0001", put)
            for _ in range(100):  # until the watcher's subscription has reached the router
                inference._done = None
                assert inference.step().outcome == "ran"
                if heard.wait(0.1):
                    break
            assert heard.wait(WAIT_S)
        finally:
            subscriber.undeclare()
            server.close()
    finally:
        catalog.close()
    assert summaries[0]["vehicle"] == "veh-0001"
    assert summaries[0]["version"] == "v1"
