"""Every refusal the issue lists gets a clear error reply, and nothing unauthorised is stored."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from shared.catalog import LogState
from shared.protocol import (
    CommitRequest,
    Signer,
    UploadRef,
    chunk_fields,
    generate_keypair,
    sign_request,
)
from shared.store import quarantine_key
from shared.transport import (
    encode_json,
    ingest_chunk_key,
    ingest_commit_key,
    ingest_status_key,
    request,
)
from shared.transport.errors import RemoteInvalidError, RemoteRefusedError
from tests.ingest.client import Uploader, read_chunks, upload_ref
from tests.ingest.conftest import Fleet

CHUNK = 64 * 1024


@pytest.fixture(scope="module")
def chunk_data(good_log: Path) -> bytes:
    return good_log.read_bytes()[:CHUNK]


def staged_files(fleet: Fleet) -> list[Path]:
    root = fleet.settings.staging_dir
    return [p for p in root.rglob("data") if p.is_file() and p.stat().st_size > 0]


def nothing_stored(fleet: Fleet) -> bool:
    return not staged_files(fleet) and not list(fleet.store.list_keys())


def rejections(fleet: Fleet, kind: str, reason: str) -> float:
    return fleet.service.metrics.value("visc_ingest_rejections_total", kind=kind, reason=reason)


def send_raw(
    fleet: Fleet, key: str, payload: bytes, attachment: dict[str, Any] | bytes | None
) -> Any:
    return request(fleet.session, key, payload, attachment=attachment, timeout_s=10)


def signed_chunk(
    private: bytes, vehicle: str, key: str, ref: UploadRef, data: bytes, **fields: Any
) -> dict[str, Any]:
    return sign_request(
        private, key, data, vehicle=vehicle, now_ns=time.time_ns(),
        fields=chunk_fields(ref, data) | fields,
    )  # fmt: skip


@pytest.fixture
def ref(good_log: Path) -> UploadRef:
    return upload_ref(good_log, CHUNK)


def test_a_corrupted_chunk_is_refused_as_invalid_and_not_stored(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes
) -> None:
    key = ingest_chunk_key("car-a", "log-1", 0)
    auth = signed_chunk(fleet.keys["car-a"], "car-a", key, ref, chunk_data)
    corrupted = bytes([chunk_data[0] ^ 0xFF]) + chunk_data[1:]
    with pytest.raises(RemoteInvalidError, match="resend the chunk"):
        send_raw(fleet, key, corrupted, auth)
    assert nothing_stored(fleet)
    assert rejections(fleet, "chunk", "chunk_corrupt") == 1


@pytest.mark.parametrize("prefix_hash", [False, True])
def test_a_wrong_whole_log_hash_is_refused_at_commit_and_nothing_is_registered(
    make_fleet: Callable[..., Fleet], good_log: Path, prefix_hash: bool
) -> None:
    fleet = make_fleet(prefix_hash=prefix_hash)
    up = fleet.uploader("car-a")
    real = upload_ref(good_log, CHUNK)
    claimed = UploadRef(hashlib.sha256(b"another log").hexdigest(), real.log_size, CHUNK)
    for index, data in read_chunks(good_log, CHUNK):
        up.chunk("log-1", claimed, index, data)
    with pytest.raises(RemoteInvalidError, match="upload it again"):
        up.commit("log-1", claimed)
    assert fleet.catalog.get_log("car-a", "log-1") is None
    assert nothing_stored(fleet)  # the chunks that cannot make the claimed log are dropped
    assert up.status("log-1", claimed).state == "unknown"
    assert rejections(fleet, "commit", "log_hash") == 1


@pytest.mark.parametrize(
    ("name", "make", "code"),
    [
        ("truncated", lambda data: data[: len(data) // 2], "truncated"),
        ("cut_footer", lambda data: data[:-40], "truncated"),
        ("not_mcap", lambda data: b"this is not an MCAP file at all\n" * 2000, "not_mcap"),
    ],
)
def test_a_truncated_or_non_mcap_log_is_quarantined_with_its_reasons_and_never_queued(
    fleet: Fleet,
    good_log: Path,
    tmp_path: Path,
    name: str,
    make: Callable[[bytes], bytes],
    code: str,
) -> None:
    bad = tmp_path / f"{name}.mcap"
    bad.write_bytes(make(good_log.read_bytes()))
    reply = fleet.uploader("car-a").upload(name.replace("_", "-"), bad, CHUNK)
    log = name.replace("_", "-")
    assert reply.state == "quarantined"
    assert reply.object_key == quarantine_key("car-a", log)
    assert reply.reasons
    assert reply.reasons[0].startswith(f"{code}:")
    record = fleet.catalog.get_log("car-a", log)
    assert record is not None
    assert record.state == LogState.QUARANTINED
    assert list(record.reasons) == list(reply.reasons)
    assert fleet.store.get_bytes(reply.object_key) == bad.read_bytes()
    assert fleet.catalog.list_jobs() == []
    assert not list(fleet.store.list_keys("logs/"))
    status = fleet.uploader("car-a").status(log, upload_ref(bad, CHUNK))
    assert (status.state, status.reasons) == ("quarantined", reply.reasons)
    again = fleet.uploader("car-a").upload(log, bad, CHUNK)
    assert again.duplicate
    assert fleet.catalog.list_jobs() == []


def test_a_request_signed_with_another_key_is_refused(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes
) -> None:
    key = ingest_chunk_key("car-a", "log-1", 0)
    forged = signed_chunk(fleet.keys["car-b"], "car-a", key, ref, chunk_data)
    with pytest.raises(RemoteRefusedError, match="does not verify"):
        send_raw(fleet, key, chunk_data, forged)
    assert nothing_stored(fleet)
    assert rejections(fleet, "chunk", "signature") == 1


@pytest.mark.parametrize("attachment", ["fields only", "none", "not json"])
def test_an_unsigned_request_is_refused(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes, attachment: str
) -> None:
    key = ingest_chunk_key("car-a", "log-1", 0)
    sent: dict[str, Any] | bytes | None = {
        "fields only": chunk_fields(ref, chunk_data),
        "none": None,
        "not json": b"\xff{",
    }[attachment]
    with pytest.raises(RemoteRefusedError, match=r"not signed|version"):
        send_raw(fleet, key, chunk_data, sent)
    assert nothing_stored(fleet)


def test_a_replayed_request_is_refused(fleet: Fleet, ref: UploadRef, chunk_data: bytes) -> None:
    key = ingest_chunk_key("car-a", "log-1", 0)
    auth = signed_chunk(fleet.keys["car-a"], "car-a", key, ref, chunk_data)
    send_raw(fleet, key, chunk_data, auth)
    with pytest.raises(RemoteRefusedError, match="replayed"):
        send_raw(fleet, key, chunk_data, auth)
    status_key = ingest_status_key("car-a", "log-1")
    status = sign_request(
        fleet.keys["car-a"], status_key, b"", vehicle="car-a", now_ns=time.time_ns(),
        fields=ref.to_fields(),
    )  # fmt: skip
    send_raw(fleet, status_key, b"", status)
    with pytest.raises(RemoteRefusedError, match="replayed"):
        send_raw(fleet, status_key, b"", status)
    assert rejections(fleet, "status", "replay") == 1


def test_a_request_from_outside_the_replay_window_is_refused(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes
) -> None:
    key = ingest_chunk_key("car-a", "log-1", 0)
    stale = sign_request(
        fleet.keys["car-a"], key, chunk_data, vehicle="car-a", now_ns=10**18,
        fields=chunk_fields(ref, chunk_data),
    )  # fmt: skip
    with pytest.raises(RemoteRefusedError, match="replay window"):
        send_raw(fleet, key, chunk_data, stale)
    assert nothing_stored(fleet)


def test_an_unknown_or_disabled_vehicle_is_refused(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes
) -> None:
    private, _ = generate_keypair()
    stranger = Uploader(fleet.session, Signer("car-x", private))
    with pytest.raises(RemoteRefusedError, match="not registered"):
        stranger.chunk("log-1", ref, 0, chunk_data)
    fleet.catalog.set_vehicle_disabled("car-b", True)
    with pytest.raises(RemoteRefusedError, match="disabled"):
        fleet.uploader("car-b").chunk("log-1", ref, 0, chunk_data)
    assert nothing_stored(fleet)
    assert rejections(fleet, "chunk", "unknown_vehicle") == 2


def test_a_vehicle_cannot_write_under_another_vehicles_key_path(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes
) -> None:
    key = ingest_chunk_key("car-b", "log-1", 0)
    as_itself = signed_chunk(fleet.keys["car-a"], "car-a", key, ref, chunk_data)
    with pytest.raises(RemoteRefusedError, match="may not write under vehicle 'car-b'"):
        send_raw(fleet, key, chunk_data, as_itself)
    posing = signed_chunk(fleet.keys["car-a"], "car-b", key, ref, chunk_data)
    with pytest.raises(RemoteRefusedError, match="does not verify"):
        send_raw(fleet, key, chunk_data, posing)
    commit_key = ingest_commit_key("car-b", "log-1")
    payload = encode_json(CommitRequest(ref, ref.n_chunks).to_json())
    commit = sign_request(
        fleet.keys["car-a"], commit_key, payload, vehicle="car-a", now_ns=time.time_ns()
    )
    with pytest.raises(RemoteRefusedError, match="may not write"):
        send_raw(fleet, commit_key, payload, commit)
    assert nothing_stored(fleet)
    assert rejections(fleet, "chunk", "vehicle_mismatch") == 1


@pytest.mark.parametrize(
    "key",
    [
        "visc/v1/ingest/../car-a/chunk/0",
        "visc/v1/ingest/car-a/../chunk/0",
        "visc/v1/ingest/car-a/.hidden/chunk/0",
        "visc/v1/ingest/car-a/log-1/chunk/007",
        "visc/v1/ingest/car-a/a%2F..%2Fb/chunk/0",
    ],
)
def test_a_path_traversal_or_malformed_id_is_refused(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes, key: str
) -> None:
    auth = signed_chunk(fleet.keys["car-a"], "car-a", key, ref, chunk_data)
    with pytest.raises(RemoteInvalidError, match="invalid"):
        send_raw(fleet, key, chunk_data, auth)
    assert nothing_stored(fleet)
    assert not any(p.is_file() for p in fleet.settings.staging_dir.parent.rglob("chunk*"))


def test_oversize_chunks_and_logs_are_refused(make_fleet: Callable[..., Fleet]) -> None:
    fleet = make_fleet(max_chunk_bytes=4096, max_log_bytes=1 << 20)
    up = fleet.uploader("car-a")
    big = b"x" * 4097
    with pytest.raises(RemoteRefusedError, match="over the limit"):
        up.chunk("log-1", UploadRef(hashlib.sha256(big).hexdigest(), 4097, 4097), 0, big)
    small = b"x" * 100
    with pytest.raises(RemoteRefusedError, match="chunk_size 8192 is over"):
        up.chunk("log-1", UploadRef("ab" * 32, 100, 8192), 0, small)
    with pytest.raises(RemoteRefusedError, match="log_size"):
        up.chunk("log-1", UploadRef("ab" * 32, 2 << 20, 4096), 0, b"x" * 4096)
    with pytest.raises(RemoteRefusedError, match="log_size"):
        up.commit("log-1", UploadRef("ab" * 32, 2 << 20, 4096))
    assert nothing_stored(fleet)
    assert rejections(fleet, "chunk", "size_limit") == 3


def test_chunks_of_the_wrong_size_or_index_and_conflicting_chunks_are_refused(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes
) -> None:
    up = fleet.uploader("car-a")
    with pytest.raises(RemoteInvalidError, match="expected 65536"):
        up.chunk("log-1", ref, 0, chunk_data[:-1])
    with pytest.raises(RemoteInvalidError, match="outside"):
        up.chunk("log-1", ref, ref.n_chunks, chunk_data)
    up.chunk("log-1", ref, 0, chunk_data)
    other = bytes(reversed(chunk_data))
    with pytest.raises(RemoteRefusedError, match="another chunk"):
        up.chunk("log-1", ref, 0, other)
    assert len(staged_files(fleet)) == 1


def test_a_commit_before_every_chunk_arrived_is_refused_and_names_the_missing(
    fleet: Fleet, ref: UploadRef, chunk_data: bytes
) -> None:
    up = fleet.uploader("car-a")
    up.chunk("log-1", ref, 0, chunk_data)
    with pytest.raises(RemoteRefusedError, match=rf"{ref.n_chunks - 1} of {ref.n_chunks} chunks"):
        up.commit("log-1", ref)
    assert fleet.catalog.get_log("car-a", "log-1") is None


def test_a_committed_log_id_cannot_take_other_content(
    fleet: Fleet, good_log: Path, tmp_path: Path
) -> None:
    up = fleet.uploader("car-a")
    up.upload("log-1", good_log, CHUNK)
    other = tmp_path / "other.mcap"
    other.write_bytes(good_log.read_bytes()[:-1] + b"\x00")
    with pytest.raises(RemoteRefusedError, match="new log id"):
        up.upload("log-1", other, CHUNK)
