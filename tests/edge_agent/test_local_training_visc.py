"""Local VISC training on the vehicle: real label shards, every term, FedProx, the shards named.

The shards are the labeler library's (``supervision.label_log``) on a short simulated drone
drive with its truth trajectory: real pseudo-labels (pose, dynamic mask and flow, optical flow,
segmentation) of the kind a vehicle labelling its own log writes.
"""

from __future__ import annotations

import threading
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from edge_agent.errors import LocalTrainingError, StoppedError, TooFewLocalPairsError
from edge_agent.local_training import TrainingPlan
from edge_agent.local_visc import (
    mean_terms,
    read_shard_samples,
    train_visc_locally,
    visc_update_from_shards,
)
from radarflow.data import PairSample, shard_samples
from radarflow.losses import LossConfig, VISCObjective
from shared.federated import FedUpdateHeader
from shared.ids import sha256_file
from shared.labels import (
    CAMERA_BLIND,
    FLAG_NAMES,
    RADAR_GAP,
    LabelShard,
    read_shard,
    write_shard,
)
from supervision import SupervisionConfig, label_log
from tests.edge_agent.federation import running_model, weights_of
from tests.supervision.drives import shared_drive

TERMS = {"trans", "dyn", "opt", "self", "seg"}


@pytest.fixture(scope="module")
def shard(tmp_path_factory: pytest.TempPathFactory, worker_id: str) -> LabelShard:
    drive = shared_drive(tmp_path_factory, worker_id)
    return label_log(drive.mcap, drive.trajectory(), SupervisionConfig(flow_preset="fast"))


@pytest.fixture(scope="module")
def shard_files(tmp_path_factory: pytest.TempPathFactory, shard: LabelShard) -> list[Path]:
    """The shard, and a copy of it as another log's (with one pair marked a radar gap)."""
    folder = tmp_path_factory.mktemp("shards")
    arrays = dict(shard.arrays)
    flags = arrays["pair_flags"].copy()
    flags[0] |= RADAR_GAP
    arrays["pair_flags"] = flags
    other = LabelShard(shard.labeler_version, shard.config_hash, "other-log", shard.vehicle_id,
                       arrays)  # fmt: skip
    return [write_shard(folder / "a.labels.npz", shard),
            write_shard(folder / "b.labels.npz", other)]  # fmt: skip


@pytest.fixture(scope="module")
def samples(shard: LabelShard) -> list[PairSample]:
    return [s for s in shard_samples(shard) if not s.gap]


PLAN = TrainingPlan(steps=10, learning_rate=3e-3, batch_pairs=4, min_pairs=8)


def _delta_norm(state: dict[str, torch.Tensor], base: dict[str, np.ndarray]) -> float:
    return float(
        np.sqrt(sum(((state[k].numpy() - base[k]).astype(np.float64) ** 2).sum() for k in base))
    )


def test_every_term_of_the_objective_is_present_and_counts(samples: list[PairSample]) -> None:
    assert len(samples) >= 12
    terms = mean_terms(running_model().network.train(), VISCObjective(LossConfig()), samples[:12])
    assert set(terms) >= TERMS
    assert all(terms[t] > 0 for t in TERMS), terms  # real labels: each term has something to fit


def test_visc_training_lowers_the_loss_on_its_own_shards_and_keeps_the_live_model(
    samples: list[PairSample],
) -> None:
    live = running_model()
    before = weights_of(live.network)
    update = train_visc_locally(live.network, samples[:12], PLAN)
    assert update.objective == "visc"
    assert (update.n_pairs, update.steps) == (12, 10)
    assert update.loss_after < update.loss_before
    assert set(update.terms) >= TERMS
    assert update.loss_before == pytest.approx(
        mean_terms(live.network.train(), VISCObjective(), samples[:12])["total"], rel=1e-5
    )
    after = weights_of(live.network)
    assert all(np.array_equal(after[k], before[k]) for k in before)
    assert _delta_norm(update.state, before) > 0


def test_the_proximal_term_pulls_the_update_towards_the_base(samples: list[PairSample]) -> None:
    base = weights_of(running_model().network)
    free = train_visc_locally(running_model().network, samples[:12], PLAN)
    held = train_visc_locally(running_model().network, samples[:12],
                              replace(PLAN, proximal_mu=100.0))  # fmt: skip
    assert _delta_norm(held.state, base) < 0.8 * _delta_norm(free.state, base)


def test_mu_zero_is_plain_training_and_a_negative_mu_is_refused(samples: list[PairSample]) -> None:
    a = train_visc_locally(running_model().network, samples[:8], replace(PLAN, steps=2))
    b = train_visc_locally(running_model().network, samples[:8],
                           replace(PLAN, steps=2, proximal_mu=0.0))  # fmt: skip
    assert all(torch.equal(a.state[k], b.state[k]) for k in a.state)
    with pytest.raises(LocalTrainingError, match="proximal_mu"):
        replace(PLAN, proximal_mu=-1.0)


def test_an_update_from_shard_files_names_its_shards_and_their_label_quality(
    shard: LabelShard, shard_files: list[Path]
) -> None:
    n = len(shard)
    limit = n + 5  # all of the first shard, a few pairs of the second
    plan = replace(PLAN, steps=2)
    update = visc_update_from_shards(running_model().network, shard_files, plan, max_pairs=limit)
    assert update.objective == "visc"
    assert [(s.log_id, s.shard_sha256) for s in update.shards] == [
        (shard.log_id, sha256_file(shard_files[0])),
        ("other-log", sha256_file(shard_files[1])),
    ]
    pairs = shard.pairs()
    gaps = sum(p.has_flag(RADAR_GAP) for p in pairs)
    assert update.shards[0].pairs == n - gaps
    assert sum(s.pairs for s in update.shards) == update.n_pairs == limit
    q = update.quality
    assert q is not None
    assert set(q.flags) == set(FLAG_NAMES)
    assert q.flags["radar_gap"] == 0  # gaps are never trained on
    blind = sum(p.has_flag(CAMERA_BLIND) for p in pairs[: n - gaps])
    assert blind <= q.flags["camera_blind"] <= update.n_pairs
    # considered: every pair of the first shard, then the second's up to its 5th trained one
    considered, posed = 0, 0
    for k, path in enumerate(shard_files):
        trained = 0
        for sample in shard_samples(read_shard(path)):
            if k == 1 and trained == 5:
                break
            considered += 1
            if not sample.gap:
                trained += 1
                posed += sample.targets is not None and sample.targets.pose_weight > 0
    assert posed > 0
    assert q.labelled_share == pytest.approx(posed / considered)
    header = FedUpdateHeader("r-1", "ab" * 32, 10, update.n_pairs, update.loss_before,
                             update.loss_after, update.shards, q)  # fmt: skip
    assert FedUpdateHeader.from_fields(header.to_fields()) == header  # ingest's checks pass


def test_unreadable_and_repeated_shards_are_skipped_and_named(
    tmp_path: Path, shard_files: list[Path]
) -> None:
    bad = tmp_path / "bad.labels.npz"
    bad.write_bytes(b"not a shard")
    found = read_shard_samples([bad, shard_files[0], shard_files[0], tmp_path / "gone"], 1000)
    assert set(found.unreadable) == {str(bad), str(shard_files[0]), str(tmp_path / "gone")}
    assert "second shard" in found.unreadable[str(shard_files[0])]
    assert len(found.shards) == 1
    assert sum(s.pairs for s in found.shards) == len(found.samples)


def test_too_few_labelled_pairs_and_a_stop_are_clear(
    samples: list[PairSample], shard_files: list[Path]
) -> None:
    with pytest.raises(TooFewLocalPairsError, match=r"3 labelled pairs.*8 needed"):
        visc_update_from_shards(running_model().network, shard_files, PLAN, max_pairs=3)
    stop = threading.Event()
    stop.set()
    with pytest.raises(StoppedError, match="step 0/10"):
        train_visc_locally(running_model().network, samples[:8], PLAN, stop=stop)
