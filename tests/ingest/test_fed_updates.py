"""The federated update queryable on a real router, store and catalog: what it accepts, keeps
once, and every refusal (bad bytes, bad tensors, bad round, bad vehicle, replays, conflicts)."""

from __future__ import annotations

import hashlib
import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from shared.federated import FedUpdateReply, RoundSpec, dump_update
from shared.protocol import Signer, generate_keypair, sign_request
from shared.store import fed_key
from shared.transport import request
from shared.transport.errors import RemoteInvalidError, RemoteRefusedError
from shared.transport.keys import fed_update_key
from tests.ingest.conftest import Fleet
from tests.ingest.fed import (
    base_weights,
    install_base,
    open_round,
    send_update,
    shifted,
    update_fields,
    wait_for_fed_queryable,
)

N_PARAMS = 8 * 5 + 8 + 3 * 8


@pytest.fixture
def fed_fleet(make_fleet: Callable[..., Fleet]) -> Callable[..., tuple[Fleet, RoundSpec]]:
    def make(catalog_url: str | None = None, **ingest: Any) -> tuple[Fleet, RoundSpec]:
        fleet = make_fleet(catalog_url=catalog_url, **ingest)
        wait_for_fed_queryable(fleet.session)
        digest = install_base(fleet.store, fleet.catalog, base_weights())
        return fleet, open_round(fleet.catalog, digest)

    return make


@pytest.fixture
def fed(fed_fleet: Callable[..., tuple[Fleet, RoundSpec]]) -> tuple[Fleet, RoundSpec]:
    return fed_fleet()


def signer(fleet: Fleet, vehicle: str = "car-a") -> Signer:
    return fleet.signer(vehicle)  # every reply is checked against the ingest's reply key


def nothing_kept(fleet: Fleet, round_id: str = "r1") -> bool:
    return not list(fleet.store.list_keys("fed/")) and not fleet.catalog.list_updates(round_id)


def rejections(fleet: Fleet, reason: str) -> float:
    return fleet.service.metrics.value(
        "visc_ingest_rejections_total", kind="fed_update", reason=reason
    )


def raw_update(fleet: Fleet, vehicle: str, round_id: str, payload: bytes, **fields: Any) -> Any:
    """Send a request signed by ``vehicle`` whose fields the test chooses."""
    key = fed_update_key(vehicle, round_id)
    chosen = update_fields(round_id, payload, **fields)
    auth = sign_request(
        fleet.keys[vehicle], key, payload, vehicle=vehicle, now_ns=time.time_ns(),
        fields=chosen, payload_sha256=chosen["sha256"],
    )  # fmt: skip
    return request(fleet.session, key, payload, attachment=auth, timeout_s=20)


def accepted_then_duplicate(fleet: Fleet, spec: RoundSpec) -> None:
    payload = dump_update(shifted(base_weights(), 0.1))
    reply = send_update(fleet.session, signer(fleet), spec.round_id, payload, n_pairs=12)
    digest = hashlib.sha256(payload).hexdigest()
    assert reply == FedUpdateReply(
        "r1", "car-a", digest, "fed/r1/car-a.safetensors", False, reply.delta_norm
    )
    assert math.isclose(reply.delta_norm, 0.1 * math.sqrt(N_PARAMS), rel_tol=1e-5)
    assert fleet.store.get_bytes(fed_key("r1", "car-a")) == payload
    info = fleet.store.head(fed_key("r1", "car-a"))
    assert info is not None
    assert (info.metadata["n-pairs"], info.metadata["loss-after"]) == ("12", "0.5")
    [held] = fleet.catalog.list_updates("r1")
    assert (held.vehicle_id, held.sha256, held.n_samples) == ("car-a", digest, 12)
    again = send_update(fleet.session, signer(fleet), spec.round_id, payload, n_pairs=12)
    assert again.duplicate
    assert again.object_key == reply.object_key
    assert len(fleet.catalog.list_updates("r1")) == 1


def test_an_update_is_checked_stored_once_and_registered(fed: tuple[Fleet, RoundSpec]) -> None:
    accepted_then_duplicate(*fed)


@pytest.mark.postgres
def test_an_update_is_stored_and_registered_with_a_postgresql_catalog(
    fed_fleet: Callable[..., tuple[Fleet, RoundSpec]], postgres_url: str
) -> None:
    accepted_then_duplicate(*fed_fleet(catalog_url=postgres_url))


def test_another_update_from_the_same_vehicle_is_refused(fed: tuple[Fleet, RoundSpec]) -> None:
    fleet, spec = fed
    first = dump_update(shifted(base_weights(), 0.1))
    send_update(fleet.session, signer(fleet), spec.round_id, first)
    with pytest.raises(RemoteRefusedError, match="one update per vehicle"):
        send_update(fleet.session, signer(fleet), spec.round_id, dump_update(base_weights()))
    assert fleet.store.get_bytes(fed_key("r1", "car-a")) == first
    assert rejections(fleet, "conflict") == 1


def test_two_vehicles_each_send_one(fed: tuple[Fleet, RoundSpec]) -> None:
    fleet, _ = fed
    for vehicle, by in (("car-a", 0.1), ("car-b", -0.2)):
        send_update(
            fleet.session, signer(fleet, vehicle), "r1", dump_update(shifted(base_weights(), by))
        )
    assert [u.vehicle_id for u in fleet.catalog.list_updates("r1")] == ["car-a", "car-b"]


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"not safetensors at all", "not a valid safetensors"),
        (dump_update(base_weights())[:-7], "not a valid safetensors"),
        (
            dump_update({**base_weights(), "enc.bias": np.zeros(9, np.float32)}),
            "'enc.bias' has shape",
        ),
        (dump_update({**base_weights(), "enc.bias": np.zeros(8, np.float64)}), "dtype float64"),
        (dump_update({"enc.weight": base_weights()["enc.weight"]}), "missing"),
        (dump_update(shifted(base_weights(), 5.0)), "over the round's max_delta_norm"),
        (dump_update({**base_weights(), "enc.bias": np.full(8, np.nan, np.float32)}), "NaN"),
    ],
    ids=["garbage", "truncated", "shape", "dtype", "names", "delta", "nan"],
)
def test_bad_weights_are_refused_as_invalid_and_not_kept(
    fed: tuple[Fleet, RoundSpec], payload: bytes, match: str
) -> None:
    fleet, spec = fed
    with pytest.raises(RemoteInvalidError, match=match):
        send_update(fleet.session, signer(fleet), spec.round_id, payload)
    assert nothing_kept(fleet)


def test_an_oversize_update_is_refused(fed_fleet: Callable[..., tuple[Fleet, RoundSpec]]) -> None:
    fleet, spec = fed_fleet(fed_max_update_bytes=400)
    payload = dump_update(shifted(base_weights(), 0.1))
    assert len(payload) > 400
    with pytest.raises(RemoteRefusedError, match="over the limit of 400"):
        send_update(fleet.session, signer(fleet), spec.round_id, payload)
    assert nothing_kept(fleet)


def test_bytes_that_are_not_the_claimed_sha256_or_size_are_refused(
    fed: tuple[Fleet, RoundSpec],
) -> None:
    fleet, _ = fed
    payload = dump_update(shifted(base_weights(), 0.1))
    with pytest.raises(RemoteInvalidError, match="send it again"):
        raw_update(fleet, "car-a", "r1", payload, sha256="ab" * 32)
    with pytest.raises(RemoteInvalidError, match="bytes were sent"):
        raw_update(fleet, "car-a", "r1", payload, size=len(payload) + 1)
    with pytest.raises(RemoteInvalidError, match="not the key's round"):
        raw_update(fleet, "car-a", "r1", payload, round="r2")
    with pytest.raises(RemoteInvalidError, match="n_pairs"):
        raw_update(fleet, "car-a", "r1", payload, n_pairs=0)
    assert nothing_kept(fleet)


def test_too_few_training_pairs_are_refused(fed: tuple[Fleet, RoundSpec]) -> None:
    fleet, spec = fed
    payload = dump_update(shifted(base_weights(), 0.1))
    with pytest.raises(RemoteRefusedError, match="at least 4"):
        send_update(fleet.session, signer(fleet), spec.round_id, payload, n_pairs=3)
    assert nothing_kept(fleet)
    assert rejections(fleet, "too_few_pairs") == 1


def test_a_pair_count_over_the_rounds_max_pairs_is_refused(fed: tuple[Fleet, RoundSpec]) -> None:
    fleet, spec = fed
    assert spec.max_pairs == 256
    payload = dump_update(shifted(base_weights(), 0.1))
    with pytest.raises(RemoteRefusedError, match=r"claims 257 .* at most 256"):
        send_update(fleet.session, signer(fleet), spec.round_id, payload, n_pairs=257)
    assert nothing_kept(fleet)
    assert rejections(fleet, "too_many_pairs") == 1
    assert send_update(fleet.session, signer(fleet), spec.round_id, payload, n_pairs=256)
    assert [u.n_samples for u in fleet.catalog.list_updates(spec.round_id)] == [256]


def test_unknown_closed_and_expired_rounds_are_refused(fed: tuple[Fleet, RoundSpec]) -> None:
    fleet, spec = fed
    payload = dump_update(shifted(base_weights(), 0.1))
    with pytest.raises(RemoteRefusedError, match="no federated round r9"):
        send_update(fleet.session, signer(fleet), "r9", payload)
    fleet.catalog.close_round("r1", {"outcome": "abandoned"})
    with pytest.raises(RemoteRefusedError, match="r1 is closed"):
        send_update(fleet.session, signer(fleet), "r1", payload)
    open_round(fleet.catalog, spec.base_sha256, "r-old", now_s=time.time() - 1000)
    with pytest.raises(RemoteRefusedError, match="closed at"):
        send_update(fleet.session, signer(fleet), "r-old", payload)
    fleet.catalog.close_round("r-old")  # one open round per model
    fleet.catalog.open_round("radar-flow", "v1", "r-nospec")
    with pytest.raises(RemoteRefusedError, match="no round spec"):
        send_update(fleet.session, signer(fleet), "r-nospec", payload)
    for rid in ("r1", "r-old", "r-nospec"):
        assert nothing_kept(fleet, rid)


def test_unknown_vehicles_other_key_paths_and_forged_signatures_are_refused(
    fed: tuple[Fleet, RoundSpec],
) -> None:
    fleet, _ = fed
    payload = dump_update(shifted(base_weights(), 0.1))
    with pytest.raises(RemoteRefusedError, match="not registered"):
        send_update(fleet.session, Signer("car-z", generate_keypair()[0]), "r1", payload)
    fleet.catalog.set_vehicle_disabled("car-b", True)
    with pytest.raises(RemoteRefusedError, match="disabled"):
        send_update(fleet.session, signer(fleet, "car-b"), "r1", payload)
    forged = Signer("car-a", generate_keypair()[0])
    with pytest.raises(RemoteRefusedError, match="does not verify"):
        send_update(fleet.session, forged, "r1", payload)
    key = fed_update_key("car-a", "r1")
    as_b = sign_request(
        fleet.keys["car-b"], key, payload, vehicle="car-b", now_ns=time.time_ns(),
        fields=update_fields("r1", payload),
    )  # fmt: skip
    with pytest.raises(RemoteRefusedError, match="may not write under vehicle 'car-a'"):
        request(fleet.session, key, payload, attachment=as_b, timeout_s=20)
    with pytest.raises(RemoteRefusedError, match="not signed"):
        request(fleet.session, key, payload, attachment=None, timeout_s=20)
    assert nothing_kept(fleet)


def test_a_replayed_update_request_is_refused(fed: tuple[Fleet, RoundSpec]) -> None:
    fleet, _ = fed
    payload = dump_update(shifted(base_weights(), 0.1))
    key = fed_update_key("car-a", "r1")
    auth = sign_request(
        fleet.keys["car-a"], key, payload, vehicle="car-a", now_ns=time.time_ns(),
        fields=update_fields("r1", payload),
    )  # fmt: skip
    request(fleet.session, key, payload, attachment=auth, timeout_s=20)
    with pytest.raises(RemoteRefusedError, match="replayed"):
        request(fleet.session, key, payload, attachment=auth, timeout_s=20)
    assert rejections(fleet, "replay") == 1
    assert len(fleet.catalog.list_updates("r1")) == 1


def test_base_weights_that_are_not_the_specs_make_ingest_unavailable_not_accepting(
    fed: tuple[Fleet, RoundSpec],
) -> None:
    fleet, _ = fed
    fleet.catalog.close_round("r1")  # one open round per model
    open_round(fleet.catalog, "cd" * 32, "r-badbase")
    with pytest.raises(Exception, match="not the round spec's base_sha256"):
        send_update(fleet.session, signer(fleet), "r-badbase", dump_update(base_weights()))
    assert nothing_kept(fleet, "r-badbase")


def test_a_held_update_sent_again_after_the_round_closed_is_a_duplicate(
    fed: tuple[Fleet, RoundSpec],
) -> None:
    fleet, spec = fed
    payload = dump_update(shifted(base_weights(), 0.1))
    send_update(fleet.session, signer(fleet), spec.round_id, payload)
    fleet.catalog.aggregate_round("r1")
    again = send_update(fleet.session, signer(fleet), spec.round_id, payload)
    assert again.duplicate
    with pytest.raises(RemoteRefusedError, match="one update per vehicle"):
        send_update(fleet.session, signer(fleet), spec.round_id, dump_update(base_weights()))
    with pytest.raises(RemoteRefusedError, match="r1 is aggregated"):
        send_update(fleet.session, signer(fleet, "car-b"), spec.round_id, payload)
    assert len(fleet.catalog.list_updates("r1")) == 1
