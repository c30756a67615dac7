"""The model server over Zenoh on loopback: latest manifest, blobs, what is not served, the
announcement of a new latest, and the model key parser."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from shared.catalog import Catalog, ModelState, open_catalog
from shared.config import CatalogSettings, ZenohSettings
from shared.errors import GateError
from shared.protocol import generate_keypair
from shared.releases import ModelOffer
from shared.store import FileStore, model_key, model_manifest_key
from shared.transport.errors import KeySpaceError, RemoteNotFoundError
from shared.transport.keys import model_blob_key, parse_model_key
from shared.transport.keys import model_manifest_key as manifest_topic
from shared.transport.router import open_router
from shared.transport.rpc import request, wait_until_served
from shared.transport.session import open_session
from tests.edge_agent.conftest import free_endpoint
from tests.trainer.publishing.checkpoints import make_run
from trainer.publishing import ModelServer, issue_release, publish, rollback

NAME = "radar-flow"
BLOB = 2048


@pytest.fixture(scope="module")
def endpoint() -> Iterator[str]:
    where = free_endpoint()
    with open_router(ZenohSettings(listen=[where])):
        yield where


def session_on(endpoint: str) -> zenoh.Session:
    return open_session(ZenohSettings(mode="client", connect=[endpoint]))


@pytest.fixture
def catalog(tmp_path: Path) -> Iterator[Catalog]:
    catalog = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'catalog.sqlite'}"))
    try:
        yield catalog
    finally:
        catalog.close()


def test_server_answers_latest_manifest_and_blobs_and_nothing_else(
    tmp_path: Path, endpoint: str, catalog: Catalog
) -> None:
    store = FileStore(tmp_path / "store")
    private, _ = generate_keypair()

    def release(version: str, seed: int, epe: float) -> None:
        publish(make_run(tmp_path / version, seed=seed), name=NAME, private_key=private,
                store=store, catalog=catalog, metrics={"epe_m": epe}, version=version)  # fmt: skip

    release("v1", 1, 0.3)
    release("v2", 2, 0.2)
    with pytest.raises(GateError):
        release("v3", 3, 0.9)
    with session_on(endpoint) as serving, session_on(endpoint) as asking:
        server = ModelServer(serving, store, catalog, blob_size=BLOB).start()
        announced: list[bytes] = []
        got = threading.Event()

        def heard(sample: zenoh.Sample) -> None:
            announced.append(sample.payload.to_bytes())
            got.set()

        subscriber = asking.declare_subscriber(manifest_topic(NAME), heard)
        try:
            assert wait_until_served(asking, manifest_topic(NAME))
            reply = request(asking, manifest_topic(NAME), timeout_s=5)
            offer = ModelOffer.from_json(reply.payload)
            assert offer.manifest.to_json() == store.get_bytes(model_manifest_key(NAME, "v2"))
            assert (offer.release.version, offer.release.sequence) == ("v2", 2)
            weights = store.get_bytes(model_key(NAME, "v2"))
            blobs = [
                request(asking, model_blob_key(NAME, "v2", i), timeout_s=5).payload
                for i in range(-(-len(weights) // BLOB))
            ]
            assert b"".join(blobs) == weights
            assert all(len(b) == BLOB for b in blobs[:-1])
            with pytest.raises(RemoteNotFoundError, match="no blob"):
                request(asking, model_blob_key(NAME, "v2", len(blobs)), timeout_s=5)
            with pytest.raises(RemoteNotFoundError, match="rejected"):
                request(asking, model_blob_key(NAME, "v3", 0), timeout_s=5)
            with pytest.raises(RemoteNotFoundError, match="no promoted version"):
                request(asking, manifest_topic("other-model"), timeout_s=5)
            # A rollback makes v1 the latest again: answered, and announced by the next step.
            assert server.step().announced == (NAME,)
            assert got.wait(5)
            got.clear()
            rollback(catalog, NAME, store=store, private_key=private)
            assert server.step().announced == (NAME,)
            assert server.step().outcome == "idle"
            assert got.wait(5)
            assert ModelOffer.from_json(announced[-1]).release.version == "v1"
            with pytest.raises(RemoteNotFoundError, match="rolled_back"):
                request(asking, model_blob_key(NAME, "v2", 0), timeout_s=5)
            back = ModelOffer.from_json(request(asking, manifest_topic(NAME), timeout_s=5).payload)
            assert (back.manifest.version, back.release.sequence) == ("v1", 3)
            got.clear()
            issue_release(catalog, store, NAME, private)  # a refresh: the same version, 4
            assert server.step().announced == (NAME,)
            assert got.wait(5)
            assert ModelOffer.from_json(announced[-1]).release.sequence == 4
            # Withdrawn in the catalog without a new release: the stale record is not served.
            catalog.set_model_state(NAME, "v1", ModelState.ROLLED_BACK)
            with pytest.raises(RemoteNotFoundError, match="issue a new release"):
                request(asking, manifest_topic(NAME), timeout_s=5)
            assert server.step().outcome == "idle"
        finally:
            subscriber.undeclare()
            server.close()


def test_model_keys_parse_back_and_bad_ones_are_refused() -> None:
    blob = parse_model_key(model_blob_key(NAME, "v2", 17))
    assert (blob.name, blob.kind, blob.version, blob.index) == (NAME, "blob", "v2", 17)
    manifest = parse_model_key(manifest_topic(NAME))
    assert (manifest.name, manifest.kind, manifest.version) == (NAME, "manifest", None)
    for bad in ("visc/v1/models/x", "visc/v1/models/x/v1/blob/01", "visc/v1/ingest/a/b/commit",
                "visc/v1/models/x/v1/blob/-1", "visc/v1/models/x/../blob/1"):  # fmt: skip
        with pytest.raises(KeySpaceError):
            parse_model_key(bad)
