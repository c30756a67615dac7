"""The shards a federated update names: checked against the catalog for a vehicle that uploads
its logs, taken on the vehicle's word (bounds only) for a no-upload vehicle."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from shared.federated import RoundSpec, dump_update
from shared.transport.errors import RemoteInvalidError, RemoteRefusedError
from tests.ingest.conftest import Fleet
from tests.ingest.fed import (
    base_weights,
    install_base,
    open_round,
    send_update,
    shifted,
    wait_for_fed_queryable,
)

PAYLOAD = dump_update(shifted(base_weights(), 0.01))
QUALITY = {"labelled_share": 0.8, "flags": {"camera_blind": 2, "no_dynamic": 0, "radar_gap": 0}}


@pytest.fixture
def fed(make_fleet: Callable[..., Fleet]) -> tuple[Fleet, RoundSpec]:
    fleet = make_fleet()
    wait_for_fed_queryable(fleet.session)
    digest = install_base(fleet.store, fleet.catalog, base_weights())
    return fleet, open_round(fleet.catalog, digest)


def shards(*entries: tuple[str, int]) -> list[dict[str, Any]]:
    return [{"log_id": log, "shard_sha256": "5a" * 32, "pairs": pairs} for log, pairs in entries]


def rejected(fleet: Fleet, reason: str) -> float:
    return fleet.service.metrics.value(
        "visc_ingest_rejections_total", kind="fed_update", reason=reason
    )


def test_an_uploading_vehicle_may_name_only_its_own_logs_in_the_catalog(
    fed: tuple[Fleet, RoundSpec], good_log: Path
) -> None:
    fleet, spec = fed
    assert fleet.uploader("car-a").upload("log-1", good_log).state == "committed"
    assert fleet.uploader("car-b").upload("log-2", good_log).state == "committed"
    with pytest.raises(RemoteRefusedError, match=r"does not hold for car-a: \['log-2'\]") as err:
        send_update(fleet.session, fleet.signer("car-a"), spec.round_id, PAYLOAD, 8,
                    shards=shards(("log-1", 4), ("log-2", 4)))  # fmt: skip
    assert err.value.retryable is False
    assert rejected(fleet, "unknown_shard_log") == 1
    assert fleet.catalog.list_updates(spec.round_id) == []
    reply = send_update(fleet.session, fleet.signer("car-a"), spec.round_id, PAYLOAD, 8,
                        shards=shards(("log-1", 8)), label_quality=QUALITY)  # fmt: skip
    assert reply.duplicate is False
    assert [u.n_samples for u in fleet.catalog.list_updates(spec.round_id)] == [8]
    info = fleet.store.head(reply.object_key)
    assert info is not None
    assert (info.metadata["shards"], info.metadata["labelled-share"]) == ("1", "0.8")


def test_a_no_upload_vehicles_shards_cannot_be_checked_against_the_catalog_and_are_taken(
    fed: tuple[Fleet, RoundSpec],
) -> None:
    fleet, spec = fed
    fleet.catalog.set_vehicle_uploads("car-b", False)
    never_uploaded = shards(("kept-1", 5), ("kept-2", 3))
    reply = send_update(fleet.session, fleet.signer("car-b"), spec.round_id, PAYLOAD, 8,
                        shards=never_uploaded, label_quality=QUALITY)  # fmt: skip
    assert reply.duplicate is False
    assert [u.vehicle_id for u in fleet.catalog.list_updates(spec.round_id)] == ["car-b"]


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"shards": shards(("kept-1", 5), ("kept-2", 2))}, "sum to 7, not the n_pairs 8"),
        ({"shards": shards(("kept-1", 4), ("kept-1", 4))}, "more than once"),
        ({"label_quality": {**QUALITY, "flags": {"camera_blind": 9}}}, "above n_pairs 8"),
    ],
)
def test_shards_that_do_not_add_up_are_invalid_for_every_vehicle(
    fed: tuple[Fleet, RoundSpec], changes: dict[str, Any], match: str
) -> None:
    fleet, spec = fed
    fleet.catalog.set_vehicle_uploads("car-b", False)
    with pytest.raises(RemoteInvalidError, match=match):
        send_update(fleet.session, fleet.signer("car-b"), spec.round_id, PAYLOAD, 8, **changes)
    assert rejected(fleet, "invalid_request") == 1
    assert fleet.catalog.list_updates(spec.round_id) == []
