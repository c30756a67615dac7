"""Samples from label shards and the padding collate: masks, target weights, the objective."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from radarflow.data import (
    BatchError,
    PairSample,
    batch_loss,
    bucket,
    collate,
    sample_from_label,
    shard_samples,
)
from radarflow.losses import VISCObjective
from radarflow.model import ModelConfig, build_model
from tests.shared.labels.builders import synthetic_shard


def _samples(pairs: int = 3) -> list[PairSample]:
    return shard_samples(synthetic_shard(pairs=pairs))


def test_shard_samples_are_the_shards_pairs_in_order_under_its_log_id() -> None:
    shard = synthetic_shard(pairs=3)
    samples = shard_samples(shard)
    assert [(s.log, s.index) for s in samples] == [(shard.log_id, i) for i in range(3)]
    again = sample_from_label(shard.pair(1), shard.log_id, 1)
    np.testing.assert_array_equal(samples[1].pc1, again.pc1)
    assert samples[1].targets is not None
    assert again.targets is not None
    np.testing.assert_array_equal(samples[1].targets.dyn_flow, again.targets.dyn_flow)
    assert shard_samples(shard, "another-log")[0].log == "another-log"


def test_collate_pads_to_the_bucket_with_masks_of_the_real_points() -> None:
    samples = _samples(3)  # 30, 37, 44 frame-1 points; 27, 34, 41 frame-2 points
    batch = collate(samples, buckets=(32, 48, 64))
    assert batch.pc1.shape == (3, 48, 5)
    assert batch.pc2.shape == (3, 48, 5)
    assert batch.mask1.sum(dim=1).tolist() == [30, 37, 44]
    assert batch.mask2.sum(dim=1).tolist() == [27, 34, 41]
    assert torch.all(batch.pc1[~batch.mask1] == 0)
    np.testing.assert_array_equal(batch.pc1[1, :37].numpy(), samples[1].pc1)


def test_padding_carries_no_target_weight() -> None:
    batch = collate(_samples(3), buckets=(64,))
    assert batch.targets.confidence is not None
    assert batch.targets.dyn_selected is not None
    assert batch.targets.optical_selected is not None
    pad = ~batch.mask1
    assert torch.all(batch.targets.confidence[pad] == 0)
    assert not batch.targets.dyn_selected[pad].any()
    assert not batch.targets.optical_selected[pad].any()


def test_invalid_targets_become_zero_not_nan() -> None:
    batch = collate(_samples(2))
    assert batch.targets.dyn_flow is not None
    assert batch.targets.optical_flow is not None
    assert torch.isfinite(batch.targets.dyn_flow).all()
    assert torch.isfinite(batch.targets.optical_flow).all()


def test_targets_map_onto_the_objective_fields() -> None:
    batch = collate(_samples(2))
    targets = batch.targets
    assert targets.R is not None
    assert targets.R.shape == (2, 3, 3)
    assert targets.dt is batch.dt
    assert targets.pose_weight is not None
    assert torch.allclose(targets.pose_weight, torch.tensor([0.9, 0.9]))


def test_bucket_is_the_smallest_that_holds() -> None:
    assert bucket(1) == 128
    assert bucket(128) == 128
    assert bucket(129) == 256
    assert bucket(900) == 900


def test_an_empty_batch_is_refused() -> None:
    with pytest.raises(BatchError, match="empty batch"):
        collate([])


def test_batch_loss_is_the_objective_with_every_term_on_the_batch() -> None:
    torch.manual_seed(0)
    model = build_model(ModelConfig())
    result = batch_loss(model, VISCObjective(), collate(_samples(2)))
    assert torch.isfinite(result.total)
    assert {"trans", "dyn", "opt", "self", "seg"} <= set(result.terms)
    result.total.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.parameters())
