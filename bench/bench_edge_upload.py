"""Edge spool to committed log, through real ``visc router`` and ``visc ingest`` processes.

On loopback: a ``visc router`` subprocess, a ``visc ingest`` subprocess (file store, SQLite
catalog, staging on the same disk) and, in this process, the edge agent's own spool, ingest
client and uploader (the code ``visc edge run`` uses). One log of --size-mib is added to the
spool once per upload window (1, 4, 8 chunks in flight, each under a new log id); the time from
the first status request to the committed reply is the upload's, printed as MB/s per window,
with the CPU each process (edge = this one, ingest, router) spent per MiB meanwhile.

    .venv/bin/python bench/bench_edge_upload.py [--size-mib 256] [--windows 1 4 8]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from bench_ingest import cpu_s, free_endpoint, peak_rss_mib, write_log

from edge_agent.ingest_client import IngestClient
from edge_agent.spool import Spool
from edge_agent.uploader import Uploader
from shared.catalog import open_catalog
from shared.config import CatalogSettings, ZenohSettings
from shared.protocol import Signer, generate_keypair, trusted_reply_keys
from shared.releases import parse_public_key
from shared.transport import ingest_commit_key, open_session, wait_until_served

MB = 1e6
MiB = 1 << 20
VEHICLE = "bench-car"


def visc(*args: str, env: dict[str, str], out: Path) -> subprocess.Popen[bytes]:
    """Start ``visc ARGS`` with its output in ``out``."""
    return subprocess.Popen(
        [sys.executable, "-m", "visc", *args],
        stdout=out.open("wb"),
        stderr=subprocess.STDOUT,
        env=env,
    )


def wait_listening(endpoint: str, proc: subprocess.Popen[bytes], timeout_s: float = 60) -> None:
    """Wait until the router accepts TCP connections on ``endpoint`` (tcp/HOST:PORT)."""
    host, port = endpoint.removeprefix("tcp/").rsplit(":", 1)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise RuntimeError(f"visc router exited with {proc.returncode}")
        with contextlib.suppress(OSError), socket.create_connection((host, int(port)), 1):
            return
        time.sleep(0.2)
    raise RuntimeError(f"visc router not listening on {endpoint} after {timeout_s}s")


def stop(proc: subprocess.Popen[bytes]) -> None:
    proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size-mib", type=int, default=256, help="log size (MiB)")
    parser.add_argument("--windows", type=int, nargs="+", default=[1, 4, 8])
    parser.add_argument("--chunk-mib", type=int, default=1, help="upload chunk size (MiB)")
    parser.add_argument("--workers", type=int, default=8, help="ingest chunk workers")
    parser.add_argument("--dir", type=Path, help="parent of the work directory (default: TMP)")
    args = parser.parse_args()

    work = Path(tempfile.mkdtemp(prefix="bench-edge-", dir=args.dir))
    data = work / "data"
    data.mkdir()
    log = work / "drive.mcap"
    write_log(log, args.size_mib * MiB)
    size = log.stat().st_size
    os.sync()
    print(f"log: {size / MiB:.0f} MiB, chunks of {args.chunk_mib} MiB")

    private, public = generate_keypair()
    with open_catalog(CatalogSettings(url=f"sqlite:///{data / 'catalog.sqlite'}")) as cat:
        cat.add_vehicle(VEHICLE, public)
    env = {k: v for k, v in os.environ.items() if not k.startswith("VISC_")}
    env["VISC_DATA_DIR"] = str(data)
    endpoint = free_endpoint()
    router = visc("router", "--listen", endpoint, env=env, out=work / "router.log")
    wait_listening(endpoint, router)
    ingest = visc(
        "ingest", "--mode", "client", "--connect", endpoint, "--no-metrics",
        "--workers", str(args.workers), env=env, out=work / "ingest.log",
    )  # fmt: skip
    spool = Spool(work / "spool", VEHICLE, args.chunk_mib * MiB)
    try:
        client_settings = ZenohSettings(mode="client", connect=[endpoint])
        with open_session(client_settings) as session:
            probe = ingest_commit_key(VEHICLE, "probe")
            if not wait_until_served(session, probe, timeout_s=60):
                raise RuntimeError((work / "ingest.log").read_text())
            # the ingest made its reply key on start (DATA_DIR/keys/ingest.key): trust it
            trusted = trusted_reply_keys([parse_public_key(str(data / "keys" / "ingest.key.pub"))])
            signer = Signer(VEHICLE, private, ingest_keys=trusted)
            client = IngestClient(session, signer, timeout_s=120.0)
            for window in args.windows:
                added = spool.add_file(log, log=f"drive-w{window}")
                with Uploader(spool, client, in_flight=window) as uploader:
                    started = time.perf_counter()
                    cpu = cpu_s(), cpu_s(ingest.pid), cpu_s(router.pid)
                    result = uploader.step()
                    seconds = time.perf_counter() - started
                    spent = [after - before for after, before in zip(
                        (cpu_s(), cpu_s(ingest.pid), cpu_s(router.pid)), cpu, strict=True
                    )]  # fmt: skip
                if result.outcome != "done" or result.log != added.log:
                    raise RuntimeError(f"window {window}: {result}")
                edge_ms, ingest_ms, router_ms = (1000 * t * MiB / size for t in spent)
                print(
                    f"edge spool -> {result.detail}, window={window}: {size / seconds / MB:8.1f}"
                    f" MB/s ({seconds:.2f}s for {size / MiB:.0f} MiB); CPU per MiB: edge "
                    f"{edge_ms:.2f} ms, ingest {ingest_ms:.2f} ms (commit included), router "
                    f"{router_ms:.2f} ms"
                )
            print(f"ingest peak RSS: {peak_rss_mib(ingest.pid):.0f} MiB (VmHWM)")
    finally:
        stop(ingest)
        stop(router)
        shutil.rmtree(work)


if __name__ == "__main__":
    main()
