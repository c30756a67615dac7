"""S3 backend specifics, against the moto server: errors an operator sees, requests on the wire."""

from __future__ import annotations

import hashlib
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from shared.config import MiB, StoreSettings
from shared.errors import ConfigError, UnavailableError
from shared.store import (
    BucketNotFoundError,
    ChecksumMismatchError,
    CorruptObjectError,
    ObjectExistsError,
    S3Credentials,
    S3Store,
    StoreUnavailableError,
    open_store,
)
from tests.servers.s3 import S3Server, free_port, running_s3_server
from tests.shared.store.support import pattern, run_race

pytestmark = pytest.mark.s3

MakeSettings = Callable[..., StoreSettings]


@pytest.fixture
def s3(s3_settings: MakeSettings) -> S3Store:
    store = open_store(s3_settings())
    assert isinstance(store, S3Store)
    return store


def wire_headers(store: S3Store) -> list[tuple[str, dict[str, str]]]:
    """Record (operation, headers) of every request the store sends from now on."""
    sent: list[tuple[str, dict[str, str]]] = []

    def record(request: Any, event_name: str, **_: Any) -> None:
        operation = event_name.rsplit(".", 1)[-1]  # before-send.s3.PutObject
        headers = {
            k: v.decode() if isinstance(v, bytes) else str(v) for k, v in request.headers.items()
        }
        sent.append((operation, headers))

    store.client.meta.events.register("before-send.s3", record)
    return sent


def test_an_unreachable_endpoint_raises_store_unavailable_naming_url_and_bucket() -> None:
    url = f"http://127.0.0.1:{free_port()}"  # nothing listens there
    settings = StoreSettings(
        backend="s3", s3_endpoint=url, s3_bucket="fleet-logs", s3_access_key="a",
        s3_secret_key="b", connect_timeout_s=0.5, max_attempts=1,
    )  # fmt: skip
    with pytest.raises(StoreUnavailableError) as caught:
        open_store(settings)
    assert url in str(caught.value)
    assert "fleet-logs" in str(caught.value)
    assert isinstance(caught.value, UnavailableError)
    assert caught.value.exit_code == 5
    store = open_store(settings, check=False)
    with pytest.raises(StoreUnavailableError, match=url):
        store.put_bytes("k", b"x")
    with pytest.raises(StoreUnavailableError, match=url):
        store.head("k")


def test_a_missing_bucket_tells_the_operator_how_to_fix_it(s3_server: S3Server) -> None:
    bucket = f"missing-{uuid.uuid4().hex[:12]}"
    settings = s3_server.settings(bucket, s3_create_bucket=False)
    with pytest.raises(BucketNotFoundError) as caught:
        open_store(settings)
    message = str(caught.value)
    assert bucket in message
    assert s3_server.url in message
    assert "create it" in message
    assert "s3_create_bucket" in message
    store = open_store(settings, check=False)
    with pytest.raises(BucketNotFoundError, match="s3_create_bucket"):
        store.put_bytes("k", b"x")
    with pytest.raises(BucketNotFoundError):
        store.put_bytes("big", b"x" * (9 * MiB))  # the multipart path too


def test_create_bucket_makes_a_missing_bucket_once(s3_server: S3Server) -> None:
    settings = s3_server.settings(f"made-{uuid.uuid4().hex[:12]}", s3_create_bucket=True)
    store = open_store(settings)
    store.check()  # a second time: already there, fine
    store.put_bytes("k", b"x")
    assert open_store(settings).get_bytes("k") == b"x"


def test_large_objects_go_up_as_multipart_and_small_ones_as_one_put(s3: S3Store) -> None:
    s3.put_bytes("big", b"\1" * (12 * MiB))
    s3.put_bytes("small", b"\1" * 1000)
    assert s3.client.head_object(Bucket=s3.bucket, Key="big")["ETag"].endswith('-3"')
    assert "-" not in s3.client.head_object(Bucket=s3.bucket, Key="small")["ETag"]


def test_uploads_carry_the_sha256_as_metadata_and_as_s3_checksums(s3: S3Store) -> None:
    sent = wire_headers(s3)
    data = b"\2" * (6 * MiB)
    s3.put_bytes("small", b"abc")
    s3.put_bytes("big", data)
    by_operation: dict[str, list[dict[str, str]]] = {}
    for operation, headers in sent:
        by_operation.setdefault(operation, []).append(headers)
    put = by_operation["PutObject"][0]
    assert put["x-amz-meta-sha256"] == hashlib.sha256(b"abc").hexdigest()
    assert "x-amz-checksum-sha256" in put
    assert put["If-None-Match"] == "*"
    assert by_operation["CreateMultipartUpload"][0]["x-amz-meta-sha256"] == (
        hashlib.sha256(data).hexdigest()
    )
    assert all("x-amz-checksum-sha256" in h for h in by_operation["UploadPart"])
    assert by_operation["CompleteMultipartUpload"][0]["If-None-Match"] == "*"


def test_without_conditional_writes_the_store_looks_before_it_writes(
    s3_settings: MakeSettings,
) -> None:
    settings = s3_settings()
    store = S3Store(
        settings.s3_bucket, settings.s3_endpoint, credentials=S3Credentials("a", "b"),
        create_bucket=True, conditional_writes=False, multipart_threshold=5 * MiB,
        part_size=5 * MiB,
    )  # fmt: skip
    store.check()
    sent = wire_headers(store)
    store.put_bytes("k", b"first")
    store.put_bytes("big", b"\3" * (6 * MiB))
    assert store.put_bytes("k", b"first").sha256 == hashlib.sha256(b"first").hexdigest()
    with pytest.raises(ObjectExistsError):
        store.put_bytes("k", b"second")
    with pytest.raises(ObjectExistsError):
        store.put_bytes("big", b"\4" * (6 * MiB))
    with pytest.raises(ObjectExistsError):
        store.copy("big", "k")
    assert store.copy("k", "k2").sha256 == hashlib.sha256(b"first").hexdigest()
    assert all("If-None-Match" not in headers for _, headers in sent)
    assert store.get_bytes("k") == b"first"
    assert store.incomplete_uploads() == ()


def test_racing_multipart_writers_leave_one_whole_object_and_no_uploads(
    s3: S3Store, s3_settings: MakeSettings
) -> None:
    """Four multipart uploads of one key, completed at the same moment.

    AWS S3 completes conditionally and atomically, so exactly one wins. moto 5.2 checks
    ``If-None-Match`` and then completes in a second step without a lock, so there several
    writers may be told they won; what must hold anyway is asserted: one whole content stored,
    every writer told it stored or was refused, and no upload left behind.
    """
    payloads = [pattern(6 * MiB, seed=i) for i in range(4)]
    outcomes = run_race(s3_settings(), "race/large.bin", payloads)
    winners = [digest for outcome, digest in outcomes if outcome == "stored"]
    assert 1 <= len(winners) <= len(payloads)
    stored = s3.get_bytes("race/large.bin")  # verified against its recorded sha256
    assert stored in payloads
    assert hashlib.sha256(stored).hexdigest() in winners
    assert s3.incomplete_uploads() == ()


def test_an_object_without_sha256_metadata_is_reported_as_corrupt(s3: S3Store) -> None:
    s3.client.put_object(Bucket=s3.bucket, Key="foreign/obj", Body=b"not ours")
    with pytest.raises(CorruptObjectError, match="foreign/obj"):
        s3.head("foreign/obj")


def test_keys_this_store_cannot_write_are_left_out_of_listings(s3: S3Store) -> None:
    s3.client.put_object(Bucket=s3.bucket, Key="bad key/with space", Body=b"x")
    s3.put_bytes("good/key", b"x")
    assert list(s3.list_keys()) == ["good/key"]


def test_sweep_aborts_abandoned_multipart_uploads(s3: S3Store) -> None:
    s3.client.create_multipart_upload(Bucket=s3.bucket, Key="abandoned")
    assert [key for key, _ in s3.incomplete_uploads()] == ["abandoned"]
    assert s3.sweep(older_than_s=0) == 1
    assert s3.incomplete_uploads() == ()


def test_credentials_keep_the_secret_out_of_repr() -> None:
    credentials = S3Credentials("AKIA-visible", "very-secret", "token-secret")
    assert "AKIA-visible" in repr(credentials)
    assert "secret" not in repr(credentials).replace("secret_key", "")


def test_a_part_size_below_the_s3_minimum_is_a_config_error() -> None:
    with pytest.raises(ConfigError, match="part size"):
        S3Store("b", "http://127.0.0.1:1", part_size=MiB)


def test_the_test_server_answers_http_and_stops_its_process(tmp_path: Path) -> None:
    with running_s3_server(tmp_path) as server:
        store = open_store(server.settings("helper-check"))
        store.put_bytes("k", b"up")
        assert server.process.poll() is None
    assert server.process.poll() is not None


def test_a_verified_sha256_does_not_spare_s3_its_checksum(s3: S3Store, tmp_path: Path) -> None:
    source = tmp_path / "staged.bin"
    source.write_bytes(b"payload")
    claimed = hashlib.sha256(b"something else").hexdigest()
    with pytest.raises(ChecksumMismatchError):  # S3 copies the file and hashes what it sends
        s3.put_file("logs/a.mcap", source, take=True, verified_sha256=claimed)
    assert s3.head("logs/a.mcap") is None
    sha = hashlib.sha256(b"payload").hexdigest()
    assert s3.put_file("logs/a.mcap", source, take=True, verified_sha256=sha).sha256 == sha
    assert s3.get_bytes("logs/a.mcap") == b"payload"
