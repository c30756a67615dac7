"""What a scrape of the labeler's queue gauges and one ``/readyz`` cost the catalog.

    python bench/bench_labeler_metrics.py [--jobs 100000] [--running 16] [--repeat 7]
                                          [--postgres URL | --postgres-local] [--json]

Fills a fresh SQLite catalog (and, with ``--postgres URL``, an empty PostgreSQL database;
``--postgres-local``: a throw-away local server, as the tests start one) with
``--jobs`` done jobs and ``--running`` running ones (one per live worker), then times one
refresh of the worker's queue gauges (``labeler/worker/metrics.py``: counts of the open states
and the running leases) against ``Catalog.job_counts`` (every state, the whole history), and
one catalog readiness check, median of ``--repeat`` runs each. Prints a Markdown table
(``--json``: one object).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from labeler.worker import LabelerMetrics
from shared.catalog import Catalog, open_catalog
from shared.config import CatalogSettings
from shared.health import catalog_check

VEHICLE = "bench-car"


def fill(catalog: Catalog, jobs: int, running: int) -> None:
    """``jobs`` done jobs and ``running`` running ones, inserted in one transaction each."""
    catalog.add_vehicle(VEHICLE, "44" * 32)
    now = time.time()
    with catalog.backend.transaction() as tx:
        for i in range(jobs + running):
            log = f"log-{i:08d}"
            tx.execute(
                "INSERT INTO logs (vehicle_id, log_id, object_key, sha256, size_bytes, "
                "duration_s, start_ns, end_ns, state, created_at) "
                "VALUES (?, ?, ?, ?, 1, 1.0, 0, 1, 'stored', ?)",
                (VEHICLE, log, f"logs/{VEHICLE}/{log}.mcap", "0" * 64, now),
            )
    with catalog.backend.transaction() as tx:
        for i in range(jobs + running):
            state, owner, expires = ("done", None, None) if i < jobs else ("running", "w", now + 60)
            tx.execute(
                "INSERT INTO label_jobs (vehicle_id, log_id, labeler_version, state, attempts, "
                "max_attempts, lease_owner, lease_expires_at, created_at, updated_at) "
                "VALUES (?, ?, 'v1', ?, 1, 3, ?, ?, ?, ?)",
                (VEHICLE, f"log-{i:08d}", state, owner, expires, now, now),
            )


def median_ms(call: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        call()
        times.append((time.perf_counter() - started) * 1000)
    return statistics.median(times)


def measure(url: str, jobs: int, running: int, repeat: int) -> dict[str, Any]:
    with open_catalog(CatalogSettings(url=url)) as catalog:
        fill(catalog, jobs, running)
        metrics = LabelerMetrics()
        metrics.watch(catalog, refresh_s=0.0)  # every collection reads the catalog
        assert metrics.value("visc_labeler_queue_jobs", state="running") == running
        scrape = median_ms(lambda: list(metrics.registry.collect()), repeat)
        counts = median_ms(catalog.job_counts, repeat)
        ready = median_ms(catalog_check(catalog), repeat)
        return {"backend": catalog.backend.dialect.name, "jobs": jobs, "running": running,
                "refresh_ms": round(scrape, 2), "job_counts_ms": round(counts, 2),
                "readyz_catalog_ms": round(ready, 3)}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=100_000)
    parser.add_argument("--running", type=int, default=16)
    parser.add_argument("--repeat", type=int, default=7)
    parser.add_argument("--postgres", help="URL of an empty PostgreSQL database")
    parser.add_argument(
        "--postgres-local", action="store_true", help="start a throw-away local PostgreSQL"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench-labeler-metrics-") as tmp:
        url = f"sqlite:///{Path(tmp) / 'catalog.sqlite'}"
        rows.append(measure(url, args.jobs, args.running, args.repeat))
    if args.postgres:
        rows.append(measure(args.postgres, args.jobs, args.running, args.repeat))
    elif args.postgres_local:
        sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
        from tests.servers.postgres import start_postgres

        server = start_postgres()
        try:
            url = server.create_database("bench_labeler_metrics")
            rows.append(measure(url, args.jobs, args.running, args.repeat))
        finally:
            server.stop()
    load = os.getloadavg()[0]
    if args.json:
        print(json.dumps({"rows": rows, "load_average_1m": round(load, 2)}, indent=1))
        return
    print("| backend | done jobs | running | queue refresh (ms) | job_counts (ms) | "
          "/readyz catalog check (ms) |")  # fmt: skip
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['backend']} | {r['jobs']} | {r['running']} | {r['refresh_ms']} | "
              f"{r['job_counts_ms']} | {r['readyz_catalog_ms']} |")  # fmt: skip
    print(f"\nload average (1 min): {load:.2f}")


if __name__ == "__main__":
    main()
