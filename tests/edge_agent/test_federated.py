"""The vehicle's federated round client against a served round spec and the real ingest service
(loopback router, SQLite catalog, file store): one update per round, skips with their reasons."""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import replace
from pathlib import Path
from typing import Any

import pytest
import zenoh

from edge_agent.fed_answers import FedAnswer, FedAnswers
from edge_agent.federated import FederatedClient, FedResult
from edge_agent.model_runtime import LoadedModel
from edge_agent.priority import lower_thread_priority
from edge_agent.spool import Spool
from shared.federated import RoundSpec, check_update, load_update, sign_round
from shared.protocol import Signer, generate_keypair
from shared.releases import TrustedKeys, utc_stamp
from shared.store import fed_key
from tests.edge_agent.conftest import client_session
from tests.edge_agent.federation import (
    FAST_RETRY,
    MODEL,
    RULES,
    Round,
    drive,
    fed_round,
    running_model,
    serve_spec,
    weights_of,
)
from tests.ingest.conftest import make_fleet
from tests.ingest.fed import TRAINER_KEY

# Fixtures: the ingest tests' fleet (router, catalog, store, ingest service), a drive, a round.
__all__ = ["drive", "fed_round", "make_fleet"]


def test_an_update_lands_in_the_store_and_catalog_and_a_second_attempt_is_a_no_op(
    fed_round: Callable[..., Round],
) -> None:
    r = fed_round()
    before = weights_of(r.live.network)
    result = r.client().step()
    assert result.outcome == "sent", result.detail
    answer = result.answer
    assert answer is not None
    assert answer.reply is not None
    assert answer.status == "sent"
    assert answer.n_pairs == 12
    assert answer.steps == 4
    assert answer.loss_before is not None
    assert answer.loss_after is not None
    assert answer.loss_after < answer.loss_before
    assert answer.reply["object_key"] == fed_key("r1", "car-a")
    assert answer.reply["duplicate"] is False
    stored = r.fleet.store.get_bytes(fed_key("r1", "car-a"))
    assert len(stored) == answer.size
    check_update(before, load_update(stored), r.spec.max_delta_norm)  # the trainer's own check
    [row] = r.fleet.catalog.list_updates("r1")
    assert row.vehicle_id == "car-a"
    assert row.sha256 == answer.sha256
    assert row.n_samples == 12
    assert FedAnswers(r.spool.root / "fed").get("r1") == answer  # recorded on disk
    assert "trained 4 steps on 12 pairs" in result.describe()
    again = r.client().step()  # a restarted vehicle: same spool, new client
    assert again.outcome == "skipped"
    assert "already answered (sent)" in again.detail
    assert len(r.fleet.catalog.list_updates("r1")) == 1
    after = weights_of(r.live.network)
    assert all((after[k] == before[k]).all() for k in before)  # the live model never changed


def test_a_vehicle_trains_on_at_most_the_rounds_max_pairs(
    fed_round: Callable[..., Round],
) -> None:
    r = fed_round(max_pairs=10)  # the vehicle would take 12
    client = r.client()
    assert client.pair_limit(r.spec) == 10
    assert client.pair_limit(replace(r.spec, max_pairs=256)) == 12  # its own bound
    assert r.client(max_pairs=4).pair_limit(r.spec) == 8  # never below the round's min_pairs
    result = client.step()
    assert result.outcome == "sent", result.detail
    assert result.answer is not None
    assert result.answer.n_pairs == 10
    assert [u.n_samples for u in r.fleet.catalog.list_updates("r1")] == [10]


class LosesTheReply(FederatedClient):
    """A vehicle killed after ingest stored its update but before the reply was recorded."""

    def send(self, spec: RoundSpec, answer: FedAnswer, payload: bytes) -> FedResult:
        super().send(spec, answer, payload)
        self.answers.put(answer)  # back to pending, as a crash before the write would leave it
        raise RuntimeError("killed")


def test_a_vehicle_killed_before_the_reply_resends_the_same_bytes_after_restart(
    fed_round: Callable[..., Round], drive: Path
) -> None:
    r = fed_round()
    first = r.client()
    crashing = LosesTheReply(first.session, first.signer, MODEL, first.trusted, r.spool,
                             first.model, retry=FAST_RETRY, max_pairs=12)  # fmt: skip
    with pytest.raises(RuntimeError, match="killed"):
        crashing.step()
    pending = FedAnswers(r.spool.root / "fed").get("r1")
    assert pending is not None
    assert pending.status == "pending"
    r.spool.add_file(drive)  # the spool changed meanwhile: retraining would give other weights
    result = r.client().step()
    assert result.outcome == "sent", result.detail
    assert result.answer is not None
    assert result.answer.sha256 == pending.sha256
    assert result.answer.reply is not None
    assert result.answer.reply["duplicate"] is True
    assert not (r.spool.root / "fed" / "r1.safetensors").exists()  # dropped once final
    assert len(r.fleet.catalog.list_updates("r1")) == 1


def test_an_update_ingest_refuses_is_recorded_and_not_sent_again(
    fed_round: Callable[..., Round],
) -> None:
    r = fed_round()
    r.fleet.catalog.close_round("r1")  # the trainer closed it before closes_at
    result = r.client().step()
    assert result.outcome == "refused"
    assert "ingest refused" in result.detail
    assert result.answer is not None
    assert result.answer.status == "refused"
    assert r.client().step().detail == "already answered (refused)"
    assert not r.fleet.catalog.list_updates("r1")


# --- skips: no ingest needed, only a served round spec ---------------------------------------


@pytest.fixture
def vehicle(endpoint: str) -> Iterator[zenoh.Session]:
    with client_session(endpoint) as session:
        yield session


def spec_for(live: LoadedModel, key: bytes = TRAINER_KEY[0], **changes: Any) -> RoundSpec:
    now = time.time()
    spec = RoundSpec("r7", MODEL, live.version, live.manifest.weights.sha256, utc_stamp(now - 60),
                     utc_stamp(now + 600), **RULES)  # fmt: skip
    return sign_round(replace(spec, **changes), key)


def skip_client(
    session: zenoh.Session, tmp_path: Path, live: LoadedModel, **kwargs: Any
) -> FederatedClient:
    spool = Spool(tmp_path / "spool", "car-a", 1 << 20)
    trusted = kwargs.pop("trusted", TrustedKeys([TRAINER_KEY[1]]))
    return FederatedClient(session, Signer("car-a", generate_keypair()[0]), MODEL, trusted, spool,
                           lambda: live, round_timeout_s=0.5, **kwargs)  # fmt: skip


def test_no_round_served_means_no_round(vehicle: zenoh.Session, tmp_path: Path) -> None:
    result = skip_client(vehicle, tmp_path, running_model()).step()
    assert result.outcome == "none"
    assert "no reply" in result.detail


@pytest.mark.parametrize(
    ("case", "reason"),
    [
        ("untrusted", "untrusted round spec"),
        ("other base", "the round's base is v0"),
        ("answered", "already answered (abandoned)"),
        ("closed", "closed at"),
        ("too few pairs", "0 radar frame pairs to train on, fewer than the 8 needed"),
    ],
)
def test_rounds_the_vehicle_must_not_answer_are_skipped_with_the_reason(
    vehicle: zenoh.Session, tmp_path: Path, case: str, reason: str
) -> None:
    live = running_model("v1")
    spec = spec_for(live)
    kwargs: dict[str, Any] = {}
    if case == "untrusted":
        spec = spec_for(live, key=generate_keypair()[0])
    elif case == "other base":
        spec = spec_for(live, base_version="v0")
    elif case == "closed":
        kwargs["wall_clock"] = lambda: time.time() + 3600
    client = skip_client(vehicle, tmp_path, live, **kwargs)
    if case == "answered":
        client.answers.put(FedAnswer(round="r7", model=MODEL, base_version="v1",
                                     status="abandoned", error="earlier"))  # fmt: skip
    with serve_spec(vehicle, spec):
        result = client.step()
    assert result.outcome == "skipped"
    assert result.round == "r7"
    assert reason in result.detail
    assert not (client.spool.root / "fed" / "r7.safetensors").exists()


def test_a_damaged_answer_file_fails_the_step_naming_it(
    vehicle: zenoh.Session, tmp_path: Path
) -> None:
    live = running_model("v1")
    client = skip_client(vehicle, tmp_path, live)
    client.answers.folder.mkdir(parents=True)
    (client.answers.folder / "r7.json").write_text("{not json")
    with serve_spec(vehicle, spec_for(live)):
        result = client.step()
    assert result.outcome == "failed"
    assert "r7.json" in result.detail


def test_the_training_thread_lowers_only_its_own_priority() -> None:
    seen: dict[str, int] = {}

    def lowered() -> None:
        tid = threading.get_native_id()
        before = os.getpriority(os.PRIO_PROCESS, tid)
        seen["ok"] = int(lower_thread_priority(3))
        seen["delta"] = os.getpriority(os.PRIO_PROCESS, tid) - before

    main_before = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    thread = threading.Thread(target=lowered)
    thread.start()
    thread.join()
    assert seen == {"ok": 1, "delta": 3}
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == main_before
