"""``visc label`` and ``visc eval labels`` on the simulated drive (truth trajectory as TUM)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from odometry.pipeline import write_tum
from shared.labels import read_shard
from shared.logs import LogWriter, read_log
from tests.supervision.drives import Drive
from visc.cli import main

EVAL_KEYS = {
    "static_epe_m",
    "dynamic_epe_m",
    "dynamic_rigid_only_epe_m",
    "mask_precision",
    "mask_recall",
    "labelled_share",
}


@pytest.fixture
def copied(drive: Drive, tmp_path: Path) -> tuple[Path, Path]:
    log = tmp_path / "sim-drone-000" / "drone-log.mcap"
    log.parent.mkdir()
    shutil.copy(drive.mcap, log)
    traj = drive.trajectory()
    tum = tmp_path / "truth.tum"
    write_tum(tum, traj.t_ns, traj.T_world_body)
    return log, tum


def test_label_writes_the_shard_beside_the_log_and_eval_scores_it(
    copied: tuple[Path, Path], drive: Drive, capsys: pytest.CaptureFixture[str]
) -> None:
    log, tum = copied
    assert main(["label", str(log), "--trajectory", str(tum), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    out = log.with_name("drone-log.labels.npz")
    assert summary["out"] == str(out)
    shard = read_shard(out)
    assert shard.log_id == "drone-log"
    assert shard.vehicle_id == "sim-drone-000"
    assert summary["pairs"] == len(shard)
    assert main(["eval", "labels", str(log), "--gt", str(drive.truth), "--json"]) == 0
    scores = json.loads(capsys.readouterr().out)
    assert set(scores) >= EVAL_KEYS
    assert scores["static_epe_m"] < 0.01


def test_label_of_a_log_without_radar_exits_3(
    copied: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    log, tum = copied
    src = read_log(log, load_images=False)
    bare = tmp_path / "bare.mcap"
    with LogWriter(bare) as w:
        w.write_tf_static(src.start_ns, src.static_transforms)
        w.write_imu_batch(src.imu)
    assert main(["label", str(bare), "--trajectory", str(tum)]) == 3
    assert "radar" in capsys.readouterr().err


def test_worker_with_an_empty_queue_stops_when_asked_to_until_empty(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["--data-dir", str(tmp_path), "label", "--worker", "--until-empty", "--json"]
    assert main([*args, "--worker-id", "w-1"]) == 0
    counts = json.loads(capsys.readouterr().out)
    assert counts["idle"] == 1
    assert counts["done"] == 0


def test_a_settings_file_tunes_labelling_and_the_shard_hash_follows_it(
    copied: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from supervision import SupervisionConfig

    log, tum = copied
    tuned = SupervisionConfig(flow_preset="fast", doppler_k=3.0)
    config = tmp_path / "visc.toml"
    config.write_text('[labeler.supervision]\nflow_preset = "fast"\ndoppler_k = 3.0\n')
    out = tmp_path / "tuned.npz"
    args = ["label", str(log), "--trajectory", str(tum), "--out", str(out)]
    assert main(["--config", str(config), *args]) == 0
    assert read_shard(out).config_hash == tuned.config_hash()
    assert tuned.config_hash() != SupervisionConfig(flow_preset="fast").config_hash()
    capsys.readouterr()


def test_eval_labels_draws_the_pair_figure(
    copied: tuple[Path, Path], drive: Drive, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import cv2

    log, tum = copied
    out = tmp_path / "labels.npz"
    assert main(["label", str(log), "--trajectory", str(tum), "--out", str(out)]) == 0
    figure = tmp_path / "img" / "pair.png"
    args = ["eval", "labels", str(log), "--gt", str(drive.truth), "--labels", str(out)]
    capsys.readouterr()
    assert main([*args, "--figure", str(figure), "--pair", "3", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["figure"] == str(figure)
    picture = cv2.imread(str(figure))
    assert picture is not None
    h, w, _ = picture.shape
    assert (h, w) == (2 * 520 + 34, 2 * 520)  # two rows of two panels and a legend
    assert len(np.unique(picture.reshape(-1, 3), axis=0)) > 10  # something was drawn
    assert main([*args, "--figure", str(figure), "--pair", "99999"]) == 3


def test_the_flow_preset_flag_offers_the_configs_presets_and_overrides_the_setting() -> None:
    import argparse
    import typing

    from edge_agent.commands.label import FLOW_PRESETS as EDGE_PRESETS
    from labeler.commands.label import FLOW_PRESETS, supervision_config
    from labeler.settings import LabelerSettings
    from supervision.config import SupervisionConfig

    presets = typing.get_args(SupervisionConfig.model_fields["flow_preset"].annotation)
    assert FLOW_PRESETS == EDGE_PRESETS == presets
    settings = LabelerSettings()
    default = supervision_config(settings, argparse.Namespace(flow_preset=None))
    assert default == settings.labeler.supervision
    medium = supervision_config(settings, argparse.Namespace(flow_preset="medium"))
    assert medium.flow_preset == "medium"
    assert medium.config_hash() != default.config_hash()
