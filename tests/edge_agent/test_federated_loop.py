"""The whole federated loop on loopback Zenoh with real parts only: the trainer's round runner
serves a signed spec, two vehicles (FederatedClient, each with its own spool and installed
model) train on their simulated drives and send, the real ingest service keeps the updates, and
the runner averages them into a promoted model."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import zenoh

from edge_agent.federated import FederatedClient
from edge_agent.model_runtime import LoadedModel, load_network
from edge_agent.spool import Spool
from shared.protocol import Signer
from shared.releases import ModelManifest, TrustedKeys
from shared.store import fed_key, model_key, model_manifest_key
from shared.transport.keys import fed_round_key
from shared.transport.rpc import wait_until_served
from tests.edge_agent.federation import drive
from tests.ingest.conftest import Fleet, make_fleet
from tests.ingest.fed import MODEL
from tests.trainer.federated.test_rounds import (
    OPERATOR,
    fleet,
    publish_base,
    start_round,
    trainer_session,
)

# Fixtures: the ingest fleet with a third vehicle, the trainer's session, a simulated drive.
__all__ = ["drive", "fleet", "make_fleet", "trainer_session"]


def runs(model: LoadedModel) -> Callable[[], LoadedModel]:
    """What a model slot answers: always ``model``."""
    return lambda: model


def test_two_vehicles_answer_a_trainer_round_and_it_ends_with_a_promoted_model(
    fleet: Fleet, trainer_session: zenoh.Session, tmp_path: Path, drive: Path
) -> None:
    publish_base(fleet, tmp_path)
    manifest = ModelManifest.from_json(fleet.store.get_bytes(model_manifest_key(MODEL, "v1")))
    weights = fleet.store.get_bytes(model_key(MODEL, "v1"))
    running = start_round(fleet, trainer_session, tmp_path, local_steps=3, min_pairs=8,
                          batch_pairs=2, learning_rate=1e-3)  # fmt: skip
    assert wait_until_served(fleet.session, fed_round_key(MODEL), timeout_s=30)
    trusted = TrustedKeys([OPERATOR[1]])
    sent = {}
    for vehicle, max_pairs in (("car-a", 12), ("car-b", 8)):
        spool = Spool(tmp_path / vehicle, vehicle, 1 << 20)
        spool.add_file(drive)
        live = load_network(manifest, weights)  # the verified base, as the model client loads it
        client = FederatedClient(fleet.session, Signer(vehicle, fleet.keys[vehicle]), MODEL,
                                 trusted, spool, runs(live),
                                 max_pairs=max_pairs, round_timeout_s=5.0)  # fmt: skip
        result = client.step()
        assert result.outcome == "sent", result.detail
        assert result.answer is not None
        sent[vehicle] = result.answer
    outcome = running.join()
    assert outcome.outcome == "promoted", outcome.message
    assert outcome.published is not None
    assert outcome.published.manifest.training["federated"]["vehicles"] == ["car-a", "car-b"]
    assert outcome.aggregate is not None
    assert outcome.aggregate.pairs == 12 + 8
    for vehicle, answer in sent.items():
        assert fleet.store.exists(fed_key(answer.round, vehicle))
