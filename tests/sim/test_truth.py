"""The ground-truth side files: plain numpy, self-describing, checked on load."""

from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import pytest

from shared.truth import REQUIRED, TruthError, TruthNotFoundError, load_depth, load_truth, write_npz
from sim import DriveResult


def test_truth_is_plain_numpy_and_self_describing(urban_drive: DriveResult) -> None:
    with np.load(urban_drive.truth, allow_pickle=False) as data:  # no project code needed
        assert set(REQUIRED) <= set(data.files)
        assert int(data["schema_version"][0]) == 1
        assert data["body_quaternion"].shape == (500, 4)
        assert data["camera_dynamic_mask"].shape == (100, 480, 80)
        assert data["radar_offsets"][-1] == len(data["radar_points"]) == len(data["radar_flow"])
        assert data["imu_accel_noise_density"] > 0
    truth = load_truth(urban_drive.truth)
    mask = truth.dynamic_mask(60)
    assert mask.shape == (480, 640)
    assert mask.dtype == bool
    depth = load_depth(urban_drive.depth or Path())
    assert len(depth["depth_t_ns"]) == 50  # every second camera frame
    assert depth["depth_offsets"][-1] == len(depth["depth_points"]) > 1000


def test_truth_loader_names_what_is_wrong(tmp_path: Path, urban_drive: DriveResult) -> None:
    with pytest.raises(TruthNotFoundError, match="no such"):
        load_truth(tmp_path / "missing.gt.npz")
    junk = tmp_path / "junk.gt.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(TruthError, match=r"junk\.gt\.npz"):
        load_truth(junk)
    with np.load(urban_drive.truth) as data:
        arrays = {k: data[k] for k in data.files}
    write_npz(tmp_path / "v9.gt.npz", {**arrays, "schema_version": np.array([9])})
    with pytest.raises(TruthError, match="schema_version"):
        load_truth(tmp_path / "v9.gt.npz")
    del arrays["radar_flow"]
    write_npz(tmp_path / "cut.gt.npz", arrays)
    with pytest.raises(TruthError, match="radar_flow"):
        load_truth(tmp_path / "cut.gt.npz")
    assert zipfile.is_zipfile(urban_drive.truth)
