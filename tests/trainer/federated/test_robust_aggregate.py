"""The robust aggregation's steps by hand: combiners, clipping, the direction screen, refusals."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from trainer.federated import (
    COSINE_OFF,
    AggregationError,
    AggregationRule,
    RoundRules,
    RoundRulesError,
    VehicleUpdate,
    aggregate,
)
from trainer.federated.robust import (
    MIN_COSINE,
    against_consensus,
    clip_bound,
    combine,
    cosines_to_median,
)

Weights = dict[str, np.ndarray]
OFF: dict[str, Any] = {"outlier_factor": 0.0, "min_cosine": COSINE_OFF}


def base() -> Weights:
    return {"w": np.zeros((2, 2), np.float32), "b": np.zeros(1, np.float32)}


def delta(*values: float) -> Weights:
    """Weights whose delta from :func:`base` is ``values`` (w row-major, then b)."""
    return {"w": np.array(values[:4], np.float32).reshape(2, 2),
            "b": np.array(values[4:], np.float32)}  # fmt: skip


def flat(w: Weights) -> list[float]:
    return [*w["b"].tolist(), *w["w"].ravel().tolist()]  # names sorted: b, then w


def test_the_median_is_coordinate_wise_and_ignores_the_pair_counts() -> None:
    ups = [VehicleUpdate("a", 1, delta(1, 0, 5, 2, 1)),
           VehicleUpdate("b", 50, delta(2, 9, 4, 2, 1)),
           VehicleUpdate("c", 1, delta(3, 1, -7, 2, 1))]  # fmt: skip
    merged, summary = aggregate(base(), ups, 100, AggregationRule(combiner="median", **OFF))
    np.testing.assert_allclose(merged["w"], [[2, 1], [4, 2]])
    assert summary.weights == {"a": pytest.approx(1 / 3), "b": pytest.approx(1 / 3),
                               "c": pytest.approx(1 / 3)}  # fmt: skip
    assert summary.combiner == "median"
    assert summary.to_dict()["combiner"] == "median"


def test_the_trimmed_mean_drops_the_extremes_of_each_coordinate() -> None:
    values = [[0, 10, 1, 1, 0], [1, -50, 1, 1, 0], [2, 11, 1, 1, 0], [100, 12, 1, 1, 0]]
    ups = [VehicleUpdate(f"v{i}", 1, delta(*row)) for i, row in enumerate(values)]
    rule = AggregationRule(combiner="trimmed_mean", trim_fraction=0.25, **OFF)
    merged, _ = aggregate(base(), ups, 1000, rule)
    # n = 4, floor(0.25 x 4) = 1 dropped at each end: w00 mean(1, 2), w01 mean(10, 11)
    np.testing.assert_allclose(merged["w"], np.array([[1.5, 10.5], [1.0, 1.0]]))
    deltas = np.array(values, np.float64)
    untrimmed = AggregationRule(combiner="trimmed_mean", trim_fraction=0)
    np.testing.assert_allclose(combine(deltas, np.full(4, 0.25), untrimmed), deltas.mean(axis=0))


def test_clipping_scales_long_deltas_to_the_bound_and_names_them() -> None:
    ups = [VehicleUpdate("a", 1, delta(3, 4, 0, 0)), VehicleUpdate("b", 1, delta(0, 0, 0, 1)),
           VehicleUpdate("c", 1, delta(0, 0, 1, 0))]  # fmt: skip
    ref = {"w": np.zeros((2, 2), np.float32)}
    only_w = [VehicleUpdate(u.vehicle, 1, {"w": u.weights["w"]}) for u in ups]
    merged, summary = aggregate(ref, only_w, 100, AggregationRule(clip_factor=2.0, **OFF))
    # norms 5, 1, 1: median 1, bound 2: a's (3, 4) becomes (1.2, 1.6)
    np.testing.assert_allclose(merged["w"], [[1.2 / 3, 1.6 / 3], [1 / 3, 1 / 3]], atol=1e-6)
    assert list(summary.clipped) == ["a"]
    assert "clipped to 2" in summary.clipped["a"]
    assert summary.delta_norms["a"] == pytest.approx(5.0)  # before clipping
    assert summary.vehicles == ("a", "b", "c")
    assert summary.refused == {}
    fixed = aggregate(ref, only_w, 100, AggregationRule(clip_norm=0.5, **OFF))[1]
    assert sorted(fixed.clipped) == ["a", "b", "c"]
    assert clip_bound([5.0, 1.0, 1.0], AggregationRule(clip_norm=1.5, clip_factor=2)) == 1.5
    assert clip_bound([5.0, 1.0, 1.0], AggregationRule()) is None


def test_the_direction_screen_leaves_out_a_delta_against_the_median() -> None:
    deltas = np.array([[1.0, 1.0], [1.2, 0.8], [0.9, 1.1], [-1.0, -1.0]])
    assert list(against_consensus(["a", "b", "c", "d"], deltas, 0.0)) == ["d"]
    assert against_consensus(["a", "b", "c", "d"], deltas, COSINE_OFF) == {}
    assert against_consensus(["a", "d"], deltas[[0, 3]], 0.0) == {}  # two: no consensus
    # A majority of random, unrelated deltas is not refused: each shares the median with itself.
    rng = np.random.default_rng(0)
    assert against_consensus(list("abcde"), rng.standard_normal((5, 1000)), 0.0) == {}


def test_the_default_direction_screen_names_noise_of_an_honest_length() -> None:
    rng = np.random.default_rng(1)
    shared = rng.standard_normal(2000)
    honest = np.stack([shared + 0.8 * rng.standard_normal(2000) for _ in range(3)])
    noise = rng.standard_normal(2000) * float(np.linalg.norm(honest[0])) / np.sqrt(2000)
    deltas = np.vstack([honest, noise])
    cosines = cosines_to_median(deltas)
    assert np.all(cosines[:3] > MIN_COSINE)
    assert 0 < cosines[3] < MIN_COSINE  # above the old default 0: it passed
    assert AggregationRule().min_cosine == MIN_COSINE
    assert list(against_consensus(list("abcd"), deltas, MIN_COSINE)) == ["d"]
    assert against_consensus(list("abcd"), deltas, 0.0) == {}


def test_the_direction_screen_leaves_out_fewer_than_half_the_lowest_first() -> None:
    rng = np.random.default_rng(2)
    unrelated = rng.standard_normal((5, 1000))  # every cosine well under 0.9
    cosines = cosines_to_median(unrelated)
    assert np.all(cosines < 0.9)
    left = against_consensus(list("abcde"), unrelated, 0.9)
    assert sorted(left) == sorted("abcde"[i] for i in np.argsort(cosines)[:2])
    assert len(against_consensus(list("abcd"), unrelated[:4], 0.9)) == 1
    assert len(against_consensus(list("abc"), unrelated[:3], 0.9)) == 1


def test_bad_and_stale_updates_are_refused_with_reasons_and_the_rest_aggregated() -> None:
    ref = base()
    nan = delta(1, 1, 1, 1, 1)
    nan["w"][0, 0] = np.nan
    shapes = {"w": np.zeros((4,), np.float32), "b": np.zeros(1, np.float32)}
    names = {"w": np.zeros((2, 2), np.float32), "bias": np.zeros(1, np.float32)}
    ups = [
        VehicleUpdate("good", 4, delta(1, 1, 1, 1, 1), base_sha256="a" * 64),
        VehicleUpdate("undeclared", 4, delta(1, 1, 1, 1, 1)),
        VehicleUpdate("nan", 4, nan),
        VehicleUpdate("shape", 4, shapes),
        VehicleUpdate("names", 4, names),
        VehicleUpdate("stale", 4, delta(1, 1, 1, 1, 1), base_sha256="b" * 64),
        VehicleUpdate("far", 4, delta(50, 0, 0, 0, 0)),
    ]
    merged, summary = aggregate(ref, ups, 10, base_sha256="a" * 64)
    assert summary.vehicles == ("good", "undeclared")
    assert list(summary.refused) == ["nan", "shape", "names", "stale", "far"]
    reasons = summary.to_dict()["refused"]
    assert "NaN" in reasons["nan"]
    assert "shape" in reasons["shape"]
    assert "names differ" in reasons["names"]
    assert "stale" in reasons["stale"]
    assert "max_delta_norm" in reasons["far"]
    np.testing.assert_allclose(merged["w"], np.ones((2, 2)))


def test_aggregation_rules_are_checked_and_reach_the_round_rules() -> None:
    bad: dict[str, Any]
    for bad in ({"combiner": "mode"}, {"trim_fraction": 0.5}, {"trim_fraction": -0.1},
                {"clip_norm": -1.0}, {"clip_factor": 0.5}, {"clip_factor": float("nan")},
                {"outlier_factor": 0.5}, {"min_cosine": 1.0}):  # fmt: skip
        with pytest.raises(AggregationError):
            AggregationRule(**bad)
        with pytest.raises(RoundRulesError):
            RoundRules(**bad)
    rules = RoundRules(combiner="median", clip_factor=2.0, min_cosine=-1.0)
    assert rules.aggregation == AggregationRule(combiner="median", clip_factor=2.0,
                                                min_cosine=-1.0)  # fmt: skip
    assert RoundRules().aggregation == AggregationRule()  # mean, norm screen 3, cosine 0.3
    with pytest.raises(RoundRulesError, match="momentum beta"):
        RoundRules(momentum_beta=1.0)
    with pytest.raises(RoundRulesError, match="server learning rate"):
        RoundRules(server_lr=0.0)
    with pytest.raises(RoundRulesError, match="server learning rate"):
        RoundRules(first_server_lr=11.0)
    assert (RoundRules().momentum.lr, RoundRules().first_momentum.lr) == (1.0, 1.0)
