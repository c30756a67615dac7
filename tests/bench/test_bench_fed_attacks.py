"""The attacks of ``bench/bench_fed_attacks.py`` are what their names say, and the round's
default aggregation names the attacker of each that it can tell apart from an honest update."""

from __future__ import annotations

from types import ModuleType

import numpy as np
import pytest

from shared.federated import dump_update
from shared.ids import sha256_bytes
from tests.bench.modules import bench_module
from trainer.federated import RoundRules, VehicleUpdate, aggregate

Weights = dict[str, np.ndarray]
#: Large enough that the round's hard cap never decides: the screens must.
NO_CAP = 1e9


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("bench_fed_attacks")


def flat(base: Weights, weights: Weights) -> np.ndarray:
    return np.concatenate([(weights[k].astype(np.float64) - base[k]).ravel() for k in sorted(base)])


@pytest.fixture
def fleet() -> tuple[Weights, list[VehicleUpdate], VehicleUpdate]:
    """A base, four honest updates that agree (a shared step plus a little of their own), and
    the fourth vehicle's update to the previous round (built on another base)."""
    rng = np.random.default_rng(3)
    base = {"a": rng.standard_normal((6, 5)).astype(np.float32),
            "b": rng.standard_normal(7).astype(np.float32)}  # fmt: skip
    step = {k: 0.01 * rng.standard_normal(v.shape) for k, v in base.items()}
    honest = [
        VehicleUpdate(f"car-{i}", 32, {k: (v + step[k] + 0.002 * rng.standard_normal(v.shape))
                                       .astype(np.float32) for k, v in base.items()})
        for i in range(1, 5)
    ]  # fmt: skip
    old = {k: (v - step[k]).astype(np.float32) for k, v in base.items()}
    stale = VehicleUpdate(
        "car-4", 32, {k: (v + step[k]).astype(np.float32) for k, v in old.items()}
    )
    return base, honest, stale


def test_each_attack_is_the_update_its_name_says(
    bench: ModuleType, fleet: tuple[Weights, list[VehicleUpdate], VehicleUpdate]
) -> None:
    base, honest, stale = fleet
    own = honest[-1]
    made = bench.attacks(base, own, stale, "ab" * 32)
    d = flat(base, dict(own.weights))
    assert np.allclose(flat(base, made["sign-flipped"].weights), -d, atol=1e-6)
    assert np.allclose(flat(base, made["scaled x10"].weights), 10 * d, atol=1e-5)
    assert np.allclose(flat(base, made["scaled x100"].weights), 100 * d, atol=1e-4)
    noises = (("random noise (x1 its delta's norm)", 1), ("random noise (x2)", 2),
              ("random noise (x5)", 5), ("random noise (x50)", 50))  # fmt: skip
    for name, times in noises:
        assert np.linalg.norm(flat(base, made[name].weights)) == pytest.approx(
            times * np.linalg.norm(d), rel=1e-4
        )
    again = bench.attacks(base, own, stale, "ab" * 32)["random noise (x50)"]
    assert all(
        np.array_equal(again.weights[k], made["random noise (x50)"].weights[k]) for k in base
    )  # fmt: skip (seeded)
    nan = made["NaN"].weights
    assert sum(int(np.isnan(v).sum()) for v in nan.values()) == 1
    undeclared = made["stale base (no base claim, as today's wire)"]
    declared = made["stale base (claims its base's sha256)"]
    assert undeclared.weights is stale.weights
    assert undeclared.base_sha256 is None
    assert declared.base_sha256 == "ab" * 32
    assert {u.vehicle for u in made.values()} == {own.vehicle}
    assert all(u.weights[k].dtype == base[k].dtype for u in made.values() for k in base)
    folders = {bench.slug(name) for name in made}
    assert len(folders) == len(made)  # each attack's checkpoint has its own folder
    assert bench.slug("random noise (x1 its delta's norm)") == "random-noise-x1-its-delta-s-norm"


@pytest.mark.parametrize(
    "attack",
    ["sign-flipped", "scaled x10", "scaled x100", "random noise (x1 its delta's norm)",
     "random noise (x2)", "random noise (x5)", "random noise (x50)",
     "stale base (no base claim, as today's wire)", "stale base (claims its base's sha256)",
     "NaN"],
)  # fmt: skip
def test_the_default_aggregation_names_the_attacker_and_keeps_the_honest_three(
    bench: ModuleType, fleet: tuple[Weights, list[VehicleUpdate], VehicleUpdate], attack: str
) -> None:
    base, honest, stale = fleet
    round_base = sha256_bytes(dump_update(base))
    bad = bench.attacks(base, honest[-1], stale, "cd" * 32)[attack]
    _, summary = aggregate(base, [*honest[:-1], bad], NO_CAP, RoundRules().aggregation,
                           base_sha256=round_base)  # fmt: skip
    said = bench.named(summary.to_dict(), "car-4")
    assert said.startswith("refused: "), said
    assert summary.vehicles == ("car-1", "car-2", "car-3")


def test_the_attackers_cosine_with_the_median_is_what_the_direction_screen_sees(
    bench: ModuleType, fleet: tuple[Weights, list[VehicleUpdate], VehicleUpdate]
) -> None:
    base, honest, stale = fleet
    made = bench.attacks(base, honest[-1], stale, "ab" * 32)
    assert bench.attacker_cosine(base, honest) > 0.5
    assert bench.attacker_cosine(base, [*honest[:-1], made["sign-flipped"]]) < 0
    assert bench.attacker_cosine(base, [*honest[:-1], made["NaN"]]) is None
    assert bench.named({"refused": {}, "clipped": {}}, "car-4") == ""


def test_the_table_gives_each_rounds_ratio_to_the_honest_round_and_the_2_percent_verdict(
    bench: ModuleType,
) -> None:
    held = {name: {"epe_m": epe, "acc_r": 0.7, "miou": 0.6}
            for name, epe in (("honest", 0.1400), ("close", 0.1420), ("far", 0.1500))}  # fmt: skip
    names = {"honest": "", "close": "refused: outlier", "far": ""}
    text = bench.table(held, names, {"honest": 0.69, "close": None, "far": 0.2}, "honest")
    rows = {line.split(" | ")[0].strip("| "): line for line in text.splitlines()[2:]}
    assert "| 1.0143 | yes |" in rows["close"]
    assert "refused: outlier" in rows["close"]
    assert "| 1.0714 | **no** |" in rows["far"]
    assert rows["far"].endswith("| not named |")
    assert "| 0.690 |" in rows["honest"]
    assert "| – |" in rows["close"]
