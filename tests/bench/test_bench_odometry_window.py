"""bench_odometry.py --window: the metrics of one stretch of the log only."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from tests.bench.modules import bench_module


def test_the_window_is_handed_to_evaluate_in_nanoseconds_from_the_log_start(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import odometry.pipeline
    import odometry.pipeline.evaluation
    import shared.logs

    bench = bench_module("bench_odometry")
    start_ns = 1_700_000_000_000_000_000
    log = SimpleNamespace(duration_s=20.0, start_ns=start_ns)
    vio = SimpleNamespace(init_mode="moving", t_ns=np.array([start_ns + 5_000_000_000]))
    result = SimpleNamespace(timings={}, vio=vio, degraded=[])
    seen: list[object] = []

    def evaluate(res: object, gt_t: object, gt_T: object, window: object = None) -> dict:
        seen.append(window)
        return {}

    monkeypatch.setattr(shared.logs, "read_log", lambda path: log)
    monkeypatch.setattr(odometry.pipeline, "run_odometry", lambda *a, **k: result)
    monkeypatch.setattr(odometry.pipeline.evaluation, "evaluate", evaluate)
    monkeypatch.setattr(odometry.pipeline.evaluation, "load_ground_truth", lambda p: (0, 0))
    (tmp_path / "x.gt.npz").write_bytes(b"")
    whole = bench.bench_log(tmp_path / "x.mcap", None, None, None)
    part = bench.bench_log(tmp_path / "x.mcap", None, None, None, False, (8.2, 20.0))
    assert seen == [None, (start_ns + 8_200_000_000, start_ns + 20_000_000_000)]
    assert "window_s" not in whole
    assert part["window_s"] == [8.2, 20.0]
    assert part["vio_start_s"] == 5.0
