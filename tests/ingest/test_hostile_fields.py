"""Hostile JSON and integers in requests are refused as ``invalid``, never ``internal``.

Each case is sent by a registered vehicle, correctly signed where a signature can be made, so it
reaches past authentication to the code that parses and computes with the fields. The service
must answer ``invalid`` (an InvalidInputError on its side), store nothing, count no internal
error and log no traceback.
"""

from __future__ import annotations

import hashlib
import logging
import time
from pathlib import Path
from typing import Any

import pytest

from shared.protocol import CommitRequest, UploadRef, chunk_fields, sign_request
from shared.transport import (
    encode_json,
    ingest_chunk_key,
    ingest_commit_key,
    ingest_status_key,
    request,
)
from shared.transport.errors import RemoteInvalidError
from tests.ingest.conftest import Fleet

CHUNK = 4096
DATA = b"v" * CHUNK
REF = UploadRef(hashlib.sha256(DATA).hexdigest(), CHUNK, CHUNK)
COMMIT = encode_json(CommitRequest(REF, REF.n_chunks).to_json())
IDS = ["size 0", "size -4096", "size 2^62", "log -1", "log 2^62", "2^30 chunks", "index 1", "top"]


def internal_errors(fleet: Fleet) -> float:
    metrics = fleet.service.metrics
    return sum(
        metrics.value("visc_ingest_rejections_total", kind=kind, reason="internal")
        for kind in ("chunk", "status", "commit")
    )


def assert_clean(fleet: Fleet, caplog: pytest.LogCaptureFixture) -> None:
    assert internal_errors(fleet) == 0
    assert [r.getMessage() for r in caplog.records if r.exc_info] == []
    staged = [p for p in fleet.settings.staging_dir.rglob("data") if p.is_file()]
    assert staged == []
    assert list(fleet.store.list_keys()) == []


def signed(fleet: Fleet, key: str, payload: bytes, fields: dict[str, Any]) -> dict[str, Any]:
    return sign_request(
        fleet.keys["car-a"], key, payload, vehicle="car-a", now_ns=time.time_ns(), fields=fields
    )


def send(fleet: Fleet, key: str, payload: bytes, attachment: dict[str, Any] | bytes) -> Any:
    return request(fleet.session, key, payload, attachment=attachment, timeout_s=10)


@pytest.fixture(autouse=True)
def _capture(caplog: pytest.LogCaptureFixture) -> None:
    caplog.set_level(logging.INFO)


def test_a_50k_level_attachment_is_invalid(fleet: Fleet, caplog: pytest.LogCaptureFixture) -> None:
    key = ingest_chunk_key("car-a", "log-1", 0)
    for attachment in (b"[" * 50_000 + b"]" * 50_000, b"[" * 20_000 + b"]" * 20_000):
        with pytest.raises(RemoteInvalidError, match="attachment"):
            send(fleet, key, DATA, attachment)
    assert_clean(fleet, caplog)


@pytest.mark.parametrize("kind", ["chunk", "status", "commit"])
@pytest.mark.parametrize(
    "field", ["log_size", "chunk_size", "ts_ns"], ids=["log_size", "chunk_size", "ts_ns"]
)
def test_an_integer_of_400_digits_is_invalid(
    fleet: Fleet, caplog: pytest.LogCaptureFixture, kind: str, field: str
) -> None:
    key, payload = {
        "chunk": (ingest_chunk_key("car-a", "log-1", 0), DATA),
        "status": (ingest_status_key("car-a", "log-1"), b""),
        "commit": (
            ingest_commit_key("car-a", "log-1"),
            encode_json(CommitRequest(REF, REF.n_chunks).to_json()),
        ),
    }[kind]
    fields = chunk_fields(REF, DATA) if kind == "chunk" else REF.to_fields()
    if field == "ts_ns":
        auth = signed(fleet, key, payload, fields) | {"ts_ns": 10**400}
    else:
        auth = signed(fleet, key, payload, fields | {field: 10**400})
    with pytest.raises(RemoteInvalidError, match="digits"):
        send(fleet, key, payload, auth)
    assert_clean(fleet, caplog)


@pytest.mark.parametrize(
    "payload",
    [
        b'{"v": 1, "metadata": ' + b"[" * 50_000 + b"]" * 50_000 + b"}",
        COMMIT[:-1] + b',"n":1' + b"0" * 400 + b"}",
    ],
    ids=["50k levels", "10**400"],
)
def test_a_hostile_commit_payload_is_invalid(
    fleet: Fleet, caplog: pytest.LogCaptureFixture, payload: bytes
) -> None:
    key = ingest_commit_key("car-a", "log-1")
    with pytest.raises(RemoteInvalidError, match="commit"):
        send(fleet, key, payload, signed(fleet, key, payload, REF.to_fields()))
    assert_clean(fleet, caplog)


@pytest.mark.parametrize(
    ("fields", "index", "said"),
    [
        ({"chunk_size": 0}, 0, "chunk_size"),
        ({"chunk_size": -4096}, 0, "chunk_size"),
        ({"chunk_size": 2**62}, 0, "chunk_size"),
        ({"log_size": -1}, 0, "log_size"),
        ({"log_size": 2**62}, 0, "log_size"),
        ({"log_size": 2**30, "chunk_size": 1}, 0, "chunks"),
        ({}, 1, "outside"),
        ({}, 10**9 - 1, "outside"),
    ],
    ids=IDS,
)
def test_an_out_of_range_chunk_size_log_size_or_index_is_invalid(
    fleet: Fleet,
    caplog: pytest.LogCaptureFixture,
    fields: dict[str, int],
    index: int,
    said: str,
) -> None:
    key = ingest_chunk_key("car-a", "log-1", index)
    with pytest.raises(RemoteInvalidError, match=said):
        send(fleet, key, DATA, signed(fleet, key, DATA, chunk_fields(REF, DATA) | fields))
    assert_clean(fleet, caplog)


@pytest.mark.parametrize("index", ["-1", "1" + "0" * 400])
def test_a_negative_or_huge_index_in_the_key_is_invalid(
    fleet: Fleet, caplog: pytest.LogCaptureFixture, index: str
) -> None:
    key = f"visc/v1/ingest/car-a/log-1/chunk/{index}"
    with pytest.raises(RemoteInvalidError, match="index"):
        send(fleet, key, DATA, signed(fleet, key, DATA, chunk_fields(REF, DATA)))
    assert_clean(fleet, caplog)


def test_a_status_request_for_a_huge_log_is_answered_without_overflow(
    fleet: Fleet, good_log: Path
) -> None:
    # The largest log the protocol can describe, in 1-byte chunks: counted exactly in integers.
    up = fleet.uploader("car-a")
    status = up.status("log-1", UploadRef(REF.log_sha256, 2**20, 1))
    assert (status.state, status.n_chunks) == ("unknown", 2**20)
