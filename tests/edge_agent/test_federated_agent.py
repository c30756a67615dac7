"""Federated rounds from the command line (``visc edge fed-update``) and in the daemon
(``visc edge run --federated``): the update lands once, and a stop ends training at once."""

from __future__ import annotations

import json
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from edge_agent import local_training
from edge_agent.agent import EdgeAgent
from edge_agent.fed_answers import FedAnswers
from edge_agent.model_client import ModelClient
from edge_agent.model_runtime import ModelSlot
from shared.federated import dump_update
from shared.protocol import Signer, save_private_key
from shared.releases import TrustedKeys, sign_manifest
from shared.store import fed_key
from tests.edge_agent.federation import MODEL, Round, drive, fed_round, weights_of
from tests.edge_agent.test_agent import FAST_RETRY, running
from tests.edge_agent.test_agent import settings as agent_settings
from tests.ingest.conftest import make_fleet
from tests.ingest.fed import TRAINER_KEY
from tests.waiting import wait_until
from visc.cli import main

# Fixtures: the ingest tests' fleet (router, catalog, store, ingest service), a drive, a round.
__all__ = ["drive", "fed_round", "make_fleet"]


def install_model(r: Round) -> None:
    """Install the round's base as the vehicle's verified model in its spool."""
    client = ModelClient(None, MODEL, TrustedKeys([TRAINER_KEY[1]]), r.spool.root / "models",
                         ModelSlot())  # fmt: skip
    client.install(sign_manifest(r.live.manifest, TRAINER_KEY[0]),
                   dump_update(weights_of(r.live.network)))  # fmt: skip


def test_fed_update_command_answers_the_round_once(
    fed_round: Callable[..., Round], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    r = fed_round()
    install_model(r)
    key = save_private_key(tmp_path / "car-a.key", r.fleet.keys["car-a"])
    pub = tmp_path / "trainer.pub"
    pub.write_text(TRAINER_KEY[1].hex() + "\n")
    args = ["--data-dir", str(tmp_path / "data"), "edge", "fed-update", "--vehicle", "car-a",
            "--spool", str(r.spool.root), "--connect", r.fleet.endpoint, "--private-key",
            str(key), "--model", MODEL, "--model-key", str(pub),
            "--ingest-key", r.fleet.service.replies.signer.public_key.hex()]  # fmt: skip
    assert main([*args, "--json"]) == 0
    doc = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert doc["outcome"] == "sent", doc
    assert doc["answer"]["reply"]["object_key"] == fed_key("r1", "car-a")
    assert r.fleet.store.exists(fed_key("r1", "car-a"))
    assert main(args) == 0
    assert "skipped: already answered (sent)" in capsys.readouterr().out
    assert len(r.fleet.catalog.list_updates("r1")) == 1


def test_fed_update_command_without_an_installed_model_says_so(
    fed_round: Callable[..., Round], tmp_path: Path
) -> None:
    r = fed_round()
    key = save_private_key(tmp_path / "car-a.key", r.fleet.keys["car-a"])
    args = ["--data-dir", str(tmp_path / "data"), "edge", "fed-update", "--vehicle", "car-a",
            "--spool", str(r.spool.root), "--connect", r.fleet.endpoint, "--private-key",
            str(key), "--model", MODEL, "--model-key", TRAINER_KEY[1].hex(),
            "--ingest-key", r.fleet.service.replies.signer.public_key.hex()]  # fmt: skip
    assert main(args) == 4  # NotFoundError: run `visc edge model-update` first


def agent_for(r: Round, **settings: Any) -> EdgeAgent:
    edge = agent_settings(
        r.spool.root.parent, vehicle="car-a", model_name=MODEL,
        model_keys=[TRAINER_KEY[1].hex()], federated=True, fed_poll_s=0.2, fed_max_pairs=12,
        chunk_size=1 << 20, **settings,
    )  # fmt: skip
    return EdgeAgent(edge, r.spool.root, r.fleet.session, r.fleet.signer("car-a"), None,
                     retry=FAST_RETRY)  # fmt: skip


def test_the_daemon_answers_an_open_round_in_the_background(
    fed_round: Callable[..., Round],
) -> None:
    r = fed_round()
    install_model(r)
    answers = FedAnswers(r.spool.root / "fed")
    agent = agent_for(r)
    assert [d.name for d in agent.online_daemons()][-1] == "federated"
    with running(agent):
        wait_until(lambda: (a := answers.get("r1")) is not None and a.status == "sent",
                   timeout_s=60, message="the update sent")  # fmt: skip
        # later polls say "already answered" for r1, or "none" when a fetch times out under load
        wait_until(lambda: agent.report()["federated"]["round"] == "r1",
                   timeout_s=30, message="the report to name the round")  # fmt: skip
    assert r.fleet.store.exists(fed_key("r1", "car-a"))
    assert len(r.fleet.catalog.list_updates("r1")) == 1


def test_a_stop_ends_local_training_and_nothing_is_sent(
    fed_round: Callable[..., Round], monkeypatch: pytest.MonkeyPatch
) -> None:
    r = fed_round(local_steps=100_000)  # far longer than the test
    install_model(r)
    training = threading.Event()
    real = local_training.pair_loss

    def noted(*args: Any) -> Any:
        training.set()
        return real(*args)

    monkeypatch.setattr(local_training, "pair_loss", noted)
    agent = agent_for(r)
    with running(agent):  # joins every daemon thread when the stop is set (30 s at most)
        assert training.wait(60)
    assert agent.federated is not None
    assert agent.federated.last is not None
    assert agent.federated.last.outcome == "stopped"
    assert FedAnswers(r.spool.root / "fed").get("r1") is None
    assert not r.fleet.catalog.list_updates("r1")


def test_federated_without_a_model_is_a_configuration_error(tmp_path: Path) -> None:
    from edge_agent.errors import EdgeConfigError
    from shared.protocol import generate_keypair

    edge = agent_settings(tmp_path, federated=True)
    with pytest.raises(EdgeConfigError, match=r"needs edge\.model_name"):
        EdgeAgent(edge, tmp_path / "spool", None, Signer("car-1", generate_keypair()[0]), None,
                  connect=lambda: None)  # type: ignore[arg-type,return-value]  # fmt: skip


def test_the_daemon_logs_each_new_skip_reason_of_a_round(
    fed_round: Callable[..., Round], caplog: pytest.LogCaptureFixture
) -> None:
    r = fed_round(min_pairs=10_000, max_pairs=10_000)  # more than the drive holds
    agent = agent_for(r)
    caplog.set_level(logging.INFO, logger="visc.edge")
    assert agent.federated_step().detail == "no model is running"
    assert agent.federated_step().detail == "no model is running"  # told once
    install_model(r)
    assert agent.model_client is not None
    assert agent.model_client.load_local() is not None
    assert "radar frame pairs" in agent.federated_step().detail
    skips = [getattr(rec, "fields", {}).get("detail", "") for rec in caplog.records
             if rec.getMessage() == "fed_skipped"]  # fmt: skip
    assert len(skips) == 2, skips
    assert "no model is running" in skips[0]
    assert "radar frame pairs" in skips[1]
