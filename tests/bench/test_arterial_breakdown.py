"""``bench/arterial_breakdown.py`` averages flow errors per range bin and truth class, and shows
each bin's share of the points."""

from __future__ import annotations

import math
from types import ModuleType

import numpy as np
import pytest

from tests.bench.modules import bench_module


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("arterial_breakdown")


def test_bins_are_named_with_the_last_open(bench: ModuleType) -> None:
    assert bench.bin_names((0.0, 20.0, 40.0)) == ["0-20 m", "20-40 m", "40+ m"]


def test_each_cell_averages_its_bin_and_class(bench: ModuleType) -> None:
    err = np.array([1.0, 3.0, 10.0, 0.5, 0.7])
    rng = np.array([5.0, 15.0, 25.0, 30.0, 99.0])
    moving = np.array([False, True, True, False, False])
    cells = {(c.bin, c.motion): c for c in bench.binned("m", err, rng, moving, (0.0, 20.0, 40.0))}
    assert cells[("0-20 m", "all")].epe_m == pytest.approx(2.0)
    assert cells[("0-20 m", "static")].epe_m == pytest.approx(1.0)
    assert cells[("0-20 m", "moving")].epe_m == pytest.approx(3.0)
    assert cells[("20-40 m", "moving")].points == 1
    assert cells[("20-40 m", "all")].share == pytest.approx(0.4)
    assert cells[("40+ m", "static")].epe_m == pytest.approx(0.7)
    empty = cells[("40+ m", "moving")]
    assert empty.points == 0
    assert math.isnan(empty.epe_m)


def test_markdown_has_a_row_per_source_and_class(bench: ModuleType) -> None:
    err, rng = np.array([1.0, 2.0]), np.array([10.0, 50.0])
    moving = np.array([True, False])
    cells = bench.binned("a", err, rng, moving, (0.0, 20.0)) + bench.binned(
        "b", err, rng, moving, (0.0, 20.0)
    )
    rows = bench.markdown(cells, (0.0, 20.0)).splitlines()
    assert len(rows) == 2 + 2 * 3
    assert rows[2] == "| a | all | 1.000 (50.0 %) | 2.000 (50.0 %) |"
    assert rows[4] == "| a | moving | 1.000 (50.0 %) | nan (0.0 %) |"
