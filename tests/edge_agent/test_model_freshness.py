"""Freshness of the latest model, end to end over Zenoh on loopback (a real router, the real
model server, real published models, the real model client and its files): replayed and
downgraded release records are refused while the current model keeps running, an operator's
rollback is accepted, the accepted sequence survives a restart, a tampered record is detected,
and an expired one is refused."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from edge_agent.model_client import ModelClient
from edge_agent.model_runtime import ModelSlot
from shared.protocol import generate_keypair
from shared.releases import (
    RELEASE_FILE,
    ModelOffer,
    ModelRelease,
    TrustedKeys,
    manifest_digest,
    sign_release,
    utc_stamp,
)
from shared.transport.keys import model_manifest_key as manifest_topic
from shared.transport.rpc import request
from tests.edge_agent.test_model_client import (
    NAME,
    Fleet,
    open_fleet,
    serve_models,
    served_vehicle,
)
from trainer.publishing import ModelServer, issue_release, rollback

T0 = 1_900_000_000.0


class ReplayingServer(ModelServer):
    """A model server that answers ``offer`` when set (an attacker's replay or a forgery)."""

    offer: bytes | None = None

    def manifest_bytes(self, name: str) -> bytes:
        return self.offer if self.offer is not None else super().manifest_bytes(name)


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[Fleet]:
    yield from open_fleet(tmp_path)


@pytest.fixture
def server(endpoint: str, fleet: Fleet) -> Iterator[ReplayingServer]:
    yield from serve_models(endpoint, fleet, ReplayingServer)


@pytest.fixture
def vehicle(endpoint: str, server: ReplayingServer) -> Iterator[zenoh.Session]:
    yield from served_vehicle(endpoint)


def client(
    session: zenoh.Session | None, fleet: Fleet, folder: Path, now: float = T0
) -> ModelClient:
    return ModelClient(session, NAME, TrustedKeys([fleet.keys[1]]), folder, ModelSlot(),
                       timeout_s=5.0, wall_clock=lambda: now)  # fmt: skip


def offer_now(vehicle: zenoh.Session) -> bytes:
    """What the server answers right now (an eavesdropper records it for a later replay)."""
    return request(vehicle, manifest_topic(NAME), timeout_s=5).payload


def running(own: ModelClient) -> str | None:
    current = own.slot.current
    return None if current is None else current.version


def test_a_replayed_older_release_is_refused_and_the_current_model_keeps_running(
    fleet: Fleet, server: ReplayingServer, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    own = client(vehicle, fleet, tmp_path / "models")
    assert own.step().outcome == "updated"
    old = offer_now(vehicle)  # release 1: v1, a valid signed record, now out of date
    fleet.publish("v2", seed=2, epe=0.2)
    assert (own.step().outcome, running(own), own.status.sequence) == ("updated", "v2", 2)
    server.offer = old
    update = own.step()
    assert (update.outcome, update.version) == ("refused", "v1")
    assert "older than release 2" in update.error
    assert "replayed or downgraded" in own.status.last_error
    assert running(own) == "v2"
    assert own.status.sequence == 2
    assert (tmp_path / "models" / NAME / "current").read_text().strip() == "v2"
    assert (
        ModelRelease.from_json((tmp_path / "models" / NAME / RELEASE_FILE).read_bytes()).sequence
        == 2
    )
    server.offer = None  # the genuine answer again
    assert own.step().outcome == "current"


def test_an_operator_rollback_is_a_newer_release_and_is_accepted(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    fleet.publish("v2", seed=2, epe=0.2)
    own = client(vehicle, fleet, tmp_path / "models")
    assert (own.step().outcome, running(own)) == ("updated", "v2")
    back = rollback(fleet.catalog, NAME, store=fleet.store, private_key=fleet.keys[0])
    assert back.release is not None
    assert (back.release.sequence, back.release.version) == (3, "v1")
    update = own.step()
    assert (update.outcome, update.version) == ("updated", "v1")
    assert running(own) == "v1"
    assert own.status.sequence == 3
    # A refresh of the running version only raises the accepted sequence.
    issue_release(fleet.catalog, fleet.store, NAME, fleet.keys[0])
    assert (own.step().outcome, own.status.sequence) == ("current", 4)


def test_the_accepted_sequence_survives_a_restart(
    fleet: Fleet, server: ReplayingServer, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    folder = tmp_path / "models"
    fleet.publish("v1", seed=1, epe=0.3)
    first = client(vehicle, fleet, folder)
    assert first.step().outcome == "updated"
    old = offer_now(vehicle)
    fleet.publish("v2", seed=2, epe=0.2)
    assert first.step().outcome == "updated"
    # Reboot: a new client on the same folder, offline first, then online to a replayer.
    rebooted = client(None, fleet, folder)
    assert rebooted.step().outcome == "failed"  # no session
    assert (running(rebooted), rebooted.status.sequence) == ("v2", 2)
    server.offer = old
    online = client(vehicle, fleet, folder)
    update = online.step()
    assert (update.outcome, update.version) == ("refused", "v1")
    assert running(online) == "v2"


def test_a_crash_between_the_release_file_and_the_current_pointer_recovers(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    fleet.publish("v2", seed=2, epe=0.2)
    assert client(vehicle, fleet, tmp_path / "a").step().version == "v2"
    # Stand for a crash after release 2 was kept but before ``current`` moved from v1 to v2.
    (tmp_path / "a" / NAME / "current").write_text("v1\n")
    (tmp_path / "a" / NAME / "v1").mkdir()
    for name in ("model.safetensors", "manifest.json"):
        (tmp_path / "a" / NAME / "v1" / name).write_bytes(
            fleet.store.get_bytes(f"models/{NAME}/v1/{name}")
        )
    again = client(vehicle, fleet, tmp_path / "a")
    update = again.step()  # the same release 2 is accepted again and v2 installed
    assert (update.outcome, update.version, again.status.sequence) == ("updated", "v2", 2)


def test_a_tampered_or_forged_release_is_detected_and_refused(
    fleet: Fleet, server: ReplayingServer, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    fleet.publish("v1", seed=1, epe=0.3)
    own = client(vehicle, fleet, tmp_path / "models")
    assert own.step().outcome == "updated"
    fleet.publish("v2", seed=2, epe=0.2)
    genuine = json.loads(offer_now(vehicle))
    # A sequence raised by hand (to outrank a future rollback): the signature fails.
    raised = json.loads(json.dumps(genuine))
    raised["release"]["sequence"] = 99
    # The current release record with the old, still validly signed, manifest of v1.
    swapped = json.loads(json.dumps(genuine))
    swapped["manifest"] = json.loads(fleet.store.get_bytes(f"models/{NAME}/v1/manifest.json"))
    # A record well formed and with a high sequence, signed by a key the vehicle does not trust.
    stranger = sign_release(
        ModelRelease(NAME, "v2", 50, genuine["release"]["manifest_sha256"],
                     genuine["release"]["issued_at"]),
        generate_keypair()[0],
    )  # fmt: skip
    forged = {**genuine, "release": stranger.to_dict()}
    for doc, why in ((raised, "does not verify"), (swapped, "not the manifest served"),
                     (forged, "not trusted")):  # fmt: skip
        server.offer = json.dumps(doc).encode()
        update = own.step()
        assert update.outcome == "refused"
        assert why in update.error
        assert (running(own), own.status.sequence) == ("v1", 1)
    assert not (tmp_path / "models" / NAME / "v2").exists()
    server.offer = None
    assert (own.step().outcome, running(own), own.status.sequence) == ("updated", "v2", 2)


def test_an_expired_release_is_refused_until_the_operator_issues_a_fresh_one(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    from tests.trainer.publishing.checkpoints import make_run
    from trainer.publishing import publish

    publish(make_run(tmp_path / "run"), name=NAME, private_key=fleet.keys[0], store=fleet.store,
            catalog=fleet.catalog, metrics={"epe_m": 0.3}, version="v1", ttl_s=3600,
            now=lambda: T0)  # fmt: skip
    late = client(vehicle, fleet, tmp_path / "models", now=T0 + 7200)
    update = late.step()
    assert (update.outcome, update.version) == ("refused", "v1")
    assert "expired at" in update.error
    assert running(late) is None
    assert not (tmp_path / "models" / NAME / "v1").exists()
    fresh = issue_release(fleet.catalog, fleet.store, NAME, fleet.keys[0], ttl_s=3600,
                          now=lambda: T0 + 7000)  # fmt: skip
    assert fresh.sequence == 2
    assert (late.step().outcome, running(late), late.status.sequence) == ("updated", "v1", 2)
    served = ModelOffer.from_json(offer_now(vehicle))
    assert served.release.expires_at == utc_stamp(T0 + 7000 + 3600)
    assert served.release.manifest_sha256 == manifest_digest(served.manifest)
