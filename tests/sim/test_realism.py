"""The realism metrics on synthetic frame sets with known distances, and the frame readers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.logs import LogWriter
from sim.realism import (
    FrameLimits,
    RealismInputError,
    RealismNotFoundError,
    compare,
    from_pairs,
    from_sequences,
    ks_statistic,
    nearest_distances,
    read_mcap_frames,
    read_tj4d_frames,
    realism_figure,
    samples,
    table,
    wasserstein_1d,
)


def _cloud(rng: np.random.Generator, n: int, shift: float = 0.0) -> np.ndarray:
    xyz = rng.uniform([5.0, -10.0, -1.0], [40.0, 10.0, 1.0], (n, 3))
    xyz[:, 0] += shift
    return np.column_stack([xyz, rng.normal(-3.0, 1.0, n), rng.normal(0.0, 5.0, n)])


def test_wasserstein_of_a_shifted_sample_is_the_shift_and_ks_of_disjoint_samples_is_one() -> None:
    a = np.random.default_rng(0).normal(0.0, 1.0, 500)
    assert wasserstein_1d(a, a + 2.5) == pytest.approx(2.5)
    assert wasserstein_1d(a, a) == 0.0
    assert ks_statistic(a, a + 100.0) == 1.0
    assert ks_statistic(a, a) == 0.0


def test_distances_match_hand_computed_values() -> None:
    # CDFs of {0, 1} and {0, 2}: equal below 1, then 1.0 vs 0.5 on [1, 2): area 0.5, gap 0.5
    assert wasserstein_1d(np.array([0.0, 1.0]), np.array([0.0, 2.0])) == pytest.approx(0.5)
    assert ks_statistic(np.array([0.0, 1.0]), np.array([0.0, 2.0])) == pytest.approx(0.5)
    # samples of different sizes: {0} vs {0, 0, 3}: CDFs 1 and 2/3 on [0, 3), area 1/3 * 3
    assert wasserstein_1d(np.array([0.0]), np.array([0.0, 0.0, 3.0])) == pytest.approx(1.0)
    with pytest.raises(ValueError, match="at least one value"):
        wasserstein_1d(np.zeros(0), np.ones(3))


def test_nearest_distances_exclude_the_point_itself() -> None:
    p = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [3.0, 4.0, 0.0]])
    assert nearest_distances(p, p, exclude_self=True).tolist() == [3.0, 3.0, 4.0]
    assert nearest_distances(p, p).tolist() == [0.0, 0.0, 0.0]
    assert np.isinf(nearest_distances(p[:1], p[:1], exclude_self=True)).all()


def test_quantities_of_a_known_frame() -> None:
    frame = np.array([[10.0, 0.0, 0.0, -2.0, 5.0], [0.0, 10.0, 10.0, 1.0, -5.0]])
    nxt = frame + np.array([1.0, 0.0, 0.0, 0.0, 0.0])
    s = samples(from_pairs("known", [(frame, nxt)]))
    assert s["range"] == pytest.approx([10.0, np.sqrt(200.0)])
    assert s["azimuth"] == pytest.approx([0.0, 90.0])
    assert s["elevation"] == pytest.approx([0.0, 45.0])
    assert s["z"].tolist() == [0.0, 10.0]
    assert s["v_r"].tolist() == [-2.0, 1.0]
    assert s["rcs"].tolist() == [5.0, -5.0]
    assert s["points"].tolist() == [2.0]
    assert s["spacing"] == pytest.approx([np.sqrt(300.0)] * 2)
    assert s["displacement"] == pytest.approx([1.0, 1.0])


def test_a_set_against_itself_is_at_distance_zero_and_a_shifted_one_is_not() -> None:
    rng = np.random.default_rng(1)
    seq = [_cloud(rng, 200) for _ in range(6)]
    real = from_sequences("real", [seq])
    shifted = from_sequences("sim", [[c + np.array([0, 0, 2.0, 0, 0]) for c in seq]])
    report = compare(real, [real, shifted])
    same, moved = report.comparisons
    assert all(r.wasserstein == 0.0 and r.ks == 0.0 for r in same.rows)
    assert moved.row("z").wasserstein == pytest.approx(2.0)
    assert moved.row("v_r").wasserstein == 0.0
    assert moved.row("points").ks == 0.0
    assert report.as_dict()["schema_version"] == 1
    text = table(report)
    assert "| z (m) |" in text
    assert "W [1]/[last]" in text


def test_sequences_give_successors_within_a_sequence_only() -> None:
    rng = np.random.default_rng(2)
    fs = from_sequences("s", [[_cloud(rng, 5) for _ in range(3)], [_cloud(rng, 5)]])
    assert [s is None for s in fs.successors] == [False, False, True, True]
    assert len(samples(fs)["displacement"]) == 10


def test_frame_limits_cut_points_and_frames_and_drop_non_finite_rows() -> None:
    rng = np.random.default_rng(3)
    cloud = _cloud(rng, 50)
    cloud[0, 2] = np.nan
    fs = from_sequences("s", [[cloud] * 5], limits=FrameLimits(max_frames=3, max_points=20))
    assert len(fs.frames) == 3
    assert [len(f) for f in fs.frames] == [19, 19, 19]


def _write_log(path: Path, clouds: list[np.ndarray]) -> None:
    with LogWriter(path) as out:
        for k, c in enumerate(clouds):
            out.write_radar(1_000_000_000 + k * 100_000_000, c.astype(np.float32))


def test_mcap_frames_are_read_per_log_from_vehicle_folders(tmp_path: Path) -> None:
    rng = np.random.default_rng(4)
    (tmp_path / "sim-car-000").mkdir()
    clouds = [_cloud(rng, 30) for _ in range(4)]
    _write_log(tmp_path / "sim-car-000" / "a.mcap", clouds)
    _write_log(tmp_path / "b.mcap", clouds[:2])
    fs = read_mcap_frames(tmp_path)
    assert len(fs.frames) == 6
    # sorted by path: b.mcap (2 frames), then sim-car-000/a.mcap (4)
    assert [s is None for s in fs.successors] == [False, True, False, False, False, True]
    got = sorted(f[0, 0] for f in fs.frames)
    assert got == pytest.approx(sorted([c[0, 0] for c in clouds] + [c[0, 0] for c in clouds[:2]]))


def test_mcap_reader_refuses_missing_folders_oversized_and_broken_files(tmp_path: Path) -> None:
    with pytest.raises(RealismNotFoundError, match="no such folder"):
        read_mcap_frames(tmp_path / "absent")
    with pytest.raises(RealismNotFoundError, match="mcap"):
        read_mcap_frames(tmp_path)
    (tmp_path / "x.mcap").write_bytes(b"not an mcap file at all" * 10)
    with pytest.raises(RealismInputError, match=r"x\.mcap"):
        read_mcap_frames(tmp_path)
    with pytest.raises(RealismInputError, match="more than 100"):
        read_mcap_frames(tmp_path, FrameLimits(max_file_bytes=100))
    (tmp_path / "y.mcap").write_bytes(b"x" * 200)
    with pytest.raises(RealismInputError, match="in all, more than 300"):
        read_mcap_frames(tmp_path, FrameLimits(max_total_bytes=300))
    with pytest.raises(RealismInputError, match="2 files, more than 1"):
        read_mcap_frames(tmp_path, FrameLimits(max_files=1))


def test_tj4d_frames_take_power_and_split_sequences_at_gaps(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    for stem in ("070070", "070071", "070075"):
        rows = rng.normal(size=(7, 8)).astype("<f4")
        rows[:, 5] = 42.0  # power
        rows.tofile(tmp_path / f"{stem}.bin")
    fs = read_tj4d_frames(tmp_path)
    assert fs.intensity == "power"
    assert [len(f) for f in fs.frames] == [7, 7, 7]
    assert all((f[:, 4] == 42.0).all() for f in fs.frames)
    assert [s is None for s in fs.successors] == [False, True, True]
    (tmp_path / "070076.bin").write_bytes(b"\0" * 12)
    with pytest.raises(RealismInputError, match=r"070076\.bin"):
        read_tj4d_frames(tmp_path)


def test_figure_is_a_png(tmp_path: Path) -> None:
    rng = np.random.default_rng(6)
    real = samples(from_sequences("r", [[_cloud(rng, 40) for _ in range(3)]]))
    sim = samples(from_sequences("s", [[_cloud(rng, 40, 5.0) for _ in range(3)]]))
    out = realism_figure(tmp_path / "f.png", real, [sim], ["sim"])
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
