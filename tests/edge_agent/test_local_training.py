"""Local training on the vehicle: radar pairs from the spool, L_self lowered, live model kept."""

from __future__ import annotations

import itertools
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from edge_agent import local_training
from edge_agent.errors import LocalTrainingError, StoppedError, TooFewLocalPairsError
from edge_agent.local_training import TrainingPlan, mean_loss, pair_loss, train_locally
from edge_agent.radar_frames import MAX_POINTS, RadarPair, log_pairs, pair_frames, spool_pairs
from edge_agent.spool import Spool
from radarflow.losses import SelfSupervisedLoss
from tests.edge_agent.federation import running_model, simulated_log, weights_of

RADAR = "/radar/points"


@pytest.fixture(scope="module")
def drive(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return simulated_log(tmp_path_factory.mktemp("sim"))


@pytest.fixture(scope="module")
def pairs(drive: Path) -> list[RadarPair]:
    return log_pairs(drive, RADAR)


def test_pairs_are_consecutive_radar_frames_of_one_log(pairs: list[RadarPair]) -> None:
    assert len(pairs) >= 20  # 3 s of 10 Hz radar
    for a, b in itertools.pairwise(pairs):
        assert b.t1_ns == a.t2_ns  # chained: frame 2 of one pair is frame 1 of the next
        assert np.array_equal(b.pc1, a.pc2)
    assert all(0 < p.dt_s <= 0.5 for p in pairs)
    assert all(p.pc1.dtype == np.float32 and p.pc1.shape[1] == 5 for p in pairs)
    assert all(len(p.pc1) <= MAX_POINTS and np.isfinite(p.pc1).all() for p in pairs)


def test_pair_frames_skips_sparse_frames_and_gaps() -> None:
    cloud = np.ones((10, 5), np.float32)
    frames = [(0, cloud), (100_000_000, cloud[:2]), (200_000_000, cloud),
              (2_000_000_000, cloud), (2_100_000_000, cloud)]  # fmt: skip
    got = [(p.t1_ns, p.t2_ns) for p in pair_frames(frames)]
    assert got == [(0, 200_000_000), (2_000_000_000, 2_100_000_000)]


def test_spool_pairs_reads_the_spools_logs_newest_first(tmp_path: Path, drive: Path) -> None:
    spool = Spool(tmp_path / "spool", "car-a", 1 << 20)
    old = spool.add_file(drive)
    new = spool.add_file(drive)
    spool.update(old.log, created_ns=1)
    found = spool_pairs(spool, limit=30)
    assert found.logs[0] == new.log
    assert len(found.pairs) == 30
    assert not found.unreadable
    (spool.mcap_path(new.log)).write_bytes(b"not an mcap")
    found = spool_pairs(spool)
    assert list(found.unreadable) == [new.log]
    assert found.logs == [old.log]


def test_local_training_lowers_l_self_and_never_touches_the_live_model(
    pairs: list[RadarPair],
) -> None:
    live = running_model()
    before = weights_of(live.network)
    plan = TrainingPlan(steps=10, learning_rate=3e-3, batch_pairs=4, min_pairs=8)
    update = train_locally(live.network, pairs[:12], plan)
    assert update.n_pairs == 12
    assert update.steps == 10
    assert update.loss_after < update.loss_before
    assert set(update.state) == set(before)
    changed = [k for k in before if not np.array_equal(update.state[k].numpy(), before[k])]
    assert changed  # the copy learnt something ...
    after = weights_of(live.network)
    assert all(np.array_equal(after[k], before[k]) for k in before)  # ... the live model did not
    assert all(p.grad is None for p in live.network.parameters())
    # loss_before is the live model's own mean L_self on those pairs
    assert update.loss_before == pytest.approx(
        mean_loss(live.network, SelfSupervisedLoss(), pairs[:12]), rel=1e-6
    )


def test_the_same_plan_and_pairs_give_the_same_weights(pairs: list[RadarPair]) -> None:
    plan = TrainingPlan(steps=3, learning_rate=1e-3, batch_pairs=2, min_pairs=2, seed=7)
    a = train_locally(running_model().network, pairs[:6], plan)
    b = train_locally(running_model().network, pairs[:6], plan)
    assert all(torch.equal(a.state[k], b.state[k]) for k in a.state)


def test_too_few_pairs_is_a_clear_refusal(pairs: list[RadarPair]) -> None:
    plan = TrainingPlan(steps=5, learning_rate=1e-3, batch_pairs=4, min_pairs=16)
    with pytest.raises(TooFewLocalPairsError, match=r"3 radar frame pairs.*16 needed"):
        train_locally(running_model().network, pairs[:3], plan)


def test_a_non_finite_loss_is_refused(pairs: list[RadarPair]) -> None:
    network = running_model().network
    with torch.no_grad():
        next(network.parameters())[0].fill_(float("nan"))  # a weight gone bad
    plan = TrainingPlan(steps=2, learning_rate=1e-3, batch_pairs=1, min_pairs=1)
    with pytest.raises(LocalTrainingError, match=r"running model is nan|local training failed"):
        train_locally(network, pairs[:2], plan)


def test_a_stop_ends_training_between_steps(pairs: list[RadarPair]) -> None:
    stop = threading.Event()
    stop.set()
    plan = TrainingPlan(steps=1000, learning_rate=1e-3, batch_pairs=2, min_pairs=2)
    with pytest.raises(StoppedError, match="step 0/1000"):
        train_locally(running_model().network, pairs[:4], plan, stop=stop)


def test_training_keeps_torch_threads_bounded_and_restores_them(
    pairs: list[RadarPair], monkeypatch: pytest.MonkeyPatch
) -> None:
    seen: list[int] = []

    def counting(*args: Any) -> torch.Tensor:
        seen.append(torch.get_num_threads())
        return pair_loss(*args)

    monkeypatch.setattr(local_training, "pair_loss", counting)
    torch.set_num_threads(2)
    try:
        plan = TrainingPlan(steps=1, learning_rate=1e-3, batch_pairs=1, threads=1)
        train_locally(running_model().network, pairs[:2], plan)
        assert seen
        assert all(n == 1 for n in seen)
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(1)
