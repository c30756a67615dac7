"""``visc vehicle add --model`` and ``visc vehicle provision``: a new vehicle is given the fleet's
current release sequence of its model as its minimum, in an edge settings file it loads as is."""

from __future__ import annotations

from pathlib import Path

from edge_agent.settings import EdgeAgentSettings
from shared.catalog import open_catalog
from shared.config import CatalogSettings, load_settings
from tests.ingest.process import visc

NAME = "radar-flow"


def catalog_url(data_dir: Path) -> str:
    return f"sqlite:///{data_dir / 'catalog.sqlite'}"


def issue_releases(data_dir: Path, count: int) -> None:
    """``count`` releases of one promoted version in the fleet's catalog (records unread there)."""
    data_dir.mkdir(parents=True, exist_ok=True)
    with open_catalog(CatalogSettings(url=catalog_url(data_dir))) as catalog:
        catalog.add_model(NAME, "v1", "a" * 64, f"models/{NAME}/v1/model.safetensors")
        catalog.promote_model(NAME, "v1")
        for _ in range(count):
            catalog.issue_release(NAME, "v1", lambda seq, _t: {"sequence": seq, "version": "v1"})


def test_vehicle_add_with_a_model_writes_its_settings_with_the_fleets_release_as_minimum(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    issue_releases(data, 3)
    out = tmp_path / "car-a.toml"
    done = visc(data, "vehicle", "add", "car-a", "--key-out", str(tmp_path / "car-a.key"),
                "--model", NAME, "--settings-out", str(out))  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "minimum release 3" in done.stdout
    edge = load_settings(EdgeAgentSettings, out).edge
    assert (edge.vehicle, edge.model_name, edge.model_min_release) == ("car-a", NAME, 3)
    again = visc(data, "vehicle", "provision", "car-a", "--model", NAME, "--settings-out", str(out))
    assert again.returncode == 2  # the settings file exists: never overwritten
    assert "exists" in again.stderr


def test_provision_gives_a_registered_vehicle_the_current_minimum_and_zero_before_any_release(
    tmp_path: Path,
) -> None:
    data = tmp_path / "data"
    done = visc(data, "vehicle", "add", "car-b", "--public-key", "ab" * 32)
    assert done.returncode == 0, done.stderr
    first = tmp_path / "first.toml"
    early = visc(data, "vehicle", "provision", "car-b", "--model", NAME, "--settings-out",
                 str(first))  # fmt: skip
    assert early.returncode == 0, early.stderr
    assert "no release yet" in early.stdout
    assert load_settings(EdgeAgentSettings, first).edge.model_min_release == 0
    issue_releases(data, 2)
    later = tmp_path / "later.toml"
    assert visc(data, "vehicle", "provision", "car-b", "--model", NAME, "--settings-out",
                str(later)).returncode == 0  # fmt: skip
    assert load_settings(EdgeAgentSettings, later).edge.model_min_release == 2
    unknown = visc(data, "vehicle", "provision", "car-zz", "--model", NAME, "--settings-out",
                   str(tmp_path / "zz.toml"))  # fmt: skip
    assert unknown.returncode == 4
    assert not (tmp_path / "zz.toml").exists()
