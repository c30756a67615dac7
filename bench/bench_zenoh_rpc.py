"""Request/reply throughput over Zenoh on loopback, through a router, as the ingest path runs.

An in-process router on a free loopback port, one client session serving a queryable, another
sending requests with :func:`shared.transport.rpc.request`. Two shapes:

* upload: a SIZE-byte request, a small JSON ack (a vehicle sending one chunk to ingest);
* echo: SIZE bytes each way.

Each runs sequentially (one request in flight, the uploader's pattern) and with --concurrency
requests in flight (threads; the queryable answers with as many workers).

    .venv/bin/python bench/bench_zenoh_rpc.py [--size 1048576] [--count 200] [--concurrency 4]
        [--shared-memory]

``--shared-memory`` turns on Zenoh's shared-memory transport (off by default: a message passed
in it skips ``zenoh.max_message_bytes``; see deploy/zenoh/README.md).
"""

from __future__ import annotations

import argparse
import os
import socket
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

from shared.config import ZenohSettings
from shared.ids import sha256_bytes
from shared.transport.messages import encode_json
from shared.transport.router import open_router
from shared.transport.rpc import request, serve, wait_until_served
from shared.transport.session import open_session

MB = 1e6


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def ack(_key: str, payload: bytes, _attachment: bytes | None) -> bytes:
    return encode_json({"size": len(payload)})


def echo(_key: str, payload: bytes, _attachment: bytes | None) -> bytes:
    return payload


def run(send: Callable[[int], int], count: int, concurrency: int) -> tuple[float, int]:
    """Call ``send(i)`` ``count`` times; return seconds and bytes moved."""
    started = time.perf_counter()
    if concurrency == 1:
        moved = sum(send(i) for i in range(count))
    else:
        with ThreadPoolExecutor(concurrency) as pool:
            moved = sum(pool.map(send, range(count)))
    return time.perf_counter() - started, moved


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=1 << 20, help="payload bytes (1 MiB)")
    parser.add_argument("--count", type=int, default=200, help="requests per measurement")
    parser.add_argument("--concurrency", type=int, default=4, help="requests in flight")
    parser.add_argument("--shared-memory", action="store_true", help="zenoh.shared_memory on")
    args = parser.parse_args()

    endpoint = free_endpoint()
    shm = args.shared_memory
    client_settings = ZenohSettings(mode="client", connect=[endpoint], shared_memory=shm)
    payload = os.urandom(args.size)
    digest = sha256_bytes(payload)
    print(
        f"zenoh rpc on loopback via router {endpoint}: {args.size} B payloads, "
        f"{args.count} each, shared memory {'on' if shm else 'off'}"
    )
    with (
        open_router(ZenohSettings(listen=[endpoint], shared_memory=shm)),
        open_session(client_settings) as server,
        open_session(client_settings) as client,
    ):
        for shape, handler in (("upload", ack), ("echo", echo)):
            for concurrency in sorted({1, args.concurrency}):
                key = f"bench/{shape}/{concurrency}"
                with serve(server, f"{key}/*", handler, workers=concurrency):
                    assert wait_until_served(client, f"{key}/0")

                    def send(i: int, key: str = key, shape: str = shape) -> int:
                        reply = request(client, f"{key}/{i}", payload, timeout_s=30)
                        if shape == "echo":
                            if sha256_bytes(reply.payload) != digest:
                                raise RuntimeError("echo came back different")
                            return len(payload) + len(reply.payload)
                        return len(payload)

                    run(send, min(10, args.count), concurrency)  # warm up
                    seconds, moved = run(send, args.count, concurrency)
                print(
                    f"{shape:6s} in flight={concurrency}: {moved / seconds / MB:8.1f} MB/s  "
                    f"{args.count / seconds:7.1f} req/s  "
                    f"{seconds / args.count * 1e3:6.2f} ms/req"
                )


if __name__ == "__main__":
    main()
