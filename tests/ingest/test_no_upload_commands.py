"""``visc vehicle add --no-upload``, ``visc vehicle set ID --uploads off|on`` and ``list``."""

from __future__ import annotations

import json
from pathlib import Path

from edge_agent.settings import EdgeAgentSettings
from shared.catalog import open_catalog
from shared.config import CatalogSettings, load_settings
from tests.ingest.process import visc


def uploads_of(data: Path, vehicle: str) -> bool:
    with open_catalog(CatalogSettings(url=f"sqlite:///{data / 'catalog.sqlite'}")) as catalog:
        found = catalog.get_vehicle(vehicle)
    assert found is not None
    return found.uploads


def test_a_no_upload_vehicle_is_registered_listed_and_given_edge_settings_that_keep_logs(
    tmp_path: Path,
) -> None:
    data, out = tmp_path / "data", tmp_path / "car-n.toml"
    key = str(tmp_path / "car-n.key")
    done = visc(data, "vehicle", "add", "car-n", "--no-upload", "--key-out", key,
                "--model", "radar-flow", "--settings-out", str(out))  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "log uploads off" in done.stdout
    assert uploads_of(data, "car-n") is False
    edge = load_settings(EdgeAgentSettings, out).edge
    assert (edge.vehicle, edge.uploads) == ("car-n", False)
    assert visc(data, "vehicle", "add", "car-u", "--public-key", "ab" * 32).returncode == 0
    listed = visc(data, "vehicle", "list", "--json")
    rows = {d["vehicle_id"]: d["uploads"] for d in map(json.loads, listed.stdout.splitlines())}
    assert rows == {"car-n": False, "car-u": True}
    text = visc(data, "vehicle", "list").stdout.splitlines()
    assert [line.split("\t")[:3] for line in text] == [
        ["car-n", "enabled", "uploads off"],
        ["car-u", "enabled", "uploads on"],
    ]
    # The other policy on a second add is refused (exit 6), not applied silently.
    clash = visc(data, "vehicle", "add", "car-u", "--public-key", "ab" * 32, "--no-upload")
    assert clash.returncode == 6
    assert "visc vehicle set car-u --uploads off" in clash.stderr
    assert uploads_of(data, "car-u") is True


def test_set_switches_uploads_both_ways_and_refuses_unknown_vehicles_and_values(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    assert visc(data, "vehicle", "add", "car-s", "--public-key", "cd" * 32).returncode == 0
    off = visc(data, "vehicle", "set", "car-s", "--uploads", "off")
    assert off.returncode == 0, off.stderr
    assert "log uploads off" in off.stdout
    assert uploads_of(data, "car-s") is False
    provisioned = tmp_path / "car-s.toml"
    assert visc(data, "vehicle", "provision", "car-s", "--model", "radar-flow",
                "--settings-out", str(provisioned)).returncode == 0  # fmt: skip
    assert load_settings(EdgeAgentSettings, provisioned).edge.uploads is False
    assert visc(data, "vehicle", "set", "car-s", "--uploads", "on").returncode == 0
    assert uploads_of(data, "car-s") is True
    assert visc(data, "vehicle", "set", "car-zz", "--uploads", "off").returncode == 4
    assert visc(data, "vehicle", "set", "car-s", "--uploads", "maybe").returncode == 2
