"""FedAvg: the pair-weighted mean of the vehicles' weights, every update checked again."""

from __future__ import annotations

import numpy as np
import pytest

from shared.federated import UpdateRejectedError
from trainer.federated import AggregationError, VehicleUpdate, fedavg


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


def test_every_update_is_checked_again() -> None:
    ref = base()
    bad = {"w": ref["w"], "b": np.array([np.nan, 0, 0], np.float32)}
    with pytest.raises(UpdateRejectedError, match="car-b"):
        fedavg(ref, [VehicleUpdate("car-a", 1, ref), VehicleUpdate("car-b", 1, bad)], 10)
    far = {"w": ref["w"] + 100.0, "b": ref["b"]}
    with pytest.raises(UpdateRejectedError, match="max_delta_norm"):
        fedavg(ref, [VehicleUpdate("car-a", 1, far)], 10)


def test_nothing_twice_or_empty_is_aggregated() -> None:
    ref = base()
    with pytest.raises(AggregationError, match="no updates"):
        fedavg(ref, [], 10)
    with pytest.raises(AggregationError, match="twice"):
        fedavg(ref, [VehicleUpdate("a", 1, ref), VehicleUpdate("a", 2, ref)], 10)
    with pytest.raises(AggregationError, match="at least one"):
        fedavg(ref, [VehicleUpdate("a", 0, ref)], 10)
