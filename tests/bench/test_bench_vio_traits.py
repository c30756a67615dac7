"""``bench/bench_vio_traits.py`` finds the first motion in the truth, tells a standstill start
from a late one, divides each row by its own drive's clear row and reuses drives on disk."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from tests.bench.modules import bench_module


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("bench_vio_traits")


def test_first_motion_is_the_first_truth_sample_faster_than_the_threshold(
    bench: ModuleType,
) -> None:
    start = 1_700_000_000_000_000_000
    t = start + np.arange(0, 5_000_000_000, 100_000_000, dtype=np.int64)
    v = np.zeros((len(t), 3))
    v[20:, 0] = np.linspace(0.01, 2.0, len(t) - 20)  # creeps at 1 cm/s, then accelerates
    moving = int(np.flatnonzero(v[:, 0] > bench.MOVING_SPEED)[0])
    assert moving > 20
    assert bench.first_motion_s(t, v, start) == pytest.approx(moving * 0.1)
    assert bench.first_motion_s(t, np.zeros_like(v), start) == pytest.approx(4.9)


def test_a_start_is_timed_from_the_first_motion_negative_before_it(bench: ModuleType) -> None:
    assert bench.start_after_motion(0.0, 2.1) == pytest.approx(-2.1)
    assert bench.start_after_motion(3.25, 2.1) == pytest.approx(1.15)
    assert bench.start_after_motion(0.0, 0.0) == pytest.approx(0.0)


def test_each_row_is_divided_by_the_clear_row_of_its_drive_and_doppler_setting(
    bench: ModuleType,
) -> None:
    def row(drive: str, traits: str, doppler: bool, rte: float, ate: float) -> object:
        return bench.TraitRow(drive, traits, doppler, 2.0, "static", 0.0, -2.0, rte, ate, 0.1)

    rows = [
        row("urban-car-601", "clear", True, 0.001, 0.02),
        row("urban-car-601", "clear", False, 0.002, 0.10),
        row("urban-car-601", "lens", True, 0.002, 0.03),
        row("urban-car-601", "lens", False, 0.001, 0.20),
        row("campus-drone-611", "sparse", True, 0.004, 0.05),
    ]
    out = bench.with_clear_ratios(rows)
    assert (out[0].rte_vs_clear, out[0].ate_vs_clear) == (1.0, 1.0)
    assert (out[2].rte_vs_clear, out[2].ate_vs_clear) == (2.0, 1.5)
    assert (out[3].rte_vs_clear, out[3].ate_vs_clear) == (0.5, 2.0)
    assert out[4] == rows[4]  # no clear drive of its own: no ratio
    table = bench.markdown(out).splitlines()
    assert len(table) == 2 + len(rows)
    assert "| urban-car-601 | lens | no | static, 0.00 s | -2.00 | 1.00 | 0.200 |" in table[5]
    assert table[5].endswith("| 0.50 / 2.00 |")
    late = replace(out[4], init_mode="moving", vio_start_s=1.5, start_after_motion_s=1.5)
    assert "| moving, 1.50 s | +1.50 |" in bench.markdown([late])


def test_a_drive_that_cannot_start_is_a_failed_row_with_its_error(bench: ModuleType) -> None:
    error = "odometry.vio.errors.InitializationError: x.mcap: could not initialise"
    failed = bench.TraitRow("campus-drone-611", "lines", False, 0.0, error=error)
    clear = bench.TraitRow(
        "campus-drone-611", "clear", False, 0.0, "moving", 0.5, 0.5, 1e-3, 0.1, 0.2
    )
    out = bench.with_clear_ratios([clear, failed])
    assert out[1] == failed  # nothing to divide
    line = bench.markdown(out).splitlines()[-1]
    assert line.startswith("| campus-drone-611 | lines | no | **failed** (InitializationError) |")
    assert line.count("–") == 5


def test_a_drive_already_on_disk_is_used_as_it_is(bench: ModuleType, tmp_path: Path) -> None:
    log = tmp_path / "urban-car-601-lens" / "sim-car-000" / "urban-car-s601-000.mcap"
    log.parent.mkdir(parents=True)
    log.write_bytes(b"not simulated again")
    assert bench.drive_log(tmp_path, "urban-car", 601, "lens", 20.0) == log
    assert log.read_bytes() == b"not simulated again"


def test_the_sets_are_bench_odometry_trait_names(bench: ModuleType) -> None:
    odometry = bench_module("bench_odometry")
    names = {"lines", *odometry.TRAITS}
    assert set(bench.SETS) >= {"clear", "lines", "gyro-bias", "imu", "sparse", "lens"}
    assert all(set(traits) <= names for traits in bench.SETS.values())
    assert bench.SETS["rolling-blur"] == ("rolling", "blur")


def test_bench_odometry_causal_runs_the_papers_causal_vio_with_the_settings_doppler(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    import odometry.pipeline
    import shared.logs
    from odometry.settings import OdometrySettings

    odometry_bench = bench_module("bench_odometry")
    seen: list[OdometrySettings] = []

    class RanError(Exception):
        pass

    def run(log: object, settings: OdometrySettings, odometer: object = None) -> None:
        seen.append(settings)
        raise RanError

    class Log:
        duration_s = 1.0

    monkeypatch.setattr(shared.logs, "read_log", lambda path: Log())
    monkeypatch.setattr(odometry.pipeline, "run_odometry", run)
    monkeypatch.setenv("VISC_LABELER__ODOMETRY__USE_DOPPLER", "false")
    for causal in (False, True):
        with pytest.raises(RanError):
            odometry_bench.bench_log(tmp_path / "x.mcap", None, None, None, causal)
    labeler, causal_run = seen
    assert not labeler.vio.causal_output
    assert labeler.vio.final_batch_iterations > 0
    assert causal_run.vio.causal_output
    assert causal_run.vio.final_batch_iterations == 0
    assert not causal_run.use_doppler
    assert causal_run.vio.imu.accel_bias_prior_sigma == 0.05  # the no-Doppler window's prior
