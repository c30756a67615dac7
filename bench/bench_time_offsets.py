"""Time offsets found from the data: ``python bench/bench_time_offsets.py LOG.mcap... [--json]``.

For each simulated log (its ``.gt.npz`` beside it holds the true offsets), estimates the
camera-IMU and radar-IMU offsets as the labeler does with ``labeler.odometry.time_offsets``
enabled (:func:`odometry.timing.estimate_time_offsets`, default settings) and prints each
estimate, its standard error, whether it is applied and its error against the truth, and the
seconds it took. ``--labels ZERO.mcap OFFSET.mcap`` instead labels a drive twice simulated
(without and with offsets: same seed, the data are the same, only the stamps differ): each
drive without and with compensation, and scores the four shards against their truth
(``supervision.evaluate_shard``, what ``visc eval labels`` prints). Run it with ``nice -n 5``
and ``OMP_NUM_THREADS=1`` beside other work.

Logs: ``visc sim --scenario S --seconds 30 --seed N --no-depth --camera-offset-ms=C
--radar-offset-ms=R`` (development seeds: urban-car 32-36, campus-drone 42-46).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

KEYS = ("static_epe_m", "dynamic_epe_m", "mask_precision", "mask_recall", "rte_m", "rae_deg")


def truth_path(log: Path) -> Path:
    """The ``.gt.npz`` beside a simulated log."""
    return log.with_name(log.name.removesuffix(".mcap") + ".gt.npz")


def estimate_row(log: Path) -> dict[str, Any]:
    """One log's estimates against its truth (ms)."""
    from odometry.settings import OdometrySettings
    from odometry.timing import estimate_time_offsets
    from shared.logs import read_log
    from shared.truth import load_truth

    truth = load_truth(truth_path(log))
    tic = time.perf_counter()
    offsets = estimate_time_offsets(read_log(log), OdometrySettings())
    seconds = time.perf_counter() - tic
    row: dict[str, Any] = {"log": log.name, "seconds": round(seconds, 1)}
    for name, est, true_ns in (
        ("camera", offsets.camera, truth.camera_time_offset_ns),
        ("radar", offsets.radar, truth.radar_time_offset_ns),
    ):
        row[name] = {
            **est.to_json(),
            "true_ms": true_ns / 1e6,
            "error_ms": round((est.offset_ns - true_ns) / 1e6, 3),
        }
    return row


def label_rows(zero: Path, offset: Path) -> list[dict[str, Any]]:
    """The zero drive's labels without and with compensation (what turning it on costs a log
    without offsets), and the offset drive's without and with it."""
    from odometry.settings import OdometrySettings
    from odometry.timing import TimeOffsetSettings, compensate_time_offsets
    from shared.logs import read_log
    from supervision import evaluate_shard, label_log
    from supervision.trajectory import odometry_trajectory

    on = OdometrySettings(time_offsets=TimeOffsetSettings(enabled=True))
    rows = []
    for name, path, settings in (
        ("zero offsets", zero, OdometrySettings()),
        ("zero offsets, compensated", zero, on),
        ("offsets, not compensated", offset, OdometrySettings()),
        ("offsets, compensated", offset, on),
    ):
        tic = time.perf_counter()  # as `visc label` does: compensate, odometry, extraction
        log, offsets = compensate_time_offsets(read_log(path), settings)
        shard = label_log(path, odometry_trajectory(log), log=log)
        scores = evaluate_shard(shard, truth_path(path))
        row: dict[str, Any] = {"drive": name, **{k: scores.get(k) for k in KEYS}}
        row["seconds"] = round(time.perf_counter() - tic, 1)
        row["time_offsets"] = offsets.to_json() if offsets is not None else None
        rows.append(row)
    return rows


def main() -> None:
    """Parse, run, print."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("logs", nargs="*", type=Path, help="simulated logs (.mcap)")
    parser.add_argument("--labels", nargs=2, type=Path, metavar=("ZERO", "OFFSET"))
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args()
    out: dict[str, Any] = {}
    if args.logs:
        out["estimates"] = [estimate_row(log) for log in args.logs]
    if args.labels:
        out["labels"] = label_rows(*args.labels)
    if args.json:
        print(json.dumps(out, indent=2))
        return
    for row in out.get("estimates", []):
        cells = [row["log"]]
        for name in ("camera", "radar"):
            r = row[name]
            mark = "" if r["observable"] else f" (not applied: {r['reason']})"
            cells.append(
                f"{name} {r['true_ms']:+.1f} -> {r['offset_ms']:+.2f} ± {r['std_ms']} ms, "
                f"error {r['error_ms']:+.2f}{mark}"
            )
        print(" | ".join(cells), f"| {row['seconds']} s")
    for row in out.get("labels", []):
        print(" | ".join(f"{k} {v}" for k, v in row.items() if k != "time_offsets"))
        if row.get("time_offsets"):
            print("   ", json.dumps(row["time_offsets"]))


if __name__ == "__main__":
    main()
