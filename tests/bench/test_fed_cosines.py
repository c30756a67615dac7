"""``bench/fed_cosines.py`` scores each honest round's cosines with its median, for the round and
for every subset one vehicle short, and reads a file store's rounds on the base they claim."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from shared.federated import dump_update
from shared.ids import sha256_bytes
from shared.store import FileStore
from tests.bench.modules import bench_module
from trainer.federated.robust import cosines_to_median


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("fed_cosines")


def round_of_four() -> tuple[dict[str, np.ndarray], dict[str, dict[str, np.ndarray]]]:
    rng = np.random.default_rng(5)
    base = {"w": rng.standard_normal((4, 5)).astype(np.float32)}
    step = rng.standard_normal((4, 5))
    updates = {f"car-{i}": {"w": (base["w"] + step + 0.3 * rng.standard_normal((4, 5)))
                            .astype(np.float32)} for i in range(1, 4)}  # fmt: skip
    updates["car-4"] = {"w": (base["w"] - step).astype(np.float32)}
    return base, updates


def test_a_round_is_scored_whole_and_one_vehicle_short(bench: ModuleType) -> None:
    base, updates = round_of_four()
    rows = bench.scored("r", base, updates)
    assert [(r.subset, len(r.vehicles)) for r in rows] == [(False, 4)] + [(True, 3)] * 4
    deltas = bench.flat_deltas(base, updates)
    np.testing.assert_allclose(rows[0].cosines, cosines_to_median(deltas))
    assert rows[0].lowest == pytest.approx(rows[0].cosines[3])
    assert rows[0].lowest < 0
    assert {frozenset(r.vehicles) for r in rows[1:]} == {
        frozenset(set(updates) - {v}) for v in updates
    }
    two = {k: updates[k] for k in ("car-1", "car-2")}
    assert len(bench.scored("r2", base, two)) == 1  # no subsets of one


def test_a_file_stores_round_is_read_on_the_base_its_updates_claim(
    bench: ModuleType, tmp_path: Path
) -> None:
    base, updates = round_of_four()
    store = FileStore(tmp_path / "store")
    data = dump_update(base)
    store.put_bytes("models/radar-flow/v1/model.safetensors", data)
    other = {"w": np.zeros((4, 5), np.float32)}
    store.put_bytes("models/radar-flow/v0/model.safetensors", dump_update(other))
    for vehicle, weights in updates.items():
        store.put_bytes(f"fed/r1/{vehicle}.safetensors", dump_update(weights),
                        metadata={"base-sha256": sha256_bytes(data)})  # fmt: skip
    [(name, got_base, got)] = list(bench.demo_rounds(tmp_path))
    assert name.endswith("/r1")
    np.testing.assert_array_equal(got_base["w"], base["w"])
    assert sorted(got) == sorted(updates)
    np.testing.assert_array_equal(got["car-4"]["w"], updates["car-4"]["w"])
