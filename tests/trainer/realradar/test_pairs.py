"""The raflow-demo pair loader: round trip, refusals naming the file, the trans convention."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from shared.geometry import se3
from tests.system_parts import part_missing
from tests.trainer.realradar.scenes import scene, write_pairs
from trainer.realradar import (
    RealPairError,
    RealPairNotFoundError,
    pair_dict,
    read_pair,
    read_pairs,
)

DEMO = Path(__file__).resolve().parents[4] / "shared" / "data" / "raflow-demo"


def _write(path: Path, data: Any) -> Path:
    path.write_text(json.dumps(data))
    return path


def _base() -> dict[str, Any]:
    sc = scene(0)
    return pair_dict(sc["pc1"], sc["pc2"], 0.1, sc["T_12"], sc["flow"], sc["static"])  # type: ignore[arg-type]


def test_a_written_pair_reads_back_with_its_points_transform_and_truth(tmp_path: Path) -> None:
    sc = scene(3)
    d = pair_dict(sc["pc1"], sc["pc2"], 0.1, sc["T_12"], sc["flow"], sc["static"])  # type: ignore[arg-type]
    pair = read_pair(_write(tmp_path / "radar_seqs-0_samples-3.json", d))
    assert pair.name == "radar_seqs-0_samples-3"
    assert pair.pc1.shape == (48, 5)
    assert pair.pc1.dtype == np.float32
    np.testing.assert_allclose(pair.pc1, sc["pc1"], rtol=1e-6, atol=1e-5)
    np.testing.assert_allclose(pair.pc2, sc["pc2"], rtol=1e-6, atol=1e-5)
    np.testing.assert_array_equal(pair.T_12, sc["T_12"])
    assert pair.dt == 0.1
    assert pair.has_truth
    np.testing.assert_allclose(pair.flow, sc["flow"], atol=1e-6)  # type: ignore[arg-type]
    np.testing.assert_array_equal(pair.static, sc["static"])


def test_a_pair_with_empty_gt_and_mask_has_no_truth(tmp_path: Path) -> None:
    sc = scene(1)
    d = pair_dict(sc["pc1"], sc["pc2"], 0.1, sc["T_12"])  # type: ignore[arg-type]
    pair = read_pair(_write(tmp_path / "p.json", d))
    assert d["gt"] == []
    assert d["mask"] == []
    assert pair.flow is None
    assert pair.static is None
    assert not pair.has_truth


def test_a_static_point_takes_the_flow_of_the_inverse_of_trans(tmp_path: Path) -> None:
    # The vehicle moves 1 m forward: trans (frame 2 into frame 1) has translation +1 m in x.
    # A static point 10 m ahead is 9 m ahead in frame 2: flow (-1, 0, 0), so pc1 + flow = pc2.
    d = _base()
    d["trans"] = se3(np.eye(3), np.array([1.0, 0.0, 0.0])).tolist()
    for k, v in zip(("car_loc_x", "car_loc_y", "car_loc_z"), (10.0, 0.0, 0.0), strict=True):
        d["pc1"][k][0] = v
    pair = read_pair(_write(tmp_path / "p.json", d))
    np.testing.assert_allclose(pair.rigid_flow[0], [-1.0, 0.0, 0.0], atol=1e-12)
    np.testing.assert_allclose(pair.T_21[:3, 3], [-1.0, 0.0, 0.0])


def test_the_rigid_flow_carries_static_points_onto_frame_two(tmp_path: Path) -> None:
    sc = scene(2, n_dynamic=0)
    pair = read_pair(_write(tmp_path / "p.json", pair_dict(sc["pc1"], sc["pc2"], 0.1, sc["T_12"])))  # type: ignore[arg-type]
    np.testing.assert_allclose(pair.pc1[:, :3] + pair.rigid_flow, pair.pc2[:, :3], atol=1e-4)


def _drop(d: dict[str, Any], *keys: str) -> dict[str, Any]:
    target = d
    for k in keys[:-1]:
        target = target[k]
    del target[keys[-1]]
    return d


def _set(d: dict[str, Any], value: Any, *keys: str) -> dict[str, Any]:
    target = d
    for k in keys[:-1]:
        target = target[k]
    target[keys[-1]] = value
    return d


def _nan(d: dict[str, Any]) -> dict[str, Any]:
    d["pc2"]["car_loc_y"][5] = float("nan")
    return d


BAD = {
    "missing trans": (lambda d: _drop(d, "trans"), r"missing keys \['trans'\]"),
    "missing pc1": (lambda d: _drop(d, "pc1"), r"missing keys \['pc1'\]"),
    "missing rcs": (lambda d: _drop(d, "pc1", "rcs"), r"pc1 lacks \['rcs'\]"),
    "unequal lists": (
        lambda d: _set(d, d["pc1"]["car_vel_r"][:-1], "pc1", "car_vel_r"),
        "pc1 lists differ in length",
    ),
    "nan": (_nan, r"pc2 has NaN or inf in \['car_loc_y'\]"),
    "scaled trans": (
        lambda d: _set(d, (2 * np.eye(4)).tolist(), "trans"),
        "trans is not a rigid transform",
    ),
    "reflecting trans": (
        lambda d: _set(d, np.diag([1.0, -1.0, 1.0, 1.0]).tolist(), "trans"),
        "trans is not a rigid transform",
    ),
    "3x3 trans": (lambda d: _set(d, np.eye(3).tolist(), "trans"), "trans must be 4x4"),
    "zero interval": (lambda d: _set(d, 0.0, "interval"), "interval must be a positive"),
    "short gt": (lambda d: _set(d, d["gt"][:-1], "gt"), "gt must hold 48 flow vectors"),
    "gt without mask": (lambda d: _set(d, [], "mask"), "gt and mask must both be given"),
    "gt not a list": (lambda d: _set(d, 3.0, "gt"), "gt and mask must be lists"),
    "mask of twos": (lambda d: _set(d, [2] * 48, "mask"), "mask values must be 0"),
    "empty cloud": (
        lambda d: _set(d, {k: [] for k in d["pc2"]}, "pc2"),
        "pc2 has no points",
    ),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_malformed_pair_is_refused_with_the_file_named(tmp_path: Path, case: str) -> None:
    change, message = BAD[case]
    path = tmp_path / "radar_seqs-0_samples-7.json"
    path.write_text(json.dumps(change(_base())))  # NaN is written as the token NaN
    with pytest.raises(RealPairError, match=message) as info:
        read_pair(path)
    assert str(path) in str(info.value)


def test_a_file_that_is_not_json_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"pc1": ')
    with pytest.raises(RealPairError, match=r"broken\.json: not a readable JSON file"):
        read_pair(path)


def test_missing_files_and_empty_folders_are_not_found(tmp_path: Path) -> None:
    with pytest.raises(RealPairNotFoundError, match="no such pair file"):
        read_pair(tmp_path / "nope.json")
    with pytest.raises(RealPairNotFoundError, match=r"no \*\.json pair files"):
        read_pairs(tmp_path)


def test_a_folder_reads_in_sample_order(tmp_path: Path) -> None:
    write_pairs(tmp_path, range(1, 12, 3))  # samples 1, 4, 7, 10
    names = [p.name for p in read_pairs(tmp_path)]
    assert names == [f"radar_seqs-9_samples-{s}" for s in (1, 4, 7, 10)]


def test_the_demo_data_measures_v_r_with_the_simulators_sign() -> None:
    """On the real pairs that move, v_r fits +radial(trans flow)/dt better than its negative."""
    if not (DEMO / "train").is_dir():
        part_missing(f"the real raflow-demo pairs are not at {DEMO}")
    agree = []
    for pair in read_pairs(DEMO / "train"):
        if np.linalg.norm(pair.T_12[:3, 3]) < 0.5:
            continue
        xyz = pair.pc1[:, :3].astype(np.float64)
        radial = (pair.rigid_flow * xyz).sum(1) / np.linalg.norm(xyz, axis=1) / pair.dt
        vr = pair.pc1[:, 3]
        agree.append(np.median(np.abs(radial - vr)) < np.median(np.abs(radial + vr)))
    assert len(agree) >= 10
    assert all(agree)


def test_gt_stored_as_three_lists_is_read_as_n_vectors(tmp_path: Path) -> None:
    d = _base()
    flow = np.asarray(d["gt"])
    d["gt"] = flow.T.tolist()
    pair = read_pair(_write(tmp_path / "p.json", d))
    assert pair.flow is not None
    np.testing.assert_allclose(pair.flow, flow, atol=1e-6)
