"""Long fuzz runs of the decoders of untrusted bytes: ``python bench/fuzz.py --minutes N``.

Each target of ``tests/fuzz/targets.py`` (MCAP validation and readers, CDR messages, images,
request records, JSON, model offers, safetensors) gets its share of N minutes: hypothesis
generates mutations of real inputs in batches, each batch from a fresh seed drawn from --seed,
until the share is spent. Printed per target: examples tried, batches, seconds, and any finding
(an exception the decoder does not document, or a numpy RuntimeWarning), whose minimal input
hypothesis shrank to is written to --out (default TMP/visc-fuzz-findings). Exit status 1 when
anything was found.

    .venv/bin/python bench/fuzz.py --minutes 10 [--target mcap ...] [--seed 0] [--out DIR]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import random
import sys
import tempfile
import time
import traceback
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the fuzz targets live beside the tests that run them briefly

from hypothesis import HealthCheck, Phase, given, seed, settings  # noqa: E402

from tests.fuzz.targets import TARGETS, Target  # noqa: E402


@dataclass(frozen=True)
class Finding:
    """What a target raised that its decoders do not document, with the input."""

    value: Any
    error: BaseException

    def __str__(self) -> str:
        return f"{type(self.error).__name__}: {self.error}"


@contextlib.contextmanager
def quiet_stderr(quiet: bool) -> Iterator[None]:
    """Send file descriptor 2 to /dev/null (libjpeg, libpng and OpenCV print a line for each
    corrupt image they are given)."""
    if not quiet:
        yield
        return
    sys.stderr.flush()
    saved, devnull = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 2)
    os.close(devnull)
    try:
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def save(out: Path, name: str, value: Any) -> Path:
    """The input as a file: raw bytes as .bin, anything else as its repr (.txt)."""
    out.mkdir(parents=True, exist_ok=True)
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%SZ")
    if isinstance(value, bytes):
        path = out / f"{name}-{stamp}.bin"
        path.write_bytes(value)
    else:
        path = out / f"{name}-{stamp}.txt"
        path.write_text(repr(value) + "\n")
    return path


def fuzz(target: Target, seconds: float, rng: random.Random) -> tuple[int, int, Finding | None]:
    """(examples tried, batches run, the finding if any) of ``target`` for ``seconds``."""
    strategy = target.strategy()
    tried = 0
    last: list[Finding] = []

    def check(value: Any) -> None:
        nonlocal tried
        tried += 1
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error", RuntimeWarning)
                target.run(value)
        except Exception as err:
            last.append(Finding(value, err))  # the last one raised is the shrunk input
            raise

    deadline = time.monotonic() + seconds
    batches, batch = 0, 50
    while time.monotonic() < deadline:
        started, before = time.monotonic(), tried
        run = settings(
            max_examples=batch,
            deadline=None,
            database=None,
            derandomize=False,
            phases=[Phase.generate, Phase.shrink],
            suppress_health_check=list(HealthCheck),
        )(seed(rng.getrandbits(64))(given(strategy)(check)))
        try:
            run()
        except Exception:
            if not last:  # hypothesis itself failed, not the target
                raise
            return tried, batches + 1, last[-1]
        batches += 1
        rate = (tried - before) / max(time.monotonic() - started, 1e-3)
        left = deadline - time.monotonic()
        batch = int(min(max(rate * min(left, 10.0), 10), 2000))  # batches of about 10 s
    return tried, batches, None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, required=True, help="total, shared by targets")
    parser.add_argument("--target", nargs="+", choices=sorted(TARGETS), help="default: all")
    parser.add_argument("--seed", type=int, default=0, help="seeds every batch's seed")
    parser.add_argument(
        "--out", type=Path, default=Path(tempfile.gettempdir()) / "visc-fuzz-findings",
        help="where the minimal input of each finding is written",
    )  # fmt: skip
    parser.add_argument("--verbose", action="store_true", help="keep the decoders' stderr")
    args = parser.parse_args()
    names = args.target or list(TARGETS)
    share = args.minutes * 60 / len(names)
    rng = random.Random(args.seed)
    load = os.getloadavg()
    print(f"fuzz: {', '.join(names)}; {share:.0f} s each, seed {args.seed}; {os.cpu_count()} "
          f"CPUs, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; "
          f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC", flush=True)  # fmt: skip
    found = 0
    for name in names:
        target = TARGETS[name]
        started = time.monotonic()
        with quiet_stderr(not args.verbose):
            tried, batches, finding = fuzz(target, share, rng)
        spent = time.monotonic() - started
        print(f"[{name}] {tried} examples in {batches} batches, {spent:.0f} s "
              f"({tried / max(spent, 1e-3):.0f}/s); documented: {target.documented}: "
              f"{'FINDING' if finding else 'nothing found'}", flush=True)  # fmt: skip
        if finding is not None:
            found += 1
            path = save(args.out, name, finding.value)
            print(f"[{name}] {finding} -- minimal input saved to {path}")
            traceback.print_exception(finding.error, limit=-6)
    sys.exit(1 if found else 0)


if __name__ == "__main__":
    main()
