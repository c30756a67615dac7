"""The sim-to-real recipe: Doppler pseudo-labels, replay of simulated batches, selection on val."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from shared.geometry import se3, se3_inv, so3_exp, static_flow
from shared.metrics import transform_metrics
from tests.trainer.realradar.scenes import tiny_run, write_pairs
from trainer.data import PairDataset, find_logs
from trainer.realradar import (
    FinetuneConfig,
    RealPair,
    ReplayStream,
    doppler_pseudo_label,
    finetune,
    pair_dict,
    parse_pair,
    pseudo_sample,
    read_pairs,
    real_batch,
    select_best,
)
from trainer.training import load_checkpoint, load_model


def _pair(speed: float = 8.0, yaw_rate: float = 0.1, n: int = 80, movers: int = 10) -> RealPair:
    """Static points seen from a radar driving ``speed`` m/s and turning ``yaw_rate`` rad/s,
    and ``movers`` points of a car receding at 5 m/s along its line of sight."""
    rng = np.random.default_rng(3)
    dt = 0.1
    xyz = np.column_stack([rng.uniform(8, 40, n), rng.uniform(-10, 10, n), rng.uniform(-1, 2, n)])
    T_12 = se3(so3_exp(np.array([0.0, 0.0, yaw_rate * dt])), np.array([speed * dt, 0.0, 0.0]))
    flow = static_flow(se3_inv(T_12), xyz)
    unit = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    flow[:movers] += 5.0 * dt * unit[:movers]
    vr = (flow * unit).sum(axis=1) / dt
    rcs = rng.uniform(-20, 20, n)
    pc1 = np.column_stack([xyz, vr, rcs])
    pc2 = np.column_stack([xyz + flow, np.zeros(n), rcs])
    # a wrong ``trans`` on purpose: the pseudo-label must not read it
    return parse_pair(pair_dict(pc1, pc2, dt, np.eye(4)), Path("pair.json"))


def test_doppler_pseudo_label_finds_the_ego_motion_and_the_mover() -> None:
    pair = _pair()
    label = doppler_pseudo_label(pair)
    truth = se3_inv(se3(so3_exp(np.array([0.0, 0.0, 0.01])), np.array([0.8, 0.0, 0.0])))
    err = transform_metrics(truth, label.T_21)
    assert err.rte_m < 0.01
    assert err.rae_deg < 0.1  # the yaw grid's 0.1° step
    # the turn within Δt tilts the displacement by up to yaw·|t| (0.08 m/s sideways here)
    np.testing.assert_allclose(label.velocity, [8.0, 0.0, 0.0], atol=0.1)
    expected = np.zeros(len(pair.pc1), bool)
    expected[:10] = True
    np.testing.assert_array_equal(label.dynamic, expected)
    assert label.static_share == pytest.approx(70 / 80)


def test_a_pseudo_label_that_few_points_fit_carries_no_weight() -> None:
    pair = _pair(movers=70)  # the Doppler fit finds the mover's 70 points "static"
    label = doppler_pseudo_label(pair)
    assert pseudo_sample(pair, label, min_static_share=0.95).targets.pose_weight == 0.0  # type: ignore[union-attr]
    trusted = pseudo_sample(pair, label, min_static_share=0.2).targets
    assert trusted is not None
    assert trusted.pose_weight == 1.0
    assert trusted.seg_valid.all()


def test_pseudo_labels_travel_in_the_batch_as_pose_and_segmentation_targets() -> None:
    pair = _pair()
    label = doppler_pseudo_label(pair)
    rb = real_batch([pair, pair], max_points=40, labels=[label, label])
    tg = rb.batch.targets
    assert tg is not None
    assert tg.R is not None
    assert tg.dynamic is not None
    assert torch.allclose(tg.R[0].double(), torch.from_numpy(label.T_21[:3, :3]), atol=1e-6)
    assert tg.dynamic[0, :40].numpy().tolist() == label.dynamic[:40].tolist()
    assert torch.equal(rb.R[0], torch.eye(3))  # trans (the identity here) stays apart


def test_replay_walks_a_seeded_permutation_every_sample_once_per_pass(
    sim_data: Path,
) -> None:
    samples = PairDataset.from_logs(find_logs(sim_data), "visc", 64).samples
    n = len(samples)
    a, b = ReplayStream(samples, 4, seed=1), ReplayStream(samples, 4, seed=1)
    walk = [i for _ in range(n) for i in a.next_indices()][: 2 * n]
    assert sorted(walk[:n]) == list(range(n))
    assert sorted(walk[n:]) == list(range(n))
    assert walk[:n] != walk[n:]  # a new permutation each pass
    assert [i for _ in range(n) for i in b.next_indices()][: 2 * n] == walk
    assert ReplayStream(samples, 4, seed=2).next_indices() != walk[:4]
    batch = ReplayStream(samples, 3, seed=0).next_batch()
    assert batch.pc1.shape[0] == 3
    assert batch.targets is not None


def test_select_best_takes_the_lowest_real_loss_among_those_that_did_not_forget() -> None:
    history: list[tuple[int, float, float | None]] = [
        (0, 1.0, 2.0),
        (10, 0.6, 2.1),
        (20, 0.4, 2.5),  # lowest real loss, but forgot the simulation by 25 %
        (30, 0.5, 2.2),
    ]
    assert select_best(history, 0.1) == (30, 0.5)
    assert select_best(history, 0.3) == (20, 0.4)
    assert select_best([(0, 1.0, 2.0), (10, 1.2, 1.0)], 0.1) == (0, 1.0)
    assert select_best([(0, 1.0, None), (5, 0.9, None)], 0.0) == (5, 0.9)


@pytest.fixture
def folders(tmp_path: Path) -> tuple[Path, Path, Path]:
    train = write_pairs(tmp_path / "train", range(4))
    val = write_pairs(tmp_path / "val", range(10, 12))
    return train, val, tiny_run(tmp_path / "init")


def _config(folders: tuple[Path, Path, Path], out: Path, **kw: object) -> FinetuneConfig:
    train, val, init = folders
    base = {"steps": 4, "batch_size": 2, "lr": 3e-3, "val_every": 2, "log_every": 2}
    return FinetuneConfig(
        init=str(init), data=str(train), val=str(val), out=str(out), device="cpu", **base | kw
    )


def test_selection_reads_the_val_pairs_but_never_their_trans(
    folders: tuple[Path, Path, Path], tmp_path: Path
) -> None:
    train, val, init = folders
    wrong = tmp_path / "val-wrong-trans"
    wrong.mkdir()
    for p in read_pairs(val):
        d = pair_dict(p.pc1, p.pc2, p.dt, se3(np.eye(3), np.array([3.0, -2.0, 1.0])))
        (wrong / p.path.name).write_text(json.dumps(d))
    other = write_pairs(tmp_path / "val-other", range(20, 22))
    runs = {}
    for name, v in (("val", val), ("wrong", wrong), ("other", other)):
        cfg = _config((train, v, init), tmp_path / name, trans_weight=1.0)
        runs[name] = finetune(cfg, stream=io.StringIO()).history
    assert runs["wrong"] == runs["val"]
    assert [r for _, r, _ in runs["other"]] != [r for _, r, _ in runs["val"]]


def test_replayed_simulation_acts_and_is_validated_on_held_out_logs(
    folders: tuple[Path, Path, Path], tmp_path: Path, sim_data: Path
) -> None:
    plain = finetune(_config(folders, tmp_path / "plain"), stream=io.StringIO())
    mixed = finetune(
        _config(folders, tmp_path / "mixed", replay=str(sim_data), replay_val_pairs=4),
        stream=io.StringIO(),
    )
    assert all(s is None for _, _, s in plain.history)
    assert all(s is not None for _, _, s in mixed.history)
    a, _ = load_model(tmp_path / "plain", "last")
    b, _ = load_model(tmp_path / "mixed", "last")
    assert any(not torch.equal(x, y) for x, y in zip(a.parameters(), b.parameters(), strict=True))
    manifest = load_checkpoint(tmp_path / "mixed", "best").manifest
    assert manifest["train_config"]["supervision"] == "real:self+pseudo+seg+replay:visc"
    replay = manifest["data"]["replay"]
    assert set(replay["train"]["logs"]).isdisjoint(replay["val"]["logs"])
    assert replay["val"]["pairs"] == 4
