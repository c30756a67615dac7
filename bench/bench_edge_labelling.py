"""What labelling on the vehicle costs: the edge's labeller against the labeler's worker.

Each log is copied into a fresh spool and labelled by :class:`edge_agent.labelling.SpoolLabeller`
on its own thread as the daemon runs it (niced, ``threads`` OpenCV/torch threads), then by the
worker's ``default_labeler`` on the main thread, in the same run (so the two see the same load).
For each: wall time, process CPU time, and per drive second; the shard's size against the log's;
and whether the two shards are equal array for array.

    visc sim --scenario urban-car --seconds 20 --seed 13 --out /tmp/edge-label
    OMP_NUM_THREADS=1 python bench/bench_edge_labelling.py /tmp/edge-label/*/*.mcap [--json]
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from edge_agent.labelling import LabellingResult, SpoolLabeller, labelled_logs
from edge_agent.settings import EdgeLabellingSettings
from edge_agent.spool import Spool
from labeler.worker import default_labeler
from shared.labels import LabelShard, read_shard
from shared.logs import read_log
from supervision import SupervisionConfig


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def edge_label(log_path: Path, settings: EdgeLabellingSettings) -> tuple[dict[str, Any], Path]:
    """Label ``log_path`` in a fresh spool on a niced thread; timings and the shard's path."""
    root = Path(tempfile.mkdtemp(prefix="bench-edge-label-")) / "spool"
    spool = Spool(root, "bench-vehicle", 1 << 20)
    spool.add_file(log_path)
    labeller = SpoolLabeller(spool, settings)
    out: dict[str, LabellingResult] = {}

    def work() -> None:
        labeller.lower_priority()
        out["result"] = labeller.step()

    wall, cpu = time.perf_counter(), _cpu_s()
    thread = threading.Thread(target=work, name="edge-labelling")
    thread.start()
    thread.join()
    wall, cpu = time.perf_counter() - wall, _cpu_s() - cpu
    result = out["result"]
    if result.outcome != "labelled":
        raise SystemExit(f"{log_path}: the edge labeller said {result.outcome}: {result.detail}")
    [item] = labelled_logs(spool)
    return {"wall_s": wall, "cpu_s": cpu, "pairs": item.n_pairs, "shard_bytes": item.shard_bytes,
            "log": item.log}, item.shard  # fmt: skip


def worker_label(
    log_path: Path, config: SupervisionConfig, log: str
) -> tuple[float, float, LabelShard]:
    """The labeler worker's function on the same log (main thread, not niced)."""
    wall, cpu = time.perf_counter(), _cpu_s()
    shard = default_labeler(config)(log_path, "bench-vehicle", log)
    return time.perf_counter() - wall, _cpu_s() - cpu, shard


def equal(a: LabelShard, b: LabelShard) -> bool:
    """Same header and arrays, NaN where the other has NaN (no flow there)."""
    if a.header() != b.header() or a.arrays.keys() != b.arrays.keys():
        return False
    try:
        for key in a.arrays:
            np.testing.assert_array_equal(a.arrays[key], b.arrays[key], strict=True)
    except AssertionError:
        return False
    return True


def measure(log_path: Path, settings: EdgeLabellingSettings) -> dict[str, Any]:
    log = read_log(log_path, load_images=False)
    drive_s = (log.radar[-1].t_ns - log.radar[0].t_ns) / 1e9
    edge, shard_path = edge_label(log_path, settings)
    w_wall, w_cpu, worker = worker_label(log_path, settings.supervision, edge["log"])
    return {
        "log": log_path.name,
        "drive_s": round(drive_s, 2),
        "log_bytes": log_path.stat().st_size,
        "pairs": edge["pairs"],
        "shard_bytes": edge["shard_bytes"],
        "edge_wall_s": round(edge["wall_s"], 2),
        "edge_cpu_s": round(edge["cpu_s"], 2),
        "worker_wall_s": round(w_wall, 2),
        "worker_cpu_s": round(w_cpu, 2),
        "edge_cpu_per_drive_s": round(edge["cpu_s"] / drive_s, 3),
        "equal_to_worker": equal(read_shard(shard_path), worker),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", type=Path)
    parser.add_argument("--threads", type=int, default=1, help="edge.labelling.threads")
    parser.add_argument("--nice", type=int, default=10, help="edge.labelling.nice")
    parser.add_argument("--flow-preset", default="medium", help="SupervisionConfig.flow_preset")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    config = SupervisionConfig(flow_preset=args.flow_preset)
    settings = EdgeLabellingSettings(threads=args.threads, nice=args.nice, supervision=config)
    rows = [measure(p, settings) for p in args.logs]
    if args.json:
        print(json.dumps(rows, indent=1))
        return 0
    print("| log | drive s | pairs | edge wall / CPU s | worker wall / CPU s "
          "| edge CPU per drive s | shard / log bytes | equal |")  # fmt: skip
    print("| --- | ---: | ---: | --- | --- | ---: | --- | --- |")
    for r in rows:
        ratio = r["shard_bytes"] / r["log_bytes"]
        print(f"| {r['log']} | {r['drive_s']} | {r['pairs']} | {r['edge_wall_s']} / "
              f"{r['edge_cpu_s']} | {r['worker_wall_s']} / {r['worker_cpu_s']} | "
              f"{r['edge_cpu_per_drive_s']} | {r['shard_bytes']:,} / {r['log_bytes']:,} "
              f"({ratio:.1%}) | {r['equal_to_worker']} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
