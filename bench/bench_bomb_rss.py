"""Peak memory of a real ``visc ingest`` while decompression bombs commit at once, beside honest
logs: ``python bench/bench_bomb_rss.py [--count 4] [--commit-workers 4]``.

On loopback, through an in-process router, a fresh ``visc ingest`` subprocess (file store, SQLite
catalog, one provisioned vehicle) per round receives --count logs of one kind, chunk by chunk,
then gets all their commits at once (--commit-workers of them validate side by side). Printed
per round: the ingest's peak resident memory (``VmHWM`` from /proc) when idle, after the chunks
and after the commits, each commit's reply, and the wall time of the commits. Rounds:

* ``honest``: drive logs (IMU, radar, incompressible 40 KB images) of --honest-mib each;
* ``zstd-1gib``: the issue's bomb: 33 KB whose one chunk claims and inflates to 1 GiB;
* ``zstd-1gib-lies``: the worst case within the bounds: a chunk claiming just the per-chunk bound
  (32 MiB) whose stream inflates to 1 GiB, so each commit fills a buffer of the bound first;
* ``lz4-256mib-lies``: the same through lz4 (1 MiB that inflates to 256 MiB);
* ``claims-1tib``: 107 bytes whose chunk claims 1 TiB.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the tests' log builders (run as a script from anywhere)

from shared.catalog import open_catalog  # noqa: E402
from shared.config import CatalogSettings, ZenohSettings  # noqa: E402
from shared.protocol import (  # noqa: E402
    CommitReply,
    CommitRequest,
    Signer,
    UploadRef,
    chunk_fields,
    generate_keypair,
    signed_request,
)
from shared.transport import (  # noqa: E402
    encode_json,
    ingest_chunk_key,
    ingest_commit_key,
    open_router,
    open_session,
    wait_until_served,
)
from tests.ingest.logs import write_drive_log  # noqa: E402
from tests.shared.logs import bombs  # noqa: E402

MiB, GiB = bombs.MiB, bombs.GiB
CHUNK = MiB
VEHICLE = "bench-car"
BOUND = 32 * MiB  # ingest.validation.max_chunk_decompressed_bytes, its default

KINDS: dict[str, Callable[[Path, int, argparse.Namespace], None]] = {
    "honest": lambda p, i, a: _honest(p, i, a.honest_mib),
    "zstd-1gib": lambda p, i, a: p.write_bytes(bombs.inflating_log(GiB)),
    "zstd-1gib-lies": lambda p, i, a: p.write_bytes(bombs.inflating_log(GiB, claimed=BOUND)),
    "lz4-256mib-lies": lambda p, i, a: p.write_bytes(
        bombs.inflating_log(256 * MiB, "lz4", claimed=BOUND)
    ),
    "claims-1tib": lambda p, i, a: p.write_bytes(bombs.tiny_claim_bomb()),
}


def _honest(path: Path, seed: int, mib: int) -> None:
    # 20 images of 40 KB a second dominate: about 0.8 MiB per second of drive.
    write_drive_log(path, seconds=mib / 0.8, seed=seed, image_bytes=40_000)


def free_endpoint() -> str:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{sock.getsockname()[1]}"


def peak_rss_mib(pid: int) -> float:
    """The process's peak resident set (VmHWM), MiB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    return float("nan")


def upload_chunks(session: object, signer: Signer, log: str, path: Path) -> UploadRef:
    data = path.read_bytes()
    ref = UploadRef(hashlib.sha256(data).hexdigest(), len(data), CHUNK)
    for index in range(ref.n_chunks):
        block = data[index * CHUNK : (index + 1) * CHUNK]
        key = ingest_chunk_key(VEHICLE, log, index)
        signed_request(session, signer, key, block, chunk_fields(ref, block), timeout_s=60)  # type: ignore[arg-type]
    return ref


def commit(session: object, signer: Signer, log: str, ref: UploadRef) -> CommitReply:
    payload = encode_json(CommitRequest(ref, ref.n_chunks).to_json())
    key = ingest_commit_key(VEHICLE, log)
    reply = signed_request(session, signer, key, payload, ref.to_fields(), timeout_s=600)  # type: ignore[arg-type]
    return CommitReply.from_json(reply.json())


def one_round(endpoint: str, work: Path, kind: str, args: argparse.Namespace) -> None:
    """A fresh ingest; --count logs of ``kind`` uploaded, then committed all at once."""
    data = work / kind
    data.mkdir()
    logs = []
    for i in range(args.count):
        path = work / f"{kind}-{i}.mcap"
        KINDS[kind](path, i, args)
        logs.append(path)
    private, public = generate_keypair()
    with open_catalog(CatalogSettings(url=f"sqlite:///{data / 'catalog.sqlite'}")) as catalog:
        catalog.add_vehicle(VEHICLE, public)
    env = {k: v for k, v in os.environ.items() if not k.startswith("VISC_")}
    env["VISC_DATA_DIR"] = str(data)
    env["VISC_INGEST__COMMIT_WORKERS"] = str(args.commit_workers)
    output = data / "ingest.log"
    with output.open("wb") as out:
        proc = subprocess.Popen(
            [sys.executable, "-m", "visc", "ingest", "--mode", "client",
             "--connect", endpoint, "--no-metrics"],
            stdout=out, stderr=subprocess.STDOUT, env=env,
        )  # fmt: skip
    try:
        signer = Signer(VEHICLE, private)
        with open_session(ZenohSettings(mode="client", connect=[endpoint])) as session:
            if not wait_until_served(session, ingest_commit_key(VEHICLE, "probe"), timeout_s=60):
                raise RuntimeError(output.read_text())
            assert wait_until_served(session, ingest_chunk_key(VEHICLE, "probe", 0))
            idle = peak_rss_mib(proc.pid)
            refs = [upload_chunks(session, signer, f"log-{i}", p) for i, p in enumerate(logs)]
            after_chunks = peak_rss_mib(proc.pid)
            started = time.perf_counter()
            with ThreadPoolExecutor(len(refs)) as pool:
                replies = list(
                    pool.map(
                        lambda i: commit(session, signer, f"log-{i}", refs[i]), range(len(refs))
                    )
                )
            seconds = time.perf_counter() - started
            peak = peak_rss_mib(proc.pid)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=60)
    sizes = sorted({p.stat().st_size for p in logs})
    states = sorted(
        {(r.state, r.reasons[0].split(":", 1)[0] if r.reasons else "") for r in replies}
    )
    print(f"[{kind}] {len(logs)} logs of {'/'.join(f'{s:,}' for s in sizes)} bytes, "
          f"{args.commit_workers} commit workers: ingest VmHWM {idle:.0f} MiB idle, "
          f"{after_chunks:.0f} MiB after the chunks, {peak:.0f} MiB after {len(logs)} commits "
          f"at once ({seconds:.2f} s); replies {states}")  # fmt: skip
    tracebacks = output.read_text().count("Traceback")
    if tracebacks:
        print(f"[{kind}] the ingest logged {tracebacks} traceback(s): see {output}")
    for path in logs:
        path.unlink()
    shutil.rmtree(data / "store", ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--count", type=int, default=4, help="logs committed at once per round")
    parser.add_argument("--commit-workers", type=int, default=4, help="ingest.commit_workers")
    parser.add_argument("--honest-mib", type=int, default=24, help="size of each honest log")
    parser.add_argument("--rounds", nargs="+", choices=list(KINDS), default=list(KINDS))
    args = parser.parse_args()
    load = os.getloadavg()
    print(f"{os.cpu_count()} CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}")
    work = Path(tempfile.mkdtemp(prefix="bench-bomb-rss-"))
    try:
        endpoint = free_endpoint()
        with open_router(ZenohSettings(listen=[endpoint])):
            for kind in args.rounds:
                one_round(endpoint, work, kind, args)
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
