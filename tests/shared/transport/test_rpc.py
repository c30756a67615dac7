"""Request/reply over a real router on loopback: two client sessions, a queryable, a requester."""

from __future__ import annotations

import contextlib
import os
import threading
import time
import uuid
from collections.abc import Iterator
from typing import Any

import pytest
import zenoh

from shared.bounded_json import JsonLimitError
from shared.errors import (
    ConfigError,
    GateError,
    InvalidInputError,
    NotFoundError,
    RefusedError,
    UnavailableError,
    VISCError,
)
from shared.retry import RetryPolicy
from shared.transport.errors import (
    RemoteError,
    RemoteGateError,
    RemoteInvalidError,
    RemoteNotFoundError,
    RemoteRefusedError,
    RemoteUnavailableError,
    RequestTimeoutError,
)
from shared.transport.messages import JSON_ENCODING, decode_attachment, decode_json, encode_json
from shared.transport.rpc import (
    Handler,
    Reply,
    Service,
    request,
    serve,
    wait_until_served,
)
from tests.waiting import wait_until

MiB = 1 << 20
FAST = RetryPolicy(initial_s=0.01, multiplier=2.0, max_delay_s=0.05, jitter=0.0, max_time_s=30.0)


@pytest.fixture
def key() -> str:
    """A key of this test's own, so tests sharing the router never see each other's queries."""
    return f"test/rpc/{uuid.uuid4().hex}"


class Sleeps:
    """An injected sleep that records the delays and does not wait."""

    def __init__(self) -> None:
        self.delays: list[float] = []

    def __call__(self, seconds: float) -> None:
        self.delays.append(seconds)


def echo(key: str, payload: bytes, attachment: bytes | None) -> bytes:
    return payload[::-1] + (attachment or b"")


@contextlib.contextmanager
def serving(
    server: zenoh.Session, client: zenoh.Session, selector: str, handler: Handler, **kwargs: Any
) -> Iterator[Service]:
    """``serve``, then wait until the client can reach it (declarations travel asynchronously)."""
    with serve(server, selector, handler, **kwargs) as service:
        probe = selector.replace("**", "probe").replace("*", "probe")
        assert wait_until_served(client, probe, timeout_s=10)
        yield service


@pytest.fixture
def echo_service(server: zenoh.Session, client: zenoh.Session, key: str) -> Iterator[str]:
    with serving(server, client, f"{key}/**", echo):
        yield key


def test_roundtrip_carries_a_1_mib_payload_intact(client: zenoh.Session, echo_service: str) -> None:
    payload = os.urandom(MiB)
    reply = request(client, f"{echo_service}/chunk/0", payload, timeout_s=10)
    assert reply == Reply(key=f"{echo_service}/chunk/0", payload=payload[::-1])


def test_bytes_and_dict_attachments_reach_the_handler(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    seen: list[bytes | None] = []

    def handler(_key: str, _payload: bytes, attachment: bytes | None) -> bytes:
        seen.append(attachment)
        return b""

    with serving(server, client, key, handler):
        request(client, key, b"x", attachment=b"\x00raw")
        request(client, key, b"x", attachment={"sha256": "ab", "size": 3})
        request(client, key, b"x")
    assert seen[0] == b"\x00raw"
    assert seen[1] is not None
    assert decode_attachment(seen[1]) == {"sha256": "ab", "size": 3}
    assert seen[2] is None


def test_an_empty_payload_arrives_as_empty_bytes(client: zenoh.Session, echo_service: str) -> None:
    assert request(client, f"{echo_service}/x").payload == b""


@pytest.mark.parametrize(
    ("raised", "code", "remote_type", "local_base"),
    [
        (InvalidInputError("bad sha256"), "invalid", RemoteInvalidError, InvalidInputError),
        (NotFoundError("no such log"), "not_found", RemoteNotFoundError, NotFoundError),
        (UnavailableError("store down"), "unavailable", RemoteUnavailableError, UnavailableError),
        (RefusedError("not your vehicle"), "refused", RemoteRefusedError, RefusedError),
        (GateError("validation failed"), "gate", RemoteGateError, GateError),
        (ConfigError("bad setting"), "config", RemoteError, VISCError),
        (VISCError("something"), "error", RemoteError, VISCError),
    ],
)
def test_error_replies_carry_the_code_and_message(
    client: zenoh.Session,
    server: zenoh.Session,
    key: str,
    raised: Exception,
    code: str,
    remote_type: type[RemoteError],
    local_base: type[VISCError],
) -> None:
    def handler(_key: str, _payload: bytes, _attachment: bytes | None) -> bytes:
        raise raised

    with serving(server, client, key, handler), pytest.raises(remote_type) as info:
        request(client, key, b"data")
    err = info.value
    assert type(err) is remote_type
    assert isinstance(err, local_base)
    assert err.code == code
    assert err.message == str(raised)
    assert err.key == key
    assert err.exit_code == local_base.exit_code


def test_a_handler_crash_is_replied_as_internal_and_the_queryable_keeps_serving(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    failures: list[tuple[str, BaseException]] = []

    def handler(_key: str, payload: bytes, _attachment: bytes | None) -> bytes:
        if payload == b"crash":
            raise ZeroDivisionError("secret detail")
        return b"fine"

    def on_error(failed_key: str, err: BaseException) -> None:
        failures.append((failed_key, err))

    with serving(server, client, f"{key}/*", handler, on_error=on_error) as svc:
        with pytest.raises(RemoteError) as info:
            request(client, f"{key}/a", b"crash")
        assert info.value.code == "internal"
        assert "ZeroDivisionError" in info.value.message
        assert "secret detail" not in info.value.message  # details go to on_error only
        for i in range(3):
            assert request(client, f"{key}/{i}", b"ok").payload == b"fine"
        # the server counts a request once its reply is out, so the last count can trail the
        # client's answer by a moment
        wait_until(lambda: svc.served >= 3, timeout_s=5.0, message="the third reply counted")
        assert (svc.served, svc.failed) == (3, 1)
    assert [(k, type(e)) for k, e in failures] == [(f"{key}/a", ZeroDivisionError)]


def test_a_handler_that_returns_no_bytes_is_an_internal_error(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    failures: list[BaseException] = []
    bad_handler: Any = lambda _k, _p, _a: "text"  # noqa: E731
    with (
        serving(server, client, key, bad_handler, on_error=lambda _k, e: failures.append(e)),
        pytest.raises(RemoteError, match="internal"),
    ):
        request(client, key, b"x")
    assert isinstance(failures[0], TypeError)


def test_a_request_nobody_serves_raises_request_timeout(client: zenoh.Session, key: str) -> None:
    with pytest.raises(RequestTimeoutError, match="no reply") as info:
        request(client, key, b"x", timeout_s=2.0)
    assert info.value.exit_code == 5


def test_a_request_to_a_silent_queryable_times_out_within_its_timeout(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    release = threading.Event()

    def stuck(_key: str, _payload: bytes, _attachment: bytes | None) -> bytes:
        release.wait(10)
        return b"too late"

    with serving(server, client, key, stuck, workers=2):
        started = time.monotonic()
        try:
            with pytest.raises(RequestTimeoutError, match=r"no reply within 0.5s"):
                request(client, key, b"x", timeout_s=0.5)
            elapsed = time.monotonic() - started
        finally:
            release.set()
    assert elapsed < 0.5 + 2.0  # generous: this is a bound on hanging, not a benchmark


def test_timeouts_are_retried_per_policy_until_max_attempts(
    client: zenoh.Session, key: str
) -> None:
    sleeps = Sleeps()
    attempts: list[int] = []
    policy = RetryPolicy(initial_s=0.5, multiplier=2.0, max_delay_s=10, jitter=0.0, max_attempts=4)
    with pytest.raises(RequestTimeoutError) as info:
        request(
            client,
            key,
            b"x",
            timeout_s=0.5,
            policy=policy,
            sleep=sleeps,
            on_retry=lambda attempt, _err, _delay: attempts.append(attempt),
        )
    assert sleeps.delays == [0.5, 1.0, 2.0]
    assert attempts == [1, 2, 3]
    assert "gave up after 4 attempt(s)" in "".join(info.value.__notes__)


def test_remote_unavailable_is_retried_until_the_server_recovers(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    calls: list[bytes] = []

    def recovering(_key: str, payload: bytes, _attachment: bytes | None) -> bytes:
        calls.append(payload)
        if len(calls) < 3:
            raise UnavailableError("object store down")
        return b"stored"

    sleeps = Sleeps()
    with serving(server, client, key, recovering):
        reply = request(client, key, b"chunk", policy=FAST, sleep=sleeps)
    assert reply.payload == b"stored"
    assert calls == [b"chunk"] * 3
    assert len(sleeps.delays) == 2


@pytest.mark.parametrize(
    "raised", [RefusedError("replay"), InvalidInputError("bad chunk"), NotFoundError("no log")]
)
def test_refused_invalid_and_not_found_replies_are_never_retried(
    client: zenoh.Session, server: zenoh.Session, key: str, raised: Exception
) -> None:
    calls: list[int] = []

    def refusing(_key: str, _payload: bytes, _attachment: bytes | None) -> bytes:
        calls.append(1)
        raise raised

    sleeps = Sleeps()
    with serving(server, client, key, refusing), pytest.raises(RemoteError):
        request(client, key, b"x", policy=FAST, sleep=sleeps)
    assert calls == [1]
    assert sleeps.delays == []


def test_concurrent_requests_are_answered_by_a_worker_pool(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    barrier = threading.Barrier(4, timeout=10)

    def meet(_key: str, payload: bytes, _attachment: bytes | None) -> bytes:
        barrier.wait()  # passes only if 4 requests are being handled at the same time
        return payload

    results: dict[int, bytes] = {}

    def ask(i: int) -> None:
        results[i] = request(client, f"{key}/{i}", str(i).encode(), timeout_s=10).payload

    with serving(server, client, f"{key}/*", meet, workers=4):
        threads = [threading.Thread(target=ask, args=(i,)) for i in range(4)]
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(15)
    assert results == {i: str(i).encode() for i in range(4)}


def test_a_closed_service_no_longer_answers(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    service = serve(server, key, echo)
    assert wait_until_served(client, key)
    assert request(client, key, b"ab").payload == b"ba"
    service.close()
    with pytest.raises(RequestTimeoutError):
        request(client, key, b"ab", timeout_s=1.0)


def test_json_helpers_roundtrip_and_refuse_garbage() -> None:
    message = {"log": "L1", "chunks": 3, "sha256": "0" * 64}
    assert decode_json(encode_json(message)) == message
    assert Reply("k", encode_json([1, 2])).json() == [1, 2]
    for garbage in (b"", b"{", b"\xff\xfe", None):
        with pytest.raises(InvalidInputError):
            decode_json(garbage)
    with pytest.raises(InvalidInputError, match="JSON object"):
        decode_attachment(b"[1]")
    with pytest.raises(ValueError, match="Out of range float"):
        encode_json({"x": float("nan")})


def test_serve_refuses_zero_workers(server: zenoh.Session, key: str) -> None:
    with pytest.raises(ValueError, match="workers"):
        serve(server, key, echo, workers=0)


def test_wait_until_served_gives_up_when_nobody_serves(client: zenoh.Session, key: str) -> None:
    assert not wait_until_served(client, key, timeout_s=0.2)


def test_an_on_error_callback_that_raises_does_not_stop_the_service(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    def handler(_key: str, payload: bytes, _attachment: bytes | None) -> bytes:
        if payload == b"bad":
            raise InvalidInputError("bad request")
        return b"good"

    def broken_on_error(_key: str, _err: BaseException) -> None:
        raise RuntimeError("the logger is broken")

    with serving(server, client, f"{key}/*", handler, on_error=broken_on_error):
        with pytest.raises(RemoteInvalidError):
            request(client, f"{key}/1", b"bad")
        assert request(client, f"{key}/2", b"ok").payload == b"good"


@pytest.mark.parametrize(
    "body",
    [
        b"[" * 100_000 + b"]" * 100_000,
        b'{"code": "invalid", "message": "x", "n": 1' + b"0" * 400 + b"}",
    ],
    ids=["100k levels", "400 digits"],
)
def test_a_hostile_error_reply_is_an_input_error_not_a_recursion_or_overflow(
    client: zenoh.Session, server: zenoh.Session, key: str, body: bytes
) -> None:
    queryable = server.declare_queryable(
        key, lambda query: query.reply_err(body, encoding=JSON_ENCODING)
    )
    try:
        assert wait_until_served(client, key, timeout_s=10)
        with pytest.raises(JsonLimitError, match=f"error reply from {key}"):
            request(client, key, b"x", timeout_s=10)
    finally:
        queryable.undeclare()


def test_an_error_reply_that_is_not_json_keeps_its_text_cut_short(
    client: zenoh.Session, server: zenoh.Session, key: str
) -> None:
    queryable = server.declare_queryable(key, lambda query: query.reply_err(b"oops " * 10_000))
    try:
        assert wait_until_served(client, key, timeout_s=10)
        with pytest.raises(RemoteError, match="oops") as info:
            request(client, key, b"x", timeout_s=10)
        assert info.value.code == "error"
        assert len(info.value.message) <= 1024
    finally:
        queryable.undeclare()
