"""The edge's trust in its installed models and its release state, end to end on loopback (a
real router, the real model server, real published models, the real model client and its files):
a hostile offer is refused as invalid, tampered weights fall back to the intact previous version
at start (never to one a rollback withdrew), a corrupt release state refuses every release until
an operator clears it, and a provisioned minimum closes first-boot trust."""

from __future__ import annotations

import logging
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh

from edge_agent.agent import EdgeAgent
from edge_agent.model_client import ModelClient
from edge_agent.model_runtime import ModelSlot
from shared.errors import InvalidInputError
from shared.protocol import Signer, generate_keypair
from shared.releases import RELEASE_FILE, WEIGHTS_FILE, ModelRelease, TrustedKeys
from shared.transport.keys import model_manifest_key as manifest_topic
from shared.transport.messages import JSON_ENCODING
from shared.transport.rpc import request, wait_until_served
from tests.edge_agent.conftest import VEHICLE, client_session
from tests.edge_agent.test_agent import settings as agent_settings
from tests.edge_agent.test_model_client import (
    NAME,
    Fleet,
    open_fleet,
    serve_models,
    served_vehicle,
)
from tests.edge_agent.test_model_freshness import ReplayingServer
from tests.trainer.publishing.checkpoints import make_run
from trainer.publishing import publish, rollback
from visc.cli import main

T0 = 1_900_000_000.0


@pytest.fixture
def fleet(tmp_path: Path) -> Iterator[Fleet]:
    yield from open_fleet(tmp_path)


@pytest.fixture
def server(endpoint: str, fleet: Fleet) -> Iterator[ReplayingServer]:
    yield from serve_models(endpoint, fleet, ReplayingServer)


@pytest.fixture
def vehicle(endpoint: str, server: ReplayingServer) -> Iterator[zenoh.Session]:
    yield from served_vehicle(endpoint)


def release(fleet: Fleet, version: str, minute: int, epe: float) -> None:
    """Publish and promote ``version``, its manifest made ``minute`` minutes after T0."""
    publish(make_run(fleet.runs / version, seed=minute), name=NAME, private_key=fleet.keys[0],
            store=fleet.store, catalog=fleet.catalog, metrics={"epe_m": epe}, version=version,
            now=lambda: T0 + 60 * minute)  # fmt: skip


def client(session: zenoh.Session | None, fleet: Fleet, folder: Path, **kw: int) -> ModelClient:
    return ModelClient(session, NAME, TrustedKeys([fleet.keys[1]]), folder, ModelSlot(),
                       timeout_s=5.0, wall_clock=lambda: T0 + 3600, **kw)  # fmt: skip


def running(own: ModelClient) -> str | None:
    current = own.slot.current
    return None if current is None else current.version


def offer_now(vehicle: zenoh.Session) -> bytes:
    return request(vehicle, manifest_topic(NAME), timeout_s=5).payload


def tamper(folder: Path, version: str) -> None:
    """Flip one byte of an installed version's weights (a bad disk, or an attacker)."""
    path = folder / NAME / version / WEIGHTS_FILE
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x01
    path.write_bytes(bytes(data))


def installed_v1_then_v2(fleet: Fleet, vehicle: zenoh.Session, folder: Path) -> ModelClient:
    """A vehicle that installed v1, then v2 (v1 kept as the fallback): its model client."""
    release(fleet, "v1", 0, 0.3)
    own = client(vehicle, fleet, folder)
    assert own.step().version == "v1"
    release(fleet, "v2", 1, 0.2)
    assert own.step().version == "v2"
    return own


# --- defect 5: a hostile offer ---------------------------------------------------------------
@pytest.mark.parametrize(
    ("offer", "why"),
    [(b"[" * 100_000 + b"]" * 100_000, "nested"),
     (b'{"a":' * 100_000 + b"1" + b"}" * 100_000, "nested"),
     (b" " * (2 << 20), "over the limit of"),
     (b"\xff\xfe not json", "not valid JSON")],
    ids=["arrays-100k-deep", "objects-100k-deep", "oversize", "not-json"],
)  # fmt: skip
def test_a_hostile_offer_is_refused_as_invalid_and_the_running_model_keeps_running(
    fleet: Fleet, server: ReplayingServer, vehicle: zenoh.Session, tmp_path: Path,
    offer: bytes, why: str,
) -> None:  # fmt: skip
    release(fleet, "v1", 0, 0.3)
    own = client(vehicle, fleet, tmp_path / "models")
    assert own.step().outcome == "updated"
    server.offer = offer
    update = own.step()  # raised RecursionError before, with last_error never set
    assert (update.outcome, running(own)) == ("refused", "v1")
    assert update.cause is not None
    assert issubclass(update.cause, InvalidInputError)
    assert why in update.error
    assert why in own.status.last_error
    server.offer = None
    assert (own.step().outcome, own.status.last_error) == ("current", "")


def test_a_hostile_error_reply_100k_levels_deep_is_refused_and_the_model_keeps_running(
    endpoint: str, fleet: Fleet, tmp_path: Path
) -> None:
    release(fleet, "v1", 0, 0.3)
    folder = tmp_path / "models"
    for _server in serve_models(endpoint, fleet, ReplayingServer):
        with client_session(endpoint) as session:
            assert wait_until_served(session, manifest_topic(NAME))
            assert client(session, fleet, folder).step().outcome == "updated"
    deep = b'{"code":' * 100_000 + b'"x"' + b"}" * 100_000
    with client_session(endpoint) as hostile, client_session(endpoint) as session:
        queryable = hostile.declare_queryable(
            manifest_topic(NAME), lambda query: query.reply_err(deep, encoding=JSON_ENCODING)
        )
        try:
            assert wait_until_served(session, manifest_topic(NAME))
            own = client(session, fleet, folder)
            update = own.step()  # raised RecursionError from the error reply's decoding before
        finally:
            queryable.undeclare()
    assert (update.outcome, running(own)) == ("refused", "v1")
    assert update.cause is not None
    assert issubclass(update.cause, InvalidInputError)
    assert own.status.last_error == update.error != ""


def test_edge_model_update_exits_with_the_input_error_code_for_a_malformed_offer(
    endpoint: str, fleet: Fleet, server: ReplayingServer, tmp_path: Path
) -> None:
    server.offer = b"[" * 100_000 + b"]" * 100_000
    args = ["--data-dir", str(tmp_path / "data"), "edge", "model-update", "--spool",
            str(tmp_path / "spool"), "--connect", endpoint, "--model", NAME, "--model-key",
            fleet.keys[1].hex()]  # fmt: skip
    assert main(args) == InvalidInputError.exit_code


# --- defect 8: tampered weights at start -----------------------------------------------------
def test_tampered_current_weights_fall_back_to_the_intact_previous_version_at_start(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    folder = tmp_path / "models"
    installed_v1_then_v2(fleet, vehicle, folder)
    tamper(folder, "v2")
    rebooted = client(None, fleet, folder)  # offline after a reboot
    assert rebooted.step().outcome == "failed"  # no session
    assert running(rebooted) == "v1"
    report = rebooted.status.report()
    assert report["state"] == "fallback"
    assert report["fallback"] == "v1"
    assert "sha256" in report["boot_failed"]["v2"]
    events = {name: fields for name, _level, fields in rebooted.take_events()}
    assert events["model_fallback"]["failed"] == {"v2": report["boot_failed"]["v2"]}
    assert events["model_fallback"]["running"] == "v1"
    # Online again, the release still names v2: it is fetched again and replaces the fallback.
    online = client(vehicle, fleet, folder)
    assert (online.step().outcome, running(online)) == ("updated", "v2")
    assert online.status.report()["state"] == "running"
    assert online.slot.previous is not None
    assert online.slot.previous.version == "v1"


def test_nothing_runs_when_every_installed_version_fails_and_the_telemetry_says_so(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    folder = tmp_path / "models"
    installed_v1_then_v2(fleet, vehicle, folder)
    tamper(folder, "v1")
    (folder / NAME / "current").write_text("../../etc\n")  # a pointer that names no version
    rebooted = client(None, fleet, folder)
    rebooted.step()
    report = rebooted.status.report()
    assert (running(rebooted), report["state"]) == ("v2", "fallback")
    tamper(folder, "v2")
    again = client(None, fleet, folder)
    again.step()
    report = again.status.report()
    assert (running(again), report["state"]) == (None, "no_model")
    assert set(report["boot_failed"]) == {"current", "v1", "v2"}
    assert "no model" in again.status.last_error


def test_a_lost_current_pointer_runs_the_newest_installed_version_and_a_first_boot_nothing(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    folder = tmp_path / "models"
    empty = client(None, fleet, folder)
    empty.step()
    assert (running(empty), empty.status.report()["boot_failed"], empty.status.last_error) == (
        None, {}, ""
    )  # fmt: skip
    installed_v1_then_v2(fleet, vehicle, folder)
    (folder / NAME / "current").unlink()
    rebooted = client(None, fleet, folder)
    rebooted.step()
    assert (running(rebooted), rebooted.status.report()["state"]) == ("v2", "fallback")
    assert "missing" in rebooted.status.report()["boot_failed"]["current"]


def test_a_version_a_rollback_withdrew_is_removed_and_never_a_fallback(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    folder = tmp_path / "models"
    own = installed_v1_then_v2(fleet, vehicle, folder)
    assert (folder / NAME / "v1").is_dir()  # v1 was superseded: kept as the fallback
    rollback(fleet.catalog, NAME, store=fleet.store, private_key=fleet.keys[0])  # v2 withdrawn
    assert (own.step().outcome, running(own)) == ("updated", "v1")
    assert not (folder / NAME / "v2").exists()
    assert own.slot.previous is None  # nor kept in memory for an inference-failure rollback
    tamper(folder, "v1")
    rebooted = client(None, fleet, folder)
    rebooted.step()
    assert (running(rebooted), rebooted.status.report()["state"]) == (None, "no_model")


def test_a_second_rollback_to_a_version_never_installed_withdraws_the_first_target(
    fleet: Fleet, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    folder = tmp_path / "models"
    release(fleet, "v1", 0, 0.3)
    release(fleet, "v2", 1, 0.2)
    own = client(vehicle, fleet, folder)
    assert own.step().version == "v2"  # this vehicle never ran v1
    release(fleet, "v3", 2, 0.1)
    assert own.step().version == "v3"
    rollback(fleet.catalog, NAME, store=fleet.store, private_key=fleet.keys[0])  # back to v2
    assert own.step().version == "v2"
    rollback(fleet.catalog, NAME, store=fleet.store, private_key=fleet.keys[0])  # back to v1
    assert (own.step().version, running(own)) == ("v1", "v1")
    # v1's manifest is older than v2's: going to it withdrew v2, which is gone from disk.
    assert sorted(p.name for p in (folder / NAME).iterdir() if p.is_dir()) == ["v1"]


# --- the downgrade window: a corrupt release state -------------------------------------------
def test_a_corrupt_release_state_refuses_every_release_until_an_operator_clears_it(
    fleet: Fleet, server: ReplayingServer, vehicle: zenoh.Session, tmp_path: Path,
    caplog: pytest.LogCaptureFixture,
) -> None:  # fmt: skip
    spool = tmp_path / "spool"
    release(fleet, "v1", 0, 0.3)
    own = client(vehicle, fleet, spool / "models")
    own.step()
    old = offer_now(vehicle)  # release 1 (v1): validly signed, now out of date
    release(fleet, "v2", 1, 0.2)
    assert own.step().version == "v2"
    state = spool / "models" / NAME / RELEASE_FILE
    state.write_bytes(b'{"schema_version": 1, "kind": "visc-model-rel')  # a torn or bad disk
    agent = EdgeAgent(
        agent_settings(tmp_path, model_name=NAME, model_keys=[fleet.keys[1].hex()]),
        spool, vehicle, Signer(VEHICLE, generate_keypair()[0]),
    )  # fmt: skip
    server.offer = old
    with caplog.at_level(logging.WARNING, logger="visc.edge"):
        update = agent.model_step()
    assert update.outcome == "refused"  # accepted before: the state had reset to "none"
    assert "release state" in update.error
    report = agent.report()["model"]
    assert (report["version"], report["state"]) == ("v2", "release_state_corrupt")
    assert str(state) in report["release_state_error"]
    assert "release state" in report["last_error"]
    assert any(getattr(r, "event", "") == "model_release_state_corrupt" for r in caplog.records)
    assert agent.model_client is not None
    server.offer = None  # the genuine, newest record is refused as well: nothing is accepted
    agent.model_client.notify()
    assert agent.model_step().outcome == "refused"
    assert state.read_bytes().startswith(b'{"schema_version": 1, "kind": "visc-model-rel')
    # The operator clears the state (moved aside, kept for a look): the next record is accepted.
    code = main(["--data-dir", str(tmp_path / "data"), "edge", "model-release", "--spool",
                 str(spool), "--model", NAME, "--clear"])  # fmt: skip
    assert code == 0
    assert not state.exists()
    assert list(state.parent.glob(f"{RELEASE_FILE}.corrupt*"))
    agent.model_client.notify()
    assert agent.model_step().outcome == "current"
    report = agent.report()["model"]
    assert (report["state"], report["release"], report["release_state_error"]) == ("running", 2, "")
    assert ModelRelease.from_json(state.read_bytes()).sequence == 2


def test_clearing_a_readable_release_state_is_refused(fleet: Fleet, tmp_path: Path) -> None:
    spool = tmp_path / "spool"
    (spool / "models" / NAME).mkdir(parents=True)
    args = ["--data-dir", str(tmp_path / "data"), "edge", "model-release", "--spool", str(spool),
            "--model", NAME]  # fmt: skip
    assert main([*args, "--clear"]) == 6  # nothing to clear: no state yet
    assert main(args) == 0


# --- first-boot trust: the provisioned minimum -----------------------------------------------
def test_a_first_boot_refuses_releases_below_the_provisioned_minimum(
    fleet: Fleet, server: ReplayingServer, vehicle: zenoh.Session, tmp_path: Path
) -> None:
    release(fleet, "v1", 0, 0.3)
    old = offer_now(vehicle)
    release(fleet, "v2", 1, 0.2)
    server.offer = old  # a replayer answers a new vehicle with the validly signed release 1
    fresh = client(vehicle, fleet, tmp_path / "models", min_sequence=2)
    update = fresh.step()
    assert (update.outcome, update.version, running(fresh)) == ("refused", "v1", None)
    assert "below the minimum release 2" in update.error
    assert not (tmp_path / "models" / NAME / "v1").exists()
    # The agent takes the minimum from its settings (what `visc vehicle provision` writes).
    agent = EdgeAgent(
        agent_settings(tmp_path, model_name=NAME, model_keys=[fleet.keys[1].hex()],
                       model_min_release=2),
        tmp_path / "spool", vehicle, Signer(VEHICLE, generate_keypair()[0]),
    )  # fmt: skip
    assert agent.model_step().outcome == "refused"
    assert agent.report()["model"]["version"] is None
    server.offer = None
    assert (fresh.step().outcome, running(fresh), fresh.status.sequence) == ("updated", "v2", 2)
