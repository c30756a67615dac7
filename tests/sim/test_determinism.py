"""Same seed, same bytes; rates, offsets and jitter as configured."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shared.ids import sha256_file
from shared.truth import load_truth
from sim import simulate_drive

from .conftest import short_config


def test_same_seed_same_bytes_and_another_seed_other_bytes(tmp_path: Path) -> None:
    runs = []
    for name, seed in (("a", 9), ("b", 9), ("c", 10)):
        r = simulate_drive(
            short_config(seconds=1.0, seed=seed, smoke={"density": 0.2}), tmp_path / name
        )
        runs.append([sha256_file(p) for p in (r.mcap, r.truth, r.depth) if p is not None])
    assert runs[0] == runs[1]
    assert all(a != c for a, c in zip(runs[0], runs[2], strict=True))


def test_rates_offset_and_jitter_follow_the_configuration(tmp_path: Path) -> None:
    config = short_config(
        seconds=1.0,
        imu={"rate_hz": 400},
        radar={"rate_hz": 20.0},
        timing={"radar_time_offset_ns": 25_000_000},
        depth={"enabled": False},
    )
    r = simulate_drive(config, tmp_path)
    assert r.depth is None
    assert r.imu_samples == 400
    assert r.radar_frames == 20
    truth = load_truth(r.truth)
    offset = truth["radar_t_ns"] - truth["radar_capture_t_ns"]
    assert (offset == 25_000_000).all()
    period = np.diff(truth["camera_t_ns"]) * 1e-9
    assert 0.0 < period.std() < 0.002  # jittered, still ordered
