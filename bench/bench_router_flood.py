"""The router under a flood of idle connections: memory per pending link, and admission.

Starts an in-process router with the default bounds, records its resident memory, opens N idle
TCP connections (plain sockets that never speak), and records the memory again and whether (and
how fast) a client session is admitted and answers one request while they are open.

    .venv/bin/python bench/bench_router_flood.py --connections 1000 2000
"""

from __future__ import annotations

import argparse
import os
import resource
import socket
import time

from shared.config import ZenohSettings
from shared.transport.router import open_router
from shared.transport.rpc import request, serve, wait_until_served
from shared.transport.session import open_session


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS in /proc/self/status")


def one_run(connections: int, settings: ZenohSettings) -> None:
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    settings = settings.model_copy(update={"listen": [endpoint]})
    client = ZenohSettings(mode="client", connect=[endpoint])
    with (
        open_router(settings),
        open_session(client) as server,
        serve(server, "bench/flood", lambda _k, p, _a: p),
    ):
        time.sleep(0.5)
        before = rss_mb()
        flood = [socket.create_connection(("127.0.0.1", port)) for _ in range(connections)]
        try:
            time.sleep(0.5)  # let the router accept them all
            during = rss_mb()
            started = time.perf_counter()
            try:
                with open_session(client) as vehicle:
                    wait_until_served(vehicle, "bench/flood")
                    request(vehicle, "bench/flood", b"ping")
                outcome = f"admitted in {1000 * (time.perf_counter() - started):.1f} ms"
            except Exception as err:  # the point is to report it
                outcome = f"refused ({type(err).__name__})"
        finally:
            for sock in flood:
                sock.close()
        per_link_kb = 1024 * (during - before) / connections
        print(
            f"connections={connections} accept_pending={settings.accept_pending} "
            f"rss_before={before:.1f}MB rss_during={during:.1f}MB "
            f"per_link={per_link_kb:.1f}KB vehicle: {outcome}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--connections", type=int, nargs="+", default=[1000, 2000])
    parser.add_argument("--zenoh-defaults", action="store_true", help="Zenoh's 100 / 10 s")
    args = parser.parse_args()
    hard = resource.getrlimit(resource.RLIMIT_NOFILE)[1]
    resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
    settings = ZenohSettings()
    if args.zenoh_defaults:
        settings = ZenohSettings(accept_pending=100, accept_timeout_ms=10_000)
    print(f"load average {os.getloadavg()}")
    for n in args.connections:
        one_run(n, settings)


if __name__ == "__main__":
    main()
