"""The ``arterial-car`` scenario: registered, its drive and radar, seeds, frames inside the FoV."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shared.ids import sha256_file
from shared.logs import read_log
from shared.truth import load_truth
from sim import make_config, simulate_drive
from sim.arterial import ARTERIAL_SPEEDS
from sim.arterial_radar import ARTERIAL_RADAR_CHANGES
from sim.config import SCENARIOS, SUBURBAN_RADAR
from sim.radar import GHOST, REAL
from sim.suburban_route import START_STILL_S, plan_suburban

NOISE_FREE = {
    "range_noise_m": 0.0,
    "azimuth_noise_deg": 0.0,
    "elevation_noise_deg": 0.0,
    "elevation_shared_noise_deg": 0.0,
}


def test_the_scenario_is_registered_with_its_own_radar_and_given_fields_win() -> None:
    assert "arterial-car" in SCENARIOS
    c = make_config(scenario="arterial-car", radar={"max_range_m": 60.0})
    assert c.radar.max_range_m == 60.0
    for key, value in {**SUBURBAN_RADAR, **ARTERIAL_RADAR_CHANGES}.items():
        if key != "max_range_m":
            assert getattr(c.radar, key) == value
    assert make_config(scenario="suburban-car").radar.model_dump().items() >= SUBURBAN_RADAR.items()


def _standing_runs(v: np.ndarray, dt: float) -> list[float]:
    """Lengths (s) of the runs of standing samples that start and end inside ``v``."""
    still = np.concatenate([[False], v < 0.05, [False]]).astype(np.int8)
    starts, ends = np.flatnonzero(np.diff(still) == 1), np.flatnonzero(np.diff(still) == -1)
    return [(b - a) * dt for a, b in zip(starts, ends, strict=True) if a > 0 and b < len(v)]


def test_the_ego_stands_as_long_as_the_wltc_medium_phase_over_long_drives() -> None:
    dt, shares, stops = 0.1, [], []
    for seed in range(200):
        route = plan_suburban(np.random.default_rng(seed), 600.0, ARTERIAL_SPEEDS)
        t = np.arange(START_STILL_S + dt, 600.0, dt)
        _, v, a, _ = route.profile.evaluate(t)
        shares.append(float(np.mean(v < 0.05)))
        stops += _standing_runs(v, dt)
        assert v.max() <= ARTERIAL_SPEEDS.cruise[1] + 1e-9
        assert np.abs(a).max() <= ARTERIAL_SPEEDS.accel + 1e-6
    # WLTC class 3b medium phase: 49 of 434 s standing; 200 drives give it within 0.004 (1 sd)
    assert abs(np.mean(shares) - 49 / 434) < 0.015
    lo, hi = ARTERIAL_SPEEDS.stop_hold
    assert len(stops) > 100
    # a stop is its hold plus the last and first instants of the speed changes around it
    assert min(stops) >= lo - 1e-9
    assert max(stops) <= hi + 1.0


def test_the_ego_slows_below_its_cruise_speeds_only_to_stop_or_start() -> None:
    t = np.arange(0.0, 600.0, 0.1)
    slow_seen = 0
    for seed in range(20):
        route = plan_suburban(np.random.default_rng(seed), 600.0, ARTERIAL_SPEEDS)
        _, v, _, _ = route.profile.evaluate(t)
        assert (v[t < START_STILL_S] == 0.0).all()
        standing = t[v < 0.05]
        # the longest change to or from a stop: 16.5 m/s at 2.5 m/s² braking, 12.4 s
        slow = t[(v < ARTERIAL_SPEEDS.cruise[0]) & (v >= 0.05)]
        gaps = np.abs(slow[:, None] - standing[None, :]).min(axis=1)
        assert gaps.max() <= 12.5
        slow_seen += len(slow)
    assert slow_seen > 0


def _drive(out: Path, seed: int) -> tuple[Path, Path]:
    config = make_config(
        scenario="arterial-car", seconds=2.0, seed=seed, radar=NOISE_FREE, depth={"enabled": False}
    )
    r = simulate_drive(config, out)
    return r.mcap, r.truth


@pytest.fixture(scope="module")
def arterial(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    return _drive(tmp_path_factory.mktemp("arterial"), 7)


def test_a_drive_generates_radar_frames(arterial: tuple[Path, Path]) -> None:
    mcap, _ = arterial
    assert mcap.name == "arterial-car-s7-000.mcap"
    log = read_log(mcap, load_images=False)
    assert len(log.radar) == 20
    assert min(len(f.points) for f in log.radar) > 50


def test_the_same_seed_gives_the_same_bytes_and_another_seed_others(
    arterial: tuple[Path, Path], tmp_path: Path
) -> None:
    again = _drive(tmp_path / "again", 7)
    other = _drive(tmp_path / "other", 8)
    assert [sha256_file(p) for p in again] == [sha256_file(p) for p in arterial]
    assert sha256_file(other[0]) != sha256_file(arterial[0])


def test_noise_free_points_stay_inside_the_sensors_field_of_view_and_range(
    arterial: tuple[Path, Path],
) -> None:
    truth = load_truth(arterial[1])
    pts = truth["radar_points"].astype(np.float64)
    r = np.linalg.norm(pts[:, :3], axis=1)
    az = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    el = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    c = make_config(scenario="arterial-car").radar
    assert (truth["radar_kind"] == REAL).sum() > 1000
    # a detection is its cell's power-weighted centroid, a little inside the sphere of its range
    assert r.min() >= c.min_range_m - 0.3
    assert r.max() <= c.max_range_m + c.range_resolution_m + 0.01  # a range twin, one cell on
    assert np.abs(az).max() <= c.fov_azimuth_deg + 0.1
    assert np.abs(el - c.elevation_boresight_deg).max() <= c.fov_elevation_deg + 0.2


def test_a_quarter_of_strong_detections_return_by_the_road_below_the_ground(
    arterial: tuple[Path, Path],
) -> None:
    truth = load_truth(arterial[1])
    offsets, kind = truth["radar_offsets"], truth["radar_kind"]
    pts = truth["radar_points"][:, :3].astype(np.float64)
    ghosts = 0
    for k in range(truth.radar_frames):
        rows = np.arange(offsets[k], offsets[k + 1])
        mirrored = rows[kind[rows] == GHOST]
        T = truth["radar_pose"][k]
        z_world = pts[mirrored] @ T[2, :3] + T[2, 3]
        assert (z_world < 0.0).all()  # the suburban road is the plane z = 0
        ghosts += len(mirrored)
    assert ghosts >= 5 * truth.radar_frames  # at the former 3 %: 36 in these 20 frames
