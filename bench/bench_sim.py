"""Simulation speed and log size: ``python bench/bench_sim.py [--seconds 60] [--repeat 1]``.

Runs the default drive of each scenario (camera 20 Hz, radar 10 Hz, IMU 100 Hz, depth sensor on)
pinned to one CPU core (``sched_setaffinity``; llvmpipe is already limited to one thread) and
reports drive-seconds simulated per wall-second and per CPU-second, the fixed start-up cost
(world, textures, OpenGL context: a 1 s drive), and the size per minute of drive of the MCAP
log and of each side file.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from sim import make_config, simulate_drive
from sim.textures import texture_stack


def _run(
    scenario: str, seconds: float, seed: int, out: Path
) -> tuple[float, float, dict[str, int]]:
    config = make_config(scenario=scenario, seconds=seconds, seed=seed)
    wall, cpu = time.perf_counter(), time.process_time()
    result = simulate_drive(config, out)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    sizes = {"mcap": result.mcap.stat().st_size, "gt": result.truth.stat().st_size}
    if result.depth is not None:
        sizes["depth"] = result.depth.stat().st_size
    return wall, cpu, sizes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--repeat", type=int, default=1, help="best of N")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--core", type=int, default=0, help="CPU core to pin to (-1: none)")
    parser.add_argument("--scenario", action="append", help="default: both")
    args = parser.parse_args()
    if args.core >= 0:
        os.sched_setaffinity(0, {args.core})
    texture_stack()  # drawn once per process; not part of any drive
    scenarios = args.scenario or ["urban-car", "campus-drone"]
    print(
        f"{args.seconds:g} s drives, one core, best of {args.repeat}, load {os.getloadavg()[0]:.1f}"
    )
    print(
        "| scenario | wall | CPU | drive-s / wall-s | drive-s / CPU-s | start-up (1 s drive) |"
        " MCAP MB/min | .gt.npz MB/min | .depth.npz MB/min |"
    )
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for scenario in scenarios:
        with tempfile.TemporaryDirectory() as tmp:
            start_wall, _, _ = _run(scenario, 1.0, args.seed, Path(tmp) / "warm")
            runs = [
                _run(scenario, args.seconds, args.seed, Path(tmp) / f"r{i}")
                for i in range(args.repeat)
            ]
        wall, cpu, sizes = min(runs, key=lambda r: r[0])
        per_min = {k: v / args.seconds * 60 / 1e6 for k, v in sizes.items()}
        print(
            f"| {scenario} | {wall:.1f} s | {cpu:.1f} s | {args.seconds / wall:.2f} | "
            f"{args.seconds / cpu:.2f} | {start_wall:.1f} s | {per_min['mcap']:.1f} | "
            f"{per_min['gt']:.1f} | {per_min.get('depth', 0.0):.1f} |",
            flush=True,
        )


if __name__ == "__main__":
    main()
