"""The round client picks its training data by the round's objective, against the real ingest.

A ``visc`` round trains on the vehicle's own label shards (the labeler library's shard of a
simulated drone drive, kept in the spool as edge labelling keeps it) and its update names them;
a ``self`` round trains on radar pairs as before and names none.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from edge_agent.labelling import LogLabelState
from edge_agent.labelling.records import write_label_state
from edge_agent.spool import Spool
from edge_agent.status import RoundAnswer
from shared.federated import check_update, load_update
from shared.ids import sha256_file
from shared.labels import LabelShard, write_shard
from shared.store import fed_key
from supervision import SupervisionConfig, label_log
from tests.edge_agent.federation import Round, drive, fed_round, weights_of
from tests.ingest.conftest import make_fleet
from tests.supervision.drives import Drive, shared_drive

__all__ = ["drive", "fed_round", "make_fleet"]


@pytest.fixture(scope="module")
def labelled(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> tuple[Drive, LabelShard]:
    d = shared_drive(tmp_path_factory, worker_id)
    return d, label_log(d.mcap, d.trajectory(), SupervisionConfig(flow_preset="fast"))


def _label_in_spool(spool: Spool, labelled: tuple[Drive, LabelShard]) -> Path:
    """The drive in the spool with its shard and a ``labelled`` record, as edge labelling leaves."""
    d, shard = labelled
    state = spool.add_file(d.mcap, log=shard.log_id)
    path = write_shard(spool.label_shard_path(shard.log_id), shard)
    write_label_state(spool, LogLabelState(
        log=shard.log_id, log_sha256=sha256_file(spool.mcap_path(state.log)),
        status="labelled", labeler_version=shard.labeler_version,
        config_hash=shard.config_hash, n_pairs=len(shard), shard_sha256=sha256_file(path),
        shard_bytes=path.stat().st_size,
    ))  # fmt: skip
    return path


def test_a_visc_round_trains_on_the_spools_label_shards_and_names_them(
    fed_round: Callable[..., Round], labelled: tuple[Drive, LabelShard]
) -> None:
    r = fed_round(objective="visc", proximal_mu=0.01)
    r.fleet.catalog.set_vehicle_uploads("car-a", False)  # its logs never reach the catalog
    path = _label_in_spool(r.spool, labelled)
    result = r.client().step()
    assert result.outcome == "sent", result.detail
    a = result.answer
    assert a is not None
    assert a.objective == "visc"
    assert a.n_pairs == 12  # the client's max_pairs, every one from the shard
    assert a.shards == [{"log_id": labelled[1].log_id, "shard_sha256": sha256_file(path),
                         "pairs": 12}]  # fmt: skip
    assert a.label_quality is not None
    assert 0 < a.label_quality["labelled_share"] <= 1
    assert "VISC loss" in result.describe()
    assert "VISC loss" in RoundAnswer.of(a).describe()  # visc edge status's line
    assert a.loss_after is not None
    assert a.loss_before is not None
    assert a.loss_after < a.loss_before
    stored = r.fleet.store.get_bytes(fed_key("r1", "car-a"))
    check_update(weights_of(r.live.network), load_update(stored), r.spec.max_delta_norm)


def test_a_visc_round_without_label_shards_waits_for_them(
    fed_round: Callable[..., Round],
) -> None:
    r = fed_round(objective="visc")
    client = r.client()
    result = client.step()
    assert result.outcome == "skipped"
    assert "0 labelled pairs to train on" in result.detail
    assert "from 0 label shards" in result.detail
    assert client.answers.get("r1") is None  # not final: the next poll tries again


def test_a_self_round_trains_on_radar_pairs_and_names_no_shards(
    fed_round: Callable[..., Round], labelled: tuple[Drive, LabelShard]
) -> None:
    r = fed_round()
    _label_in_spool(r.spool, labelled)  # shards present, but the round asks for L_self
    result = r.client().step()
    assert result.outcome == "sent", result.detail
    a = result.answer
    assert a is not None
    assert (a.objective, a.shards, a.label_quality) == ("self", None, None)
    assert "L_self" in result.describe()
    assert "L_self" in RoundAnswer.of(a).describe()


def test_the_shards_travel_with_the_update_and_ingest_checks_their_logs(
    fed_round: Callable[..., Round], labelled: tuple[Drive, LabelShard]
) -> None:
    r = fed_round(objective="visc")  # car-a uploads its logs, but this one never reached ingest
    _label_in_spool(r.spool, labelled)
    result = r.client().step()
    assert result.outcome == "refused"
    assert "label shards of logs the catalog does not hold" in result.detail
    assert labelled[1].log_id in result.detail
