"""The no-upload fleet mode at ingest: every log request of such a vehicle is refused for good,
counted, and leaves nothing staged or stored; its federated updates are still taken."""

from __future__ import annotations

import functools
import hashlib
import time
from collections.abc import Callable
from pathlib import Path

import pytest

from shared.federated import dump_update
from shared.protocol import UploadRef, chunk_fields, sign_request
from shared.transport import ingest_chunk_key, request
from shared.transport.errors import RemoteRefusedError
from tests.ingest.client import read_chunks, upload_ref
from tests.ingest.conftest import Fleet
from tests.ingest.fed import (
    base_weights,
    install_base,
    open_round,
    send_update,
    shifted,
    wait_for_fed_queryable,
)

CHUNK = 64 * 1024


def refused_uploads_off(fleet: Fleet, kind: str) -> float:
    return fleet.service.metrics.value(
        "visc_ingest_rejections_total", kind=kind, reason="uploads_off"
    )


def staged_bytes(fleet: Fleet) -> int:
    root = fleet.settings.staging_dir
    return sum(p.stat().st_size for p in root.rglob("*") if p.is_file() and p.parent != root)


def log_objects(fleet: Fleet) -> list[str]:
    return [k for k in fleet.store.list_keys() if not k.startswith("fed/")]


def refused(call: Callable[[], object]) -> RemoteRefusedError:
    with pytest.raises(RemoteRefusedError, match="no-upload fleet mode") as caught:
        call()
    assert caught.value.retryable is False  # the vehicle is told not to send it again
    return caught.value


def test_status_chunks_and_commit_of_a_no_upload_vehicle_are_refused_and_nothing_is_kept(
    fleet: Fleet, good_log: Path
) -> None:
    fleet.catalog.set_vehicle_uploads("car-a", False)
    uploader = fleet.uploader("car-a")
    ref = upload_ref(good_log, CHUNK)
    refused(lambda: uploader.status("log-1", ref))
    chunks = list(read_chunks(good_log, CHUNK))
    for index, data in chunks:
        refused(functools.partial(uploader.chunk, "log-1", ref, index, data))
    refused(lambda: uploader.commit("log-1", ref))
    assert refused_uploads_off(fleet, "status") == 1
    assert refused_uploads_off(fleet, "chunk") == len(chunks)
    assert refused_uploads_off(fleet, "commit") == 1
    assert fleet.service.metrics.value("visc_ingest_chunk_bytes_total") == 0
    assert fleet.service.metrics.value("visc_ingest_chunks_total", result="stored") == 0
    assert staged_bytes(fleet) == 0
    assert log_objects(fleet) == []
    assert fleet.catalog.get_log("car-a", "log-1") is None
    # The other vehicle, whose uploads are on, uploads as before on the same service.
    assert fleet.uploader("car-b").upload("log-1", good_log, CHUNK).state == "committed"
    assert fleet.catalog.get_log("car-b", "log-1") is not None


def test_switching_uploads_off_mid_upload_drops_what_was_staged_and_on_again_uploads(
    fleet: Fleet, good_log: Path
) -> None:
    uploader = fleet.uploader("car-a")
    ref: UploadRef = upload_ref(good_log, CHUNK)
    first = next(iter(read_chunks(good_log, CHUNK)))
    assert uploader.chunk("log-1", ref, *first).stored
    assert staged_bytes(fleet) > 0
    fleet.catalog.set_vehicle_uploads("car-a", False)
    refused(lambda: uploader.chunk("log-1", ref, *first))
    assert staged_bytes(fleet) == 0  # what it staged before the switch is gone
    refused(lambda: uploader.upload("log-1", good_log, CHUNK))
    assert log_objects(fleet) == []
    fleet.catalog.set_vehicle_uploads("car-a", True)
    assert uploader.upload("log-1", good_log, CHUNK).state == "committed"


def test_a_no_upload_vehicles_federated_update_is_still_taken(
    make_fleet: Callable[..., Fleet],
) -> None:
    fleet = make_fleet()
    wait_for_fed_queryable(fleet.session)
    base = base_weights()
    spec = open_round(fleet.catalog, install_base(fleet.store, fleet.catalog, base))
    fleet.catalog.set_vehicle_uploads("car-a", False)
    reply = send_update(fleet.session, fleet.signer("car-a"), spec.round_id,
                        dump_update(shifted(base, 0.01)))  # fmt: skip
    assert reply.duplicate is False
    assert [u.vehicle_id for u in fleet.catalog.list_updates(spec.round_id)] == ["car-a"]


def test_the_refusal_comes_before_the_chunk_is_hashed_or_checked(
    fleet: Fleet, good_log: Path
) -> None:
    """A corrupted chunk of the wrong size is refused as uploads_off, not chunk_corrupt: the
    bytes are never looked at."""
    fleet.catalog.set_vehicle_uploads("car-a", False)
    ref = upload_ref(good_log, CHUNK)
    _, data = next(iter(read_chunks(good_log, CHUNK)))
    garbled = bytes(b ^ 0xFF for b in data[:1000])  # neither its hash nor its size
    claimed = hashlib.sha256(data).hexdigest()
    key = ingest_chunk_key("car-a", "log-1", 0)
    auth = sign_request(
        fleet.keys["car-a"], key, garbled, vehicle="car-a", now_ns=time.time_ns(),
        fields=chunk_fields(ref, data, claimed), payload_sha256=claimed,
    )  # fmt: skip
    refused(functools.partial(request, fleet.session, key, garbled, attachment=auth, timeout_s=20))
    assert refused_uploads_off(fleet, "chunk") == 1
    assert (
        fleet.service.metrics.value(
            "visc_ingest_rejections_total", kind="chunk", reason="chunk_corrupt"
        )
        == 0
    )
    assert staged_bytes(fleet) == 0
