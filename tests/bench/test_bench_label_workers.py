"""``bench/bench_label_workers.py``: a real worker on an empty queue measures the process's start
(no job done), the ``--compare`` table gives the CPU per drive second with and without it and per
moving second, and a drive's moving seconds come from the simulator's truth."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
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
    result = {"drive_s": 40.0, "moving_s": 19.0, "compare": [{"code": "old", "repeat": 1, **run}]}
    row = bench.compare_rows(result)[-1]
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells == ["old", "1", "30.0", "0.750", "20.0", "0.500", "1.00", "0.475", "1.000", "6",
                     "1.00 1.00 1.00"]  # fmt: skip
    result["moving_s"] = None  # logs without the simulator's truth
    assert "| — |" in bench.compare_rows(result)[-1]


def _truth(path: Path, speeds: list[float]) -> Path:
    """A log path with a simulator truth beside it: one sample a second at these speeds."""
    t_ns = np.arange(len(speeds), dtype=np.int64) * 1_000_000_000 + 5
    velocity = np.zeros((len(speeds), 3))
    velocity[:, 1] = speeds
    np.savez(path.with_suffix(".gt.npz"), body_t_ns=t_ns, body_velocity=velocity)
    return path


def test_a_drive_moves_in_the_steps_whose_mean_truth_speed_passes_the_limit(
    bench: ModuleType, tmp_path: Path
) -> None:
    # a standstill start, then 2 m/s: the step from 0 to 2 m/s averages 1 m/s, not above
    log = _truth(tmp_path / "drive.mcap", [0, 0, 0, 0, 2, 2, 2, 2, 2, 2, 2])
    assert bench.moving_seconds(log) == pytest.approx(6.0)
    assert bench.moving_seconds(log, 0.5) == pytest.approx(7.0)


def test_moving_seconds_add_up_and_are_unknown_without_truth(
    bench: ModuleType, tmp_path: Path
) -> None:
    a = _truth(tmp_path / "a.mcap", [3, 3, 3])
    b = _truth(tmp_path / "b.mcap", [0, 0, 3, 3])
    assert bench.total_moving([a, b]) == pytest.approx(4.0)  # 2 s + 2 s (0 -> 3 m/s averages 1.5)
    assert bench.moving_seconds(tmp_path / "c.mcap") is None
    assert bench.total_moving([a, tmp_path / "c.mcap"]) is None


def test_each_sides_queue_is_made_for_its_own_labeler_version(
    bench: ModuleType, tmp_path: Path
) -> None:
    from shared.catalog import open_catalog
    from shared.config import CatalogSettings
    from supervision.config import LABELER_VERSION

    other = tmp_path / "old-checkout"
    (other / "supervision").mkdir(parents=True)
    (other / "supervision" / "__init__.py").write_text("")
    (other / "supervision" / "config.py").write_text('LABELER_VERSION = "v-old"\n')
    assert bench.labeler_version(other) == "v-old"  # read from that checkout, not imported here
    assert bench.labeler_version(None) == LABELER_VERSION
    log = tmp_path / "logs" / "car-1" / "drive.mcap"
    log.parent.mkdir(parents=True)
    log.write_bytes(b"not parsed here")
    bench.build_queue(tmp_path / "q", [log], "v-old")
    with open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'q' / 'catalog.sqlite'}")) as c:
        assert c.claim_job("w", labeler_version=LABELER_VERSION) is None
        job = c.claim_job("w", labeler_version="v-old")
    assert job is not None
    assert job.labeler_version == "v-old"
