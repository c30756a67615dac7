"""Labelling workers on a queue: one worker against two at once, and speed against real time.

    python bench/bench_label_workers.py [--logs 6] [--seconds 8] [--scenario urban-car]
                                        [--seed 700] [--cache DIR] [--json]
                                        [--compare CHECKOUT [--repeat 2]]

Simulates ``--logs`` drives (seeds ``--seed``, ``--seed``+1, ...; cached in ``--cache``), then for
each run builds a fresh SQLite catalog and file store holding those logs, queues one labelling
job per log and starts real ``visc label --worker --until-empty`` processes (each with one
OpenCV/BLAS/torch thread, so two workers use two cores): (a) one worker for the whole queue,
(b) two workers at once on a fresh copy. Reports wall time, the real-time factor (seconds of
drive labelled per wall second; above 1 is faster than real time), the workers' CPU seconds
(user + system, which other load on the machine does not inflate much; drive seconds per CPU
second is the real-time factor one worker would have on a core of its own), the 2-vs-1 speed-up,
the jobs each worker did and the load average. Each worker runs the odometry pipeline (VIO) itself,
as in production. Prints a Markdown table (``--json``: one object).

``--compare CHECKOUT`` measures one worker of another checkout of the repository (e.g. an older
commit in ``git worktree add /tmp/old COMMIT``; its packages are imported from there through
``PYTHONPATH``, with this virtual environment) against one worker of this one, alternating
``--repeat`` times on fresh queues of the same logs, instead of the 1-vs-2 runs. After each
such run a worker of the same code is started on an empty queue: its CPU seconds are the
process's start (imports, settings, catalog and store), paid once per worker process and not per
job, and the table gives the CPU per drive second without it beside the one with it.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from shared.catalog import LogRecord, open_catalog
from shared.config import CatalogSettings
from shared.logs import read_log
from shared.store import FileStore, log_key
from sim import make_config, simulate_drive

KEY_HEX = "33" * 32
MOVING_MS = 1.0  # a drive's second counts as moving above this truth speed
THREAD_ENV = (
    "OMP_NUM_THREADS",
    "OPENBLAS_NUM_THREADS",
    "MKL_NUM_THREADS",
    "OPENCV_FOR_THREADS_NUM",
)


def simulate(cache: Path, scenario: str, seconds: float, seeds: list[int]) -> list[Path]:
    """The drives' logs (simulated once into ``cache``)."""
    logs = []
    for seed in seeds:
        folder = cache / f"{scenario}-{seconds:g}s-{seed}"
        ready = folder / "ready"
        if not ready.exists():
            config = make_config(
                scenario=scenario, seconds=seconds, seed=seed, depth={"enabled": False}
            )
            result = simulate_drive(config, folder)
            ready.write_text(str(result.mcap))
        logs.append(Path(ready.read_text()))
    return logs


def labeler_version(code: Path | None) -> str:
    """The ``LABELER_VERSION`` of the checkout ``code`` (None: this one): its workers claim only
    jobs of their own version, so each side's queue is made for it."""
    if code is None:
        from supervision.config import LABELER_VERSION

        return LABELER_VERSION
    env = {**os.environ, "PYTHONPATH": str(code)}
    script = "from supervision.config import LABELER_VERSION; print(LABELER_VERSION)"
    out = subprocess.run(
        [sys.executable, "-c", script], env=env, cwd=code, capture_output=True, text=True,
        check=True,
    )  # fmt: skip
    return out.stdout.strip()


def build_queue(data: Path, logs: list[Path], version: str | None = None) -> None:
    """A fresh catalog and store under ``data`` with one queued job per log, for workers of
    labeler ``version`` (None: this checkout's)."""
    store = FileStore(data / "store")
    url = f"sqlite:///{data / 'catalog.sqlite'}"
    with open_catalog(CatalogSettings(url=url)) as catalog:
        vehicles = set()
        for path in logs:
            vehicle, log_id = path.parent.name, f"{path.stem}"
            if vehicle not in vehicles:
                catalog.add_vehicle(vehicle, KEY_HEX)
                vehicles.add(vehicle)
            info = store.put_file(log_key(vehicle, log_id), path)
            catalog.register_log(LogRecord(vehicle, log_id, info.key, info.sha256, info.size))
            catalog.enqueue_job(vehicle, log_id, labeler_version=version or labeler_version(None))


def run_workers(data: Path, count: int, code: Path | None = None) -> dict[str, Any]:
    """Start ``count`` workers at once on the queue in ``data``; wall time and their counts.
    ``code``: the checkout whose packages the workers import (None: this one)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("VISC_")}
    env.update(dict.fromkeys(THREAD_ENV, "1"))
    env["VISC_DATA_DIR"] = str(data)
    if code is not None:
        env["PYTHONPATH"] = str(code)
    cmd = [sys.executable, "-m", "visc", "label", "--worker", "--until-empty", "--json"]
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    started = time.perf_counter()
    procs = [
        subprocess.Popen(
            [*cmd, "--worker-id", f"bench-{count}-{i}"],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
            env=env,
            cwd=code,
        )
        for i in range(count)
    ]
    outs = [p.communicate()[0] for p in procs]
    wall = time.perf_counter() - started
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)
    if any(p.returncode != 0 for p in procs):
        raise SystemExit(f"a worker failed: exit codes {[p.returncode for p in procs]}")
    counts = [json.loads(out.strip().splitlines()[-1]) for out in outs]
    with open_catalog(CatalogSettings(url=f"sqlite:///{data / 'catalog.sqlite'}")) as catalog:
        jobs = catalog.job_counts()
    if jobs["queued"] or jobs["failed"]:  # a worker of another version claims nothing
        raise SystemExit(f"the workers left jobs undone: {jobs}")
    return {"wall_s": wall, "cpu_s": cpu, "workers": counts, "jobs": jobs}


def drive_seconds(path: Path) -> float:
    """Seconds between the log's first and last radar frames."""
    log = read_log(path, load_images=False)
    return (log.radar[-1].t_ns - log.radar[0].t_ns) / 1e9


def moving_seconds(path: Path, speed_ms: float = MOVING_MS) -> float | None:
    """Seconds of the drive at ``path`` in which the simulator's truth (``LOG.gt.npz`` beside
    the log) moves faster than ``speed_ms`` (each step counted at its two ends' mean speed);
    None for a log without that truth."""
    truth = path.with_suffix(".gt.npz")
    if not truth.exists():
        return None
    with np.load(truth) as gt:
        t = np.asarray(gt["body_t_ns"], np.int64)
        speed = np.linalg.norm(np.asarray(gt["body_velocity"], float), axis=1)
    step_s = np.diff(t) / 1e9
    return float(step_s[(speed[1:] + speed[:-1]) / 2 > speed_ms].sum())


def total_moving(logs: list[Path]) -> float | None:
    """The logs' moving seconds (:func:`moving_seconds`) together; None if one lacks truth."""
    seconds = [moving_seconds(p) for p in logs]
    return None if any(s is None for s in seconds) else float(sum(s or 0.0 for s in seconds))


def markdown(result: dict[str, Any]) -> str:
    """The table."""
    lines = [
        f"{result['logs']} × {result['seconds']} s {result['scenario']} logs "
        f"(seeds {result['seeds'][0]}–{result['seeds'][-1]}), {result['drive_s']:.1f} s of drive"
        f"{_moving_note(result.get('moving_s'))}; "
        f"load average before {result['load_before']}, after {result['load_after']}",
        "",
        "| workers | wall s | real-time factor | CPU s (all workers) | drive s per CPU s "
        "| jobs per worker | jobs done | speed-up |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    if "compare" in result:
        return "\n".join(lines[:2] + compare_rows(result))
    for n in ("1", "2"):
        run = result["runs"][n]
        per = "/".join(str(w["done"]) for w in run["workers"])
        speed = result["speedup"] if n == "2" else 1.0
        drive, wall, cpu = result["drive_s"], run["wall_s"], run["cpu_s"]
        lines.append(
            f"| {n} | {wall:.1f} | {drive / wall:.2f} | {cpu:.1f} | {drive / cpu:.2f} | "
            f"{per} | {run['jobs']['done']} | {speed:.2f} |"
        )
    return "\n".join(lines)


def _moving_note(moving: float | None) -> str:
    return "" if moving is None else f" ({moving:.1f} s of it moving, above {MOVING_MS:g} m/s)"


def compare_rows(result: dict[str, Any]) -> list[str]:
    """The table of a ``--compare`` run: one worker per row, in the order run."""
    lines = [
        "| code | run | wall s | wall s per drive s | CPU s | CPU s per drive s "
        "| start CPU s | CPU s per drive s without the start | CPU s per moving s without the "
        "start | jobs done | load after |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    drive, moving = result["drive_s"], result.get("moving_s")
    for run in result["compare"]:
        wall, cpu, start = run["wall_s"], run["cpu_s"], run["start_cpu_s"]
        per_moving = "—" if not moving else f"{(cpu - start) / moving:.3f}"
        lines.append(
            f"| {run['code']} | {run['repeat']} | {wall:.1f} | {wall / drive:.3f} "
            f"| {cpu:.1f} | {cpu / drive:.3f} | {start:.2f} | {(cpu - start) / drive:.3f} "
            f"| {per_moving} | {run['jobs']['done']} | {run['load_after']} |"
        )
    return lines


def compare(tmp: Path, logs: list[Path], other: Path, repeat: int) -> list[dict[str, Any]]:
    """One worker of ``other`` and one of this checkout, alternating, on fresh queues."""
    runs: list[dict[str, Any]] = []
    for i in range(repeat):
        for name, code in ((str(other), other), ("this checkout", None)):
            data = tmp / f"compare-{i}-{len(runs)}"
            build_queue(data, logs, labeler_version(code))
            run = run_workers(data, 1, code)
            load = " ".join(f"{x:.2f}" for x in os.getloadavg())
            empty = tmp / f"start-{i}-{len(runs)}"
            build_queue(empty, [])
            start = run_workers(empty, 1, code)["cpu_s"]
            runs.append({"code": name, "repeat": i + 1, "load_after": load, "start_cpu_s": start,
                         **run})  # fmt: skip
    return runs


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=int, default=6)
    parser.add_argument("--seconds", type=float, default=8.0)
    parser.add_argument("--scenario", default="urban-car")
    parser.add_argument("--seed", type=int, default=700)
    parser.add_argument("--cache", type=Path, help="where simulated logs are kept between runs")
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--compare", type=Path, help="another checkout: one worker each")
    parser.add_argument("--repeat", type=int, default=2, help="alternations of --compare")
    args = parser.parse_args()
    seeds = list(range(args.seed, args.seed + args.logs))
    with tempfile.TemporaryDirectory(prefix="bench-label-") as tmp:
        cache = args.cache or Path(tmp) / "sim"
        logs = simulate(cache, args.scenario, args.seconds, seeds)
        total = sum(drive_seconds(p) for p in logs)
        moving = total_moving(logs)
        load_before = " ".join(f"{x:.2f}" for x in os.getloadavg())
        if args.compare is not None:
            compared = compare(Path(tmp), logs, args.compare.resolve(), args.repeat)
            result: dict[str, Any] = {
                "scenario": args.scenario,
                "seconds": args.seconds,
                "logs": args.logs,
                "seeds": seeds,
                "drive_s": total,
                "moving_s": moving,
                "compare": compared,
                "load_before": load_before,
                "load_after": " ".join(f"{x:.2f}" for x in os.getloadavg()),
            }
            print(json.dumps(result, indent=2) if args.json else markdown(result))
            return 0
        runs = {}
        for n in (1, 2):
            data = Path(tmp) / f"run-{n}"
            build_queue(data, logs)
            runs[str(n)] = run_workers(data, n)
        load_after = " ".join(f"{x:.2f}" for x in os.getloadavg())
    result = {
        "scenario": args.scenario,
        "seconds": args.seconds,
        "logs": args.logs,
        "seeds": seeds,
        "drive_s": total,
        "moving_s": moving,
        "runs": runs,
        "speedup": runs["1"]["wall_s"] / runs["2"]["wall_s"],
        "load_before": load_before,
        "load_after": load_after,
    }
    print(json.dumps(result, indent=2) if args.json else markdown(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
