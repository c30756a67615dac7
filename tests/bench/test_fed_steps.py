"""``bench/fed_steps.py``: a round's vehicles trained several at a time answer as one at a time."""

from __future__ import annotations

import os
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from radarflow.model import ModelConfig, RadarFlowNet, build_model
from tests.bench.modules import bench_module
from trainer.federated import VehicleUpdate


@pytest.fixture(scope="module")
def steps() -> ModuleType:
    return bench_module("fed_steps")


def shifted(round_id: str, vehicle: str, network: RadarFlowNet) -> tuple[VehicleUpdate, Any]:
    """A stand-in local step: the base's weights moved by the vehicle's number, and who ran it."""
    k = int(vehicle.rsplit("-", 1)[1])
    weights = {n: v.detach().numpy() + k for n, v in network.state_dict().items()}
    return VehicleUpdate(vehicle, k, weights), {"round": round_id, "pid": os.getpid()}


def test_vehicles_trained_two_at_a_time_answer_in_order_as_one_at_a_time(
    steps: ModuleType,
) -> None:
    network = build_model(ModelConfig())
    vehicles = ["car-1", "car-2", "car-3", "car-4"]
    alone = steps.answers("r1", network, vehicles, shifted)
    two = steps.answers("r1", network, vehicles, shifted, jobs=2)
    assert [u.vehicle for u, _ in two] == vehicles
    for (a, fa), (b, fb) in zip(alone, two, strict=True):
        assert (a.vehicle, a.n_pairs, fa["round"]) == (b.vehicle, b.n_pairs, fb["round"])
        assert all(np.array_equal(a.weights[n], b.weights[n]) for n in a.weights)
    assert {f["pid"] for _, f in alone} == {os.getpid()}
    assert os.getpid() not in {f["pid"] for _, f in two}  # the workers trained them
    assert steps._ROUND is None  # nothing of the round is left for the next
