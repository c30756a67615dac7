"""Each example settings file of deploy/settings loads with its role's settings class.

Sections are strict (an unknown key fails), but the top level ignores unknown tables, so each
file's tables are also checked against the class's fields: a misspelt ``[ingets]`` fails.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import TypeVar

import pytest

from edge_agent.settings import EdgeAgentSettings
from ingest.settings import IngestSettings
from labeler.settings import LabelerSettings
from shared.config import Settings, load_settings
from shared.errors import ConfigError, InvalidInputError
from tests.deploy.deployfiles import SETTINGS
from tests.deploy.test_commands import model_server_settings
from trainer.settings import TrainerSettings

ROLES: dict[str, type[Settings]] = {
    "ingest.toml": IngestSettings,
    "labeler-worker.toml": LabelerSettings,
    "trainer.toml": TrainerSettings,
    "model-server.toml": model_server_settings(),
    "edge.toml": EdgeAgentSettings,
}


S = TypeVar("S", bound=Settings)


def load_strict(path: Path, cls: type[S]) -> S:
    unknown = set(tomllib.loads(path.read_text())) - set(cls.model_fields)
    if unknown:
        raise ConfigError(f"{path}: {sorted(unknown)} are not sections of {cls.__name__}")
    return load_settings(cls, path)


@pytest.fixture(autouse=True)
def _no_visc_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    for key in [k for k in __import__("os").environ if k.startswith("VISC_")]:
        monkeypatch.delenv(key)


def test_there_is_one_example_per_role() -> None:
    assert sorted(p.name for p in SETTINGS.glob("*.toml")) == sorted(ROLES)


@pytest.mark.parametrize("name", sorted(ROLES))
def test_the_example_loads_with_its_settings_class(name: str) -> None:
    settings = load_strict(SETTINGS / name, ROLES[name])
    assert settings.data_dir == Path("/var/lib/visc")
    assert settings.log_format == "json"
    if name != "edge.toml":
        assert settings.catalog.url is not None
        assert settings.catalog.url.startswith("postgresql://visc:")
        assert (settings.store.backend, settings.store.s3_bucket) == ("s3", "visc-fleet")
    if name in ("ingest.toml", "model-server.toml", "edge.toml"):  # the roles that use Zenoh
        assert settings.zenoh.mode == "client"
        assert settings.zenoh.config_file == Path("/etc/visc/zenoh/client.json5")


def test_the_backend_examples_give_each_service_its_own_metrics_port() -> None:
    ingest = load_strict(SETTINGS / "ingest.toml", IngestSettings)
    labeler = load_strict(SETTINGS / "labeler-worker.toml", LabelerSettings)
    ports = {ingest.ingest.metrics_port, getattr(labeler.labeler, "worker").metrics_port}  # noqa: B009
    server = load_strict(SETTINGS / "model-server.toml", model_server_settings())
    ports.add(getattr(server, "model_server").metrics_port)  # noqa: B009
    assert ports == {9464, 9465, 9466}


@pytest.mark.parametrize(
    ("name", "old", "new"),
    [
        ("ingest.toml", "[ingest]", "[ingets]"),
        ("ingest.toml", "commit_workers = 2", "commit_worker = 2"),
        ("edge.toml", 'vehicle = "veh-0001"', 'vehicle = "veh 0001"'),
        ("labeler-worker.toml", "idle_max_s = 15.0", "idle_max_s = -1"),
    ],
    ids=["section", "key", "invalid-id", "out-of-range"],
)
def test_an_injected_typo_fails(name: str, old: str, new: str, tmp_path: Path) -> None:
    text = (SETTINGS / name).read_text()
    assert old in text
    broken = tmp_path / name
    broken.write_text(text.replace(old, new, 1))
    # edge.vehicle's validator raises the id's own InvalidInputError, which pydantic passes on.
    with pytest.raises((ConfigError, InvalidInputError)):
        load_strict(broken, ROLES[name])
