"""The ``suburban-car`` scenario: its radar defaults, a valid log, points inside the FoV."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from ingest.settings import ValidationSettings
from ingest.validation import validate_log
from shared.logs import TopicNames, read_log
from shared.truth import load_truth
from sim import RadarConfig, make_config, simulate_drive
from sim.config import SUBURBAN_RADAR
from sim.radar import CLUTTER, GHOST, REAL
from sim.suburban_route import SPEED_RANGE, START_STILL_S, plan_suburban

NOISE_FREE = {"range_noise_m": 0.0, "azimuth_noise_deg": 0.0, "elevation_noise_deg": 0.0}


def test_the_scenario_starts_from_its_own_radar_and_given_fields_win() -> None:
    c = make_config(scenario="suburban-car", radar={"max_range_m": 60.0})
    assert c.radar.max_range_m == 60.0
    assert c.radar.elevation_boresight_deg == SUBURBAN_RADAR["elevation_boresight_deg"]
    assert c.radar.stc_range_m == SUBURBAN_RADAR["stc_range_m"]
    assert make_config(scenario="urban-car").radar == RadarConfig()  # others keep the defaults
    assert c.resolved_rig.radar.xyz[2] > make_config().resolved_rig.radar.xyz[2]


def test_the_ego_cruises_at_real_speeds_after_standing_still() -> None:
    route = plan_suburban(np.random.default_rng(3), 60.0)
    t = np.arange(0.0, 60.0, 0.1)
    _, v, a, _ = route.profile.evaluate(t)
    assert (v[t < START_STILL_S] == 0.0).all()
    assert v.max() <= SPEED_RANGE[1] + 1e-9
    assert np.median(v[t > 15.0]) >= SPEED_RANGE[0]
    assert np.abs(a).max() <= 2.5 + 1e-6


@pytest.fixture(scope="module")
def suburban(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    config = make_config(scenario="suburban-car", seconds=3.0, seed=4, radar=NOISE_FREE)
    r = simulate_drive(config, tmp_path_factory.mktemp("suburban"))
    assert r.vehicle == "sim-car-000"
    assert r.log == "suburban-car-s4-000"
    return r.mcap, r.truth


def test_a_drive_writes_a_log_that_passes_the_ingest_validator(suburban: tuple[Path, Path]) -> None:
    mcap, _ = suburban
    reasons, facts = validate_log(mcap, TopicNames(), ValidationSettings(), 1 << 40)
    assert reasons == []
    assert facts is not None
    log = read_log(mcap, load_images=False)
    assert len(log.radar) == 30
    assert min(len(f.points) for f in log.radar) > 50


def test_noise_free_points_stay_inside_the_field_of_view_and_range(
    suburban: tuple[Path, Path],
) -> None:
    _, truth_path = suburban
    truth = load_truth(truth_path)
    pts = truth["radar_points"].astype(np.float64)
    kind = truth["radar_kind"]
    r = np.linalg.norm(pts[:, :3], axis=1)
    az = np.degrees(np.arctan2(pts[:, 1], pts[:, 0]))
    el = np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1])))
    c = make_config(scenario="suburban-car").radar
    assert set(np.unique(kind)) <= {REAL, GHOST, CLUTTER}
    assert (kind == REAL).sum() > 1000
    # a detection is its cell's power-weighted centroid, a little inside the sphere of its range
    assert r.min() >= c.min_range_m - 0.3
    assert r.max() <= c.max_range_m + 0.01
    assert np.abs(az).max() <= c.fov_azimuth_deg + 0.1
    off = el - c.elevation_boresight_deg
    assert np.abs(off).max() <= c.fov_elevation_deg + 0.2
    # the 25 m sensitivity time control leaves few points near the radar
    assert (r < 10.0).mean() < 0.15
