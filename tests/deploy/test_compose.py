"""deploy/compose/compose.yaml against the Compose Specification's JSON schema, and its parts.

The schema is the one check-jsonschema ships (``vendor/compose-spec.json``, from the
compose-spec project), read from the installed package rather than copied here. The typo tests
prove a misspelt key fails it on mutated copies.
"""

from __future__ import annotations

import copy
import json
from functools import cache
from importlib.resources import files
from typing import Any

import jsonschema
import pytest

from tests.deploy.deployfiles import compose

PROBE_PORTS = {"ingest-1": "9464", "ingest-2": "9464", "labeler": "9465", "model-server": "9466"}


@cache
def compose_schema() -> dict[str, Any]:
    vendor = files("check_jsonschema.builtin_schemas.vendor")
    return dict(json.loads(vendor.joinpath("compose-spec.json").read_text()))


def errors(doc: dict[str, Any]) -> list[str]:
    schema = compose_schema()
    validator = jsonschema.validators.validator_for(schema)(schema)
    return [f"{list(e.absolute_path)}: {e.message}" for e in validator.iter_errors(doc)]


def test_the_compose_file_follows_the_compose_specification() -> None:
    assert compose_schema()["$schema"].startswith("https://json-schema.org/")
    assert errors(compose()) == []


@pytest.mark.parametrize(
    "mutate",
    [
        lambda d: d["services"]["ingest-1"].update(
            healtcheck=d["services"]["ingest-1"]["healthcheck"]
        ),
        lambda d: d["services"]["labeler"]["deploy"].update(replica=2),
        lambda d: d["services"]["router"]["ports"].append({"target": "7447", "publsihed": 7447}),
        lambda d: d.update(secret=d.pop("secrets")),
        lambda d: d["services"]["postgres"]["healthcheck"].update(interval=10),
    ],
    ids=["service-key", "deploy-key", "port-key", "top-level-key", "interval-type"],
)
def test_an_injected_typo_fails(mutate: Any) -> None:
    doc = copy.deepcopy(compose())
    mutate(doc)
    assert errors(doc)


def test_one_host_runs_every_part_of_the_backend() -> None:
    services = compose()["services"]
    assert {
        "router", "ingest-1", "ingest-2", "labeler", "trainer", "model-server", "postgres", "minio",
    } <= set(services)  # fmt: skip
    assert services["labeler"]["deploy"]["replicas"] >= 2
    assert services["trainer"]["command"][:2] == ["train", "fleet"]
    assert "--every" in services["trainer"]["command"]


@pytest.mark.parametrize("service", sorted(PROBE_PORTS))
def test_services_are_healthy_only_when_their_readyz_answers(service: str) -> None:
    test = compose()["services"][service]["healthcheck"]["test"]
    assert test[:3] == ["CMD", "python", "-c"]
    assert test[4:] == [PROBE_PORTS[service], "/readyz"]
    environment = compose()["services"][service]["environment"]
    port_setting = {
        "9464": "VISC_INGEST__METRICS_PORT",
        "9465": "VISC_LABELER__WORKER__METRICS_PORT",
        "9466": "VISC_MODEL_SERVER__METRICS_PORT",
    }[PROBE_PORTS[service]]
    assert environment[port_setting] == PROBE_PORTS[service]


def test_secrets_are_files_under_secrets_and_every_one_is_used() -> None:
    doc = compose()
    declared = doc["secrets"]
    assert all(s["file"].startswith("./secrets/") for s in declared.values())
    used = {
        (s if isinstance(s, str) else s["source"])
        for service in doc["services"].values()
        for s in service.get("secrets", [])
    }
    assert used == set(declared)


def test_every_service_volume_and_config_a_service_names_is_declared() -> None:
    doc = compose()
    for name, service in doc["services"].items():
        assert set(service.get("depends_on", {})) <= set(doc["services"]), name
        for mount in service.get("volumes", []):
            source = mount.split(":", 1)[0]
            assert source in doc["volumes"], (name, source)
        for config in service.get("configs", []):
            assert config["source"] in doc["configs"], name
