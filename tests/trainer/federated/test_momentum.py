"""Server momentum (FedAvgM): the step by hand, and the buffer kept in a real file store and
continued only by a round on that very aggregate."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared.catalog import ModelRecord, ModelState
from shared.store import FileStore, ObjectExistsError
from trainer.federated import (
    AggregationError,
    RoundRulesError,
    ServerMomentum,
    apply_momentum,
    momentum_key,
    previous_momentum,
    save_momentum,
)

Weights = dict[str, np.ndarray]


def weights(w: float, count: int = 3) -> Weights:
    return {"w": np.full((2,), w, np.float32), "n": np.array([count], np.int64)}


def record(sha: str, training: dict[str, Any] | None = None, version: str = "v2") -> ModelRecord:
    manifest = {"training": training or {}}
    return ModelRecord("radar-flow", version, ModelState.PROMOTED, sha, "models/x", {}, manifest,
                       0.0)  # fmt: skip


def test_the_defaults_give_the_aggregate_itself() -> None:
    base, merged = weights(1.0), weights(1.5, 4)
    step = apply_momentum(base, merged, ServerMomentum())
    assert ServerMomentum().identity
    for name in base:
        np.testing.assert_array_equal(step.weights[name], merged[name])
        assert step.weights[name].dtype == base[name].dtype
    np.testing.assert_allclose(step.buffer["w"], [0.5, 0.5])


def test_momentum_adds_the_decayed_buffer_and_scales_by_the_server_rate() -> None:
    base, merged = weights(1.0), weights(1.5)
    previous = {"w": np.array([1.0, -1.0]), "n": np.array([0.0])}
    step = apply_momentum(base, merged, ServerMomentum(beta=0.5, lr=2.0), previous,
                          previous_round="r1")  # fmt: skip
    # m = 0.5 x (1, -1) + 0.5 = (1, 0); new = 1 + 2 m = (3, 1)
    np.testing.assert_allclose(step.buffer["w"], [1.0, 0.0])
    np.testing.assert_allclose(step.weights["w"], [3.0, 1.0])
    assert step.to_dict()["previous_round"] == "r1"
    assert step.to_dict()["lr_server"] == 2.0
    with pytest.raises(AggregationError, match="not of shape"):
        apply_momentum(base, merged, ServerMomentum(beta=0.5), {"w": np.zeros(3), "n": np.zeros(1)})
    for bad in ({"beta": 1.0}, {"beta": -0.1}, {"lr": 0.0}, {"lr": float("inf")}):
        with pytest.raises(RoundRulesError):
            ServerMomentum(**bad)


def test_a_round_continues_the_buffer_of_the_round_whose_aggregate_is_its_base(
    tmp_path: Path,
) -> None:
    store = FileStore(tmp_path / "store")
    buffer = {"w": np.array([0.25, -0.5]), "n": np.array([1.0])}
    promoted = record("a" * 64, {"federated": {"round": "r-1"}})
    key = save_momentum(store, "r-1", buffer, promoted)
    assert key == momentum_key("r-1") == "fed/r-1/_momentum.safetensors"
    loaded, from_round, note = previous_momentum(store, promoted)
    assert from_round == "r-1"
    assert "continues round r-1" in note
    assert loaded is not None
    np.testing.assert_array_equal(loaded["w"], buffer["w"])
    with pytest.raises(ObjectExistsError):  # write-once
        save_momentum(store, "r-1", {"w": np.zeros(2), "n": np.zeros(1)}, promoted)


def test_momentum_starts_again_when_the_base_is_not_that_rounds_aggregate(
    tmp_path: Path,
) -> None:
    store = FileStore(tmp_path / "store")
    save_momentum(store, "r-1", {"w": np.zeros(2)}, record("a" * 64))
    central = previous_momentum(store, record("a" * 64, {"eval_data": "held"}))
    assert central[:2] == (None, None)
    assert "not a round's aggregate" in central[2]
    other = previous_momentum(store, record("b" * 64, {"federated": {"round": "r-1"}}))
    assert other[:2] == (None, "r-1")
    assert "not for radar-flow v2" in other[2]
    missing = previous_momentum(store, record("a" * 64, {"federated": {"round": "r-9"}}))
    assert missing[0] is None
    assert "left no momentum buffer" in missing[2]
