"""Where a labelling worker's CPU goes: CPU seconds per drive second for each stage of
:func:`supervision.label_drive`, in this process on one thread.

    OMP_NUM_THREADS=1 python bench/bench_label_stages.py LOG.mcap... [--repeat 1] [--json]

Each stage function that ``label_drive`` calls is wrapped with a CPU clock
(``time.process_time``: user + system of this process, which other load on a shared machine
inflates far less than wall time): reading the log, the odometry pipeline (radar evidence, KLT
front end, VIO, IMU baseline, the rest) and supervision extraction (of which DIS optical flow,
the tracked movers' fit, :func:`supervision.tracking.tracked_pairs`, and the images' texture
masks, :func:`supervision.sources.texture_mask`; "supervision without DIS" includes the last
two).
The logs are labelled exactly as the worker labels them. Prints a Markdown table (``--json``:
one object) with the load average before and after.

``--compare CHECKOUT [--rounds 2]`` measures another checkout of the repository (e.g. an older
commit in ``git worktree add /tmp/old COMMIT``, imported from there through ``PYTHONPATH`` with
this virtual environment) and this one, each in its own process, alternating ``--rounds``
times, and prints one column per run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2

import odometry.pipeline.run as odometry_run
import supervision.drive as drive_module
import supervision.extract as extract_module
import supervision.sources as sources_module
from shared.logs import read_log

#: (stage, module, attribute): what is timed, in the order of the table.
STAGES: tuple[tuple[str, Any, str], ...] = (
    ("read log", drive_module, "read_log"),
    ("odometry", drive_module, "odometry_run"),
    ("  radar evidence", odometry_run, "radar_evidence"),
    ("  KLT front end", odometry_run, "track_images"),
    ("  VIO", odometry_run, "estimate_trajectory"),
    ("  IMU baseline", odometry_run, "imu_baseline"),
    ("supervision", drive_module, "label_log"),
    ("  DIS optical flow", extract_module, "dense_flow"),
    ("  tracked movers", extract_module, "tracked_pairs"),
    ("  texture masks", sources_module, "texture_mask"),
)


def timed(totals: dict[str, float], stage: str, func: Callable[..., Any]) -> Callable[..., Any]:
    """``func`` adding its CPU seconds to ``totals[stage]``."""

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        started = time.process_time()
        try:
            return func(*args, **kwargs)
        finally:
            totals[stage] += time.process_time() - started

    return wrapper


def drive_seconds(path: Path) -> float:
    """Seconds between the log's first and last radar frames."""
    log = read_log(path, load_images=False)
    return (log.radar[-1].t_ns - log.radar[0].t_ns) / 1e9


def measure(logs: list[Path], repeat: int) -> dict[str, Any]:
    """CPU seconds per stage over ``repeat`` passes of labelling every log."""
    totals = dict.fromkeys([name for name, _, _ in STAGES], 0.0)
    for name, module, attr in STAGES:
        setattr(module, attr, timed(totals, name, getattr(module, attr)))
    drive_s = repeat * sum(drive_seconds(path) for path in logs)
    started = time.process_time()
    for _ in range(repeat):
        for path in logs:
            drive_module.label_drive(path)
    total = time.process_time() - started
    rows = {name: cpu / drive_s for name, cpu in totals.items()}
    parts = ("  radar evidence", "  KLT front end", "  VIO", "  IMU baseline")
    rows["  odometry, the rest"] = rows["odometry"] - sum(rows[k] for k in parts)
    rows["  supervision without DIS"] = rows["supervision"] - rows["  DIS optical flow"]
    return {"drive_s": drive_s, "cpu_s": total, "cpu_per_drive_s": total / drive_s, "stages": rows}


def markdown(result: dict[str, Any]) -> str:
    """The table."""
    order = [name for name, _, _ in STAGES]
    order.insert(order.index("supervision"), "  odometry, the rest")
    order.append("  supervision without DIS")
    lines = [
        f"{result['drive_s']:.1f} s of drive; load average before {result['load_before']}, "
        f"after {result['load_after']}",
        "",
        "| stage | CPU s per drive s |",
        "| --- | --- |",
    ]
    lines += [f"| {name.strip()} | {result['stages'][name]:.3f} |" for name in order]
    lines.append(f"| **all (label_drive)** | **{result['cpu_per_drive_s']:.3f}** |")
    return "\n".join(lines)


def compare(logs: list[Path], other: Path, rounds: int, repeat: int) -> list[dict[str, Any]]:
    """Alternating runs of ``other``'s code and this checkout's, each a fresh process."""
    script = Path(__file__).resolve()
    here = script.parents[1]
    runs = []
    for i in range(rounds):
        for name, code in (("before", other), ("after", here)):
            env = {**os.environ, "PYTHONPATH": str(code), "OMP_NUM_THREADS": "1"}
            paths = [str(p.resolve()) for p in logs]
            cmd = [sys.executable, str(script), *paths, "--repeat", str(repeat), "--json"]
            out = subprocess.run(cmd, env=env, cwd=code, check=True, capture_output=True, text=True)
            runs.append({"code": name, "checkout": str(code), "round": i + 1,
                         **json.loads(out.stdout)})  # fmt: skip
    return runs


def compare_markdown(runs: list[dict[str, Any]]) -> str:
    """One column per run of :func:`compare`."""
    order = [name for name, _, _ in STAGES]
    order.insert(order.index("supervision"), "  odometry, the rest")
    order.append("  supervision without DIS")
    heads = [f"{run['code']}, run {run['round']}" for run in runs]
    lines = [
        f"{runs[0]['drive_s']:.1f} s of drive per run; before = {runs[0]['checkout']}",
        "",
        "| stage | " + " | ".join(heads) + " |",
        "| --- " * (len(runs) + 1) + "|",
    ]
    for name in order:
        cells = " | ".join(f"{run['stages'][name]:.3f}" for run in runs)
        lines.append(f"| {name.strip()} | {cells} |")
    cells = " | ".join(f"**{run['cpu_per_drive_s']:.3f}**" for run in runs)
    lines.append(f"| **all (label_drive)** | {cells} |")
    lines.append("| load average before | " + " | ".join(r["load_before"] for r in runs) + " |")
    return "\n".join(lines)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", type=Path, nargs="+")
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--compare", type=Path, help="another checkout, alternating with this")
    parser.add_argument("--rounds", type=int, default=2, help="alternations of --compare")
    args = parser.parse_args()
    if args.compare is not None:
        runs = compare(args.logs, args.compare.resolve(), args.rounds, args.repeat)
        print(json.dumps(runs, indent=2) if args.json else compare_markdown(runs))
        return 0
    cv2.setNumThreads(1)
    load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
    result = measure(args.logs, args.repeat)
    result["load_before"] = load_before
    result["load_after"] = " ".join(f"{x:.2f}" for x in os.getloadavg())
    print(json.dumps(result, indent=2) if args.json else markdown(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
