"""What the bounded JSON decoder costs beside ``json.loads``:
``python bench/bench_bounded_json.py [--repeat 5]``.

Documents, each decoded ``--repeat`` times by :func:`shared.bounded_json.decode` and by plain
``json.loads`` (the best time of each is printed, in microseconds or milliseconds, with their
ratio):

* ``attachment``: a signed chunk request's attachment (about 400 bytes, no nesting scan: it has
  fewer brackets than the depth bound);
* ``offer-like``: a 3 KiB document nested 6 levels, with 40 arrays (the depth scan runs);
* ``1mib-brackets``: 1 MiB of arrays nested 31 deep, side by side in one array (depth 32, the
  bound: the scan's worst case that json.loads still parses);
* ``1mib-escapes``: one unterminated 1 MiB string of escaped quotes (``"\\"\\"...``) beside
  ``[`` brackets: the input that makes a naive string regex quadratic (the scan stays linear);
* ``1mib-deep``: 1 MiB of ``[`` (refused by the scan; json.loads raises RecursionError).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from shared.bounded_json import decode


def documents() -> dict[str, bytes]:
    attachment = {
        "log_sha256": "ab" * 32, "log_size": 123456789, "chunk_size": 1 << 20,
        "chunk_sha256": "cd" * 32, "v": 1, "vehicle": "car-0001", "ts_ns": time.time_ns(),
        "nonce": "ef" * 16, "sig": "A" * 88,
    }  # fmt: skip
    offer: dict[str, Any] = {"metrics": [[i, i * 0.5] for i in range(40)]}
    offer["config"] = {"a": {"b": {"c": {"d": {"e": list(range(100))}}}}}
    offer["notes"] = "x" * 2000
    depth31 = b"[" * 31 + b"]" * 31
    return {
        "attachment": json.dumps(attachment).encode(),
        "offer-like": json.dumps(offer).encode(),
        "1mib-brackets": b"[" + b",".join([depth31] * ((1 << 20) // 63)) + b"]",
        "1mib-escapes": b"[" * 64 + b'"' + b'\\"' * ((1 << 20) // 2 - 40),
        "1mib-deep": b"[" * (1 << 20),
    }


def best_s(fn: Callable[[], object], repeat: int) -> tuple[float, str]:
    best, outcome = float("inf"), "ok"
    for _ in range(repeat):
        started = time.perf_counter()
        try:
            fn()
        except (ValueError, RecursionError, Exception) as err:  # what each decoder does
            outcome = type(err).__name__
        best = min(best, time.perf_counter() - started)
    return best, outcome


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    print(f"{'document':<15} {'bytes':>9} {'bounded':>12} {'outcome':<16} {'json.loads':>12} "
          f"{'outcome':<16} ratio")  # fmt: skip
    for name, data in documents().items():
        bounded, b_out = best_s(lambda d=data, n=name: decode(d, n), args.repeat)  # type: ignore[misc]
        plain, p_out = best_s(lambda d=data: json.loads(d), args.repeat)  # type: ignore[misc]
        print(
            f"{name:<15} {len(data):>9} {bounded * 1e6:>10.1f}us {b_out:<16} "
            f"{plain * 1e6:>10.1f}us {p_out:<16} {bounded / plain:.2f}"
        )


if __name__ == "__main__":
    main()
