"""What signed ingest replies cost: sealing on the ingest, checking on the vehicle.

Two measurements, side by side in one run:

* per reply, in this process: :meth:`ReplySigner.seal_ok` (the ingest's work per ok reply) and
  :func:`verify_ok_reply` (the vehicle's), on a real chunk request's attachment and ack;
* end to end over Zenoh on loopback: one queryable answering SIZE-byte requests with a small
  sealed ack, the requests sent one at a time, alternately taken unchecked
  (:func:`rpc.request`, the router's one pick) and checked (:func:`verified_request`, every
  match, the first reply that verifies); the time of a request excludes signing it.

    .venv/bin/python bench/bench_reply_seal.py [--size 1048576] [--count 200]
"""

from __future__ import annotations

import argparse
import hashlib
import os
import socket
import time
from collections.abc import Callable

from ingest.replies import IngestReplies
from shared.config import ZenohSettings
from shared.protocol import (
    ReplySigner,
    UploadRef,
    chunk_fields,
    generate_keypair,
    sign_request,
    trusted_reply_keys,
    verified_request,
)
from shared.protocol.replies import verify_ok_reply
from shared.transport.messages import encode_attachment, encode_json
from shared.transport.router import open_router
from shared.transport.rpc import request, serve, wait_until_served
from shared.transport.session import open_session

KEY = "visc/v1/ingest/bench-car/drive-1/chunk/0"


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def per_call_us(fn: Callable[[], object], count: int) -> float:
    started = time.perf_counter()
    for _ in range(count):
        fn()
    return (time.perf_counter() - started) / count * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=1 << 20, help="request payload bytes")
    parser.add_argument("--count", type=int, default=200, help="requests per variant")
    args = parser.parse_args()
    vehicle_key = generate_keypair()[0]
    signer = ReplySigner(generate_keypair()[0])
    trusted = trusted_reply_keys([signer.public_key])
    payload = os.urandom(args.size)
    digest = hashlib.sha256(payload).hexdigest()
    ref = UploadRef(digest, args.size, args.size)

    def attachment() -> bytes:
        fields = chunk_fields(ref, payload, digest)
        now = time.time_ns()
        signed = sign_request(
            vehicle_key, KEY, payload, vehicle="bench-car", now_ns=now, fields=fields,
            payload_sha256=digest,
        )  # fmt: skip
        attached = encode_attachment(signed)
        assert attached is not None
        return attached

    ack = encode_json({"index": 0, "ok": True, "stored": True})
    attached = attachment()
    seal = encode_json(signer.seal_ok(KEY, attached, ack))
    n = args.count * 10
    seal_us = per_call_us(lambda: signer.seal_ok(KEY, attached, ack), n)
    verify_us = per_call_us(lambda: verify_ok_reply(trusted, KEY, attached, ack, seal), n)
    print(f"per reply: seal {seal_us:.0f} us (ingest), verify {verify_us:.0f} us (vehicle)")

    endpoint = free_endpoint()
    with open_router(ZenohSettings(listen=[endpoint])):
        client = ZenohSettings(mode="client", connect=[endpoint])
        with open_session(client) as server, open_session(client) as vehicle:
            # One queryable, sealing every reply; the two clients alternate request by request,
            # so drift in the machine's load falls on both alike.
            timings = {"unchecked": 0.0, "sealed+checked": 0.0}
            with serve(server, KEY, lambda _k, _p, _a: ack, sealer=IngestReplies(signer)):
                if not wait_until_served(vehicle, KEY):
                    raise RuntimeError("the queryable is not served")
                for i in range(2 * args.count):
                    attached = attachment()
                    started = time.perf_counter()
                    if i % 2 == 0:
                        request(vehicle, KEY, payload, attachment=attached, timeout_s=30)
                        name = "unchecked"
                    else:
                        verified_request(vehicle, KEY, payload, attached, trusted,
                                         payload_sha256=digest, timeout_s=30)  # fmt: skip
                        name = "sealed+checked"
                    timings[name] += time.perf_counter() - started
            base = timings["unchecked"]
            for name, total in timings.items():
                ms = total / args.count * 1e3
                print(f"{name:>15}: {ms:.2f} ms per {args.size}-byte request ({total / base:.2f}x)")
    print(f"load average: {os.getloadavg()[0]:.2f} (2 cores shared)")


if __name__ == "__main__":
    main()
