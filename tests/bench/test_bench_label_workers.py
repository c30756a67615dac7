"""``bench/bench_label_workers.py``: a real worker on an empty queue measures the process's start
(no job done), and the ``--compare`` table gives the CPU per drive second with and without it."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import pytest

from tests.bench.modules import bench_module


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("bench_label_workers")


def test_a_worker_on_an_empty_queue_does_no_job_and_costs_its_start(
    bench: ModuleType, tmp_path: Path
) -> None:
    bench.build_queue(tmp_path, [])
    run = bench.run_workers(tmp_path, 1)
    assert run["jobs"] == {"queued": 0, "running": 0, "done": 0, "failed": 0}
    assert [w["done"] for w in run["workers"]] == [0]
    assert [w["idle"] for w in run["workers"]] == [1]
    assert run["cpu_s"] > 0.0  # the interpreter, imports, settings, catalog and store


def test_the_compare_table_takes_the_start_out_of_the_cpu_per_drive_second(
    bench: ModuleType,
) -> None:
    run = {"wall_s": 30.0, "cpu_s": 20.0, "start_cpu_s": 1.0, "jobs": {"done": 6},
           "load_after": "1.00 1.00 1.00"}  # fmt: skip
    result = {"drive_s": 40.0, "compare": [{"code": "old", "repeat": 1, **run}]}
    row = bench.compare_rows(result)[-1]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells == ["old", "1", "30.0", "0.750", "20.0", "0.500", "1.00", "0.475", "6",
                     "1.00 1.00 1.00"]  # fmt: skip
