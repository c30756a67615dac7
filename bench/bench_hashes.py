"""CPU per MiB of the digests the upload path could use: ``python bench/bench_hashes.py``.

sha256 (the protocol's chunk and whole-log digest), blake2b, zlib.crc32 (MCAP's chunk checksum)
and, when the ``blake3`` package can be imported (it is not a project dependency; e.g.
``pip install --target DIR blake3`` and ``PYTHONPATH=DIR``), BLAKE3 on one thread. Each figure
is the median of ``--repeats`` timings of hashing ``--mib`` MiB of random bytes in 1 MiB calls,
in thread CPU time.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import time
import zlib
from collections.abc import Callable


def digests() -> dict[str, Callable[[bytes], object]]:
    """The digests to time, by name (BLAKE3 only where importable)."""
    out: dict[str, Callable[[bytes], object]] = {
        "sha256": lambda b: hashlib.sha256(b).digest(),
        "blake2b": lambda b: hashlib.blake2b(b).digest(),
        "crc32": zlib.crc32,
    }
    try:
        import blake3  # type: ignore[import-not-found,unused-ignore]
    except ImportError:
        return out
    out["blake3 (1 thread)"] = lambda b: blake3.blake3(b, max_threads=1).digest()
    return out


def ms_per_mib(digest: Callable[[bytes], object], block: bytes, mib: int, repeats: int) -> float:
    """Median thread-CPU milliseconds per MiB of ``digest`` over ``repeats`` runs."""
    runs = []
    for _ in range(repeats):
        started = time.thread_time()
        for _ in range(mib):
            digest(block)
        runs.append((time.thread_time() - started) * 1e3 / mib)
    return statistics.median(runs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--mib", type=int, default=256, help="MiB hashed per run")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    block = os.urandom(1 << 20)
    print(f"load average {os.getloadavg()[0]:.2f}; {args.mib} MiB per run, {args.repeats} runs")
    for name, digest in digests().items():
        print(f"{name:<18} {ms_per_mib(digest, block, args.mib, args.repeats):.3f} ms/MiB")


if __name__ == "__main__":
    main()
