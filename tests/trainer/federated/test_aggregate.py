"""FedAvg: the pair-weighted mean of the vehicles' weights, every update checked again."""

from __future__ import annotations

import numpy as np
import pytest

from shared.federated import DEFAULT_MAX_PAIRS
from trainer.federated import (
    AggregationError,
    RoundRules,
    RoundRulesError,
    VehicleUpdate,
    fedavg,
    outliers,
)


def base() -> dict[str, np.ndarray]:
    return {"w": np.array([[1.0, 2.0], [3.0, 4.0]], np.float32), "b": np.zeros(3, np.float32)}


def test_fedavg_is_the_pair_weighted_mean_of_the_vehicles_weights() -> None:
    ref = base()
    a: dict[str, np.ndarray] = {"w": ref["w"] + 1.0, "b": np.array([3.0, 0.0, 0.0], np.float32)}
    b: dict[str, np.ndarray] = {"w": ref["w"] - 2.0, "b": np.array([0.0, 6.0, 0.0], np.float32)}
    merged, summary = fedavg(
        ref, [VehicleUpdate("car-a", 30, a), VehicleUpdate("car-b", 10, b)], 10
    )
    # weights 0.75 / 0.25: w = base + 0.75 * 1 - 0.25 * 2 = base + 0.25
    np.testing.assert_allclose(merged["w"], ref["w"] + 0.25, rtol=0, atol=1e-6)
    np.testing.assert_allclose(merged["b"], [2.25, 1.5, 0.0], rtol=0, atol=1e-6)
    for name in ref:
        expected = 0.75 * a[name].astype(np.float64) + 0.25 * b[name].astype(np.float64)
        np.testing.assert_allclose(merged[name], expected, rtol=0, atol=1e-6)
        assert merged[name].dtype == ref[name].dtype
    assert summary.vehicles == ("car-a", "car-b")
    assert summary.pairs == 40
    assert summary.weights == {"car-a": 0.75, "car-b": 0.25}
    assert summary.delta_norms["car-a"] == pytest.approx(np.sqrt(4 * 1 + 9))
    assert summary.delta_norms["car-b"] == pytest.approx(np.sqrt(4 * 4 + 36))
    assert summary.delta_norm == pytest.approx(np.sqrt(4 * 0.25**2 + 2.25**2 + 1.5**2))
    assert summary.to_dict()["weights"] == {"car-a": 0.75, "car-b": 0.25}


def test_one_vehicle_gives_back_its_own_weights() -> None:
    ref = base()
    mine = {"w": ref["w"] * 1.5, "b": ref["b"] + 0.5}
    merged, _ = fedavg(ref, [VehicleUpdate("car-a", 7, mine)], 100)
    for name in ref:
        np.testing.assert_allclose(merged[name], mine[name], rtol=0, atol=1e-6)


def test_integer_tensors_are_rounded_back_to_their_dtype() -> None:
    ref = {"count": np.array([10], np.int64)}
    up = [VehicleUpdate("a", 1, {"count": np.array([11], np.int64)}),
          VehicleUpdate("b", 2, {"count": np.array([13], np.int64)})]  # fmt: skip
    merged, _ = fedavg(ref, up, 10)
    assert merged["count"].dtype == np.int64
    assert merged["count"].tolist() == [12]


def test_every_update_is_checked_again_and_a_bad_one_is_refused_by_name() -> None:
    ref = base()
    good = shifted_by(ref, 1.0)
    bad = {"w": ref["w"], "b": np.array([np.nan, 0, 0], np.float32)}
    merged, summary = fedavg(
        ref, [VehicleUpdate("car-a", 1, good), VehicleUpdate("car-b", 1, bad)], 10
    )
    assert summary.vehicles == ("car-a",)
    assert list(summary.refused) == ["car-b"]
    assert "NaN" in summary.refused["car-b"]
    assert "car-b" in summary.refused["car-b"]
    for name in ref:
        np.testing.assert_allclose(merged[name], good[name], rtol=0, atol=1e-6)
    far = {"w": ref["w"] + 100.0, "b": ref["b"]}
    merged, summary = fedavg(ref, [VehicleUpdate("car-a", 1, far)], 10)
    assert summary.vehicles == ()
    assert summary.pairs == 0
    assert "max_delta_norm" in summary.refused["car-a"]
    for name in ref:  # nothing left: the aggregate is the base
        np.testing.assert_array_equal(merged[name], ref[name])


def test_nothing_twice_or_empty_is_aggregated() -> None:
    ref = base()
    with pytest.raises(AggregationError, match="no updates"):
        fedavg(ref, [], 10)
    with pytest.raises(AggregationError, match="twice"):
        fedavg(ref, [VehicleUpdate("a", 1, ref), VehicleUpdate("a", 2, ref)], 10)
    with pytest.raises(AggregationError, match="at least one"):
        fedavg(ref, [VehicleUpdate("a", 0, ref)], 10)


def shifted_by(ref: dict[str, np.ndarray], by: float) -> dict[str, np.ndarray]:
    """``ref`` with ``by`` added everywhere: delta norm ``|by| * sqrt(7)`` for :func:`base`."""
    return {k: v + np.float32(by) for k, v in ref.items()}


def four_with_one_poisoned() -> list[VehicleUpdate]:
    ref = base()
    return [
        VehicleUpdate("car-a", 10, shifted_by(ref, 1.0)),
        VehicleUpdate("car-b", 20, shifted_by(ref, 2.0)),
        VehicleUpdate("car-c", 10, shifted_by(ref, -1.0)),
        VehicleUpdate("car-d", 10, shifted_by(ref, 50.0)),  # within max_delta_norm, but wild
    ]


def test_a_poisoned_update_among_four_is_left_out_and_the_rest_averaged_exactly() -> None:
    ref = base()
    merged, summary = fedavg(ref, four_with_one_poisoned(), 1000, outlier_factor=3)
    # norms 1, 2, 1, 50 (x sqrt 7): median 1.5, 50 > 3 x 1.5 is out, 2 is not.
    # Kept shares 1/4, 1/2, 1/4: delta = 0.25 * 1 + 0.5 * 2 - 0.25 * 1 = 1.
    for name in ref:
        np.testing.assert_allclose(merged[name], ref[name] + 1.0, rtol=0, atol=1e-6)
    assert summary.vehicles == ("car-a", "car-b", "car-c")
    assert summary.weights == {"car-a": 0.25, "car-b": 0.5, "car-c": 0.25}
    assert summary.pairs == 40
    assert list(summary.refused) == ["car-d"]
    assert "outlier" in summary.refused["car-d"]
    assert "median" in summary.refused["car-d"]
    assert summary.delta_norms["car-d"] == pytest.approx(50 * np.sqrt(7))
    assert summary.to_dict()["refused"] == summary.refused


def test_an_outlier_factor_of_0_or_fewer_than_3_updates_leave_nothing_out() -> None:
    ref = base()
    merged, summary = fedavg(ref, four_with_one_poisoned(), 1000, outlier_factor=0)
    # shares 0.2, 0.4, 0.2, 0.2: delta = 0.2 + 0.8 - 0.2 + 10 = 10.8
    np.testing.assert_allclose(merged["w"], ref["w"] + 10.8, rtol=0, atol=1e-5)
    assert (len(summary.vehicles), summary.refused) == (4, {})
    two = [VehicleUpdate("car-a", 1, shifted_by(ref, 1.0)),
           VehicleUpdate("car-d", 1, shifted_by(ref, 50.0))]  # fmt: skip
    assert fedavg(ref, two, 1000, outlier_factor=3)[1].refused == {}
    # A median of 0 (most sent the base back) gives no scale: nothing is judged.
    same = [VehicleUpdate(v, 1, ref) for v in ("car-a", "car-b")]
    assert fedavg(ref, [*same, two[1]], 1000, outlier_factor=3)[1].refused == {}


def test_outliers_by_hand() -> None:
    assert outliers({"a": 1.0, "b": 1.0, "c": 3.0}, 3) == {}  # not over: exactly 3 x
    assert list(outliers({"a": 1.0, "b": 1.0, "c": 3.01}, 3)) == ["c"]
    assert list(outliers({"a": 1.0, "b": 1.2, "c": 0.9, "d": 9.0, "e": 1.1}, 2)) == ["d"]
    for bad in (0.5, -1.0, float("nan"), float("inf"), True):
        with pytest.raises(AggregationError, match="outlier factor"):
            outliers({"a": 1.0, "b": 1.0, "c": 1.0}, bad)


def test_a_claimed_pair_count_counts_as_at_most_max_pairs() -> None:
    ref = base()
    ups = [VehicleUpdate("car-a", 1000, shifted_by(ref, 1.0)),  # claims far more than allowed
           VehicleUpdate("car-b", 20, shifted_by(ref, 3.0))]  # fmt: skip
    merged, summary = fedavg(ref, ups, 100, max_pairs=20)
    np.testing.assert_allclose(merged["w"], ref["w"] + 2.0, rtol=0, atol=1e-6)
    assert summary.weights == {"car-a": 0.5, "car-b": 0.5}
    assert summary.pairs == 40
    uncapped = fedavg(ref, ups, 100)[1]
    assert uncapped.weights["car-a"] == pytest.approx(1000 / 1020)
    with pytest.raises(AggregationError, match="max_pairs"):
        fedavg(ref, ups, 100, max_pairs=0)


def test_round_rules_check_the_pair_cap_and_the_outlier_factor() -> None:
    assert RoundRules().max_pairs == DEFAULT_MAX_PAIRS == 256
    assert RoundRules().outlier_factor == 3.0
    with pytest.raises(RoundRulesError, match="max_pairs"):
        RoundRules(min_pairs=16, max_pairs=8)
    with pytest.raises(RoundRulesError, match="outlier factor"):
        RoundRules(outlier_factor=0.5)
    assert RoundRules(outlier_factor=0).outlier_factor == 0
