"""Publishing: gate, write-once store, catalog states, idempotency, rollback and release
sequences (real file store; the registry tests run on SQLite and on a real PostgreSQL)."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from shared.catalog import Catalog, open_catalog
from shared.catalog.records import ModelState
from shared.config import CatalogSettings
from shared.errors import GateError, InvalidInputError, NotFoundError, RefusedError
from shared.protocol import generate_keypair
from shared.releases import (
    ModelManifest,
    ModelRelease,
    TrustedKeys,
    check_binding,
    check_weights,
    utc_stamp,
    verify_manifest,
    verify_release,
)
from shared.store import FileStore, model_key, model_manifest_key
from tests.trainer.publishing.checkpoints import make_run
from trainer.publishing import GateRule, ModelGateError, issue_release, publish, rollback
from trainer.publishing.gate import decide

NAME = "radar-flow"


@pytest.fixture
def store(tmp_path: Path) -> FileStore:
    return FileStore(tmp_path / "store")


@pytest.fixture
def catalog(catalog_url: str) -> Iterator[Catalog]:
    catalog = open_catalog(CatalogSettings(url=catalog_url))
    try:
        yield catalog
    finally:
        catalog.close()


@pytest.fixture(scope="module")
def keys() -> tuple[bytes, bytes]:
    return generate_keypair()


@pytest.fixture
def common(store: FileStore, catalog: Catalog, keys: tuple[bytes, bytes]) -> dict[str, Any]:
    """The publish arguments every test shares: name, signing key, store and catalog."""
    return {"name": NAME, "private_key": keys[0], "store": store, "catalog": catalog}


def test_first_publish_is_promoted_signed_and_stored(
    tmp_path: Path, store: FileStore, catalog: Catalog, keys: tuple[bytes, bytes]
) -> None:
    run = make_run(tmp_path / "run")
    result = publish(run, name=NAME, private_key=keys[0], store=store, catalog=catalog,
                     metrics={"epe_m": 0.3}, version="v1")  # fmt: skip
    assert result.created
    assert result.record.state == ModelState.PROMOTED
    stored = ModelManifest.from_json(store.get_bytes(model_manifest_key(NAME, "v1")))
    assert stored == result.manifest
    verify_manifest(stored, TrustedKeys([keys[1]]))
    check_weights(stored, store.get_bytes(model_key(NAME, "v1")))
    assert stored.training["step"] == 1
    assert stored.metrics == {"epe_m": 0.3}
    assert catalog.latest_promoted(NAME).version == "v1"  # type: ignore[union-attr]


def test_gate_refuses_a_regression_and_records_it_rejected(
    tmp_path: Path,
    store: FileStore,
    catalog: Catalog,
    keys: tuple[bytes, bytes],
    common: dict[str, Any],
) -> None:
    publish(make_run(tmp_path / "a", seed=1), metrics={"epe_m": 0.30}, version="v1", **common)
    with pytest.raises(GateError, match="beyond the allowed regression"):
        publish(make_run(tmp_path / "b", seed=2), metrics={"epe_m": 0.40}, version="v2", **common)
    assert catalog.get_model(NAME, "v2").state == ModelState.REJECTED  # type: ignore[union-attr]
    assert catalog.latest_promoted(NAME).version == "v1"  # type: ignore[union-attr]
    # Within the allowed regression (5 %) it passes; better always passes.
    loose = GateRule("epe_m", max_regression=0.05)
    publish(make_run(tmp_path / "c", seed=3), metrics={"epe_m": 0.31}, version="v3",
            rule=loose, **common)  # fmt: skip
    assert catalog.latest_promoted(NAME).version == "v3"  # type: ignore[union-attr]


def test_gate_knows_which_metrics_grow_better() -> None:
    record = type("R", (), {"metrics": {"miou": 0.6}, "version": "v1"})()
    assert decide(GateRule("miou"), {"miou": 0.7}, record).passed
    assert not decide(GateRule("miou"), {"miou": 0.5}, record).passed


def test_gate_without_the_metric_is_an_input_error(
    tmp_path: Path, store: FileStore, catalog: Catalog, keys: tuple[bytes, bytes]
) -> None:
    with pytest.raises(Exception, match="no finite metric 'epe_m'"):
        publish(make_run(tmp_path / "run"), name=NAME, private_key=keys[0], store=store,
                catalog=catalog, metrics={"miou": 0.5})  # fmt: skip


def test_publish_is_idempotent_and_write_once(
    tmp_path: Path,
    store: FileStore,
    catalog: Catalog,
    keys: tuple[bytes, bytes],
    common: dict[str, Any],
) -> None:
    run = make_run(tmp_path / "run", seed=4)
    first = publish(run, metrics={"epe_m": 0.3}, **common)
    manifest_bytes = store.get_bytes(model_manifest_key(NAME, first.manifest.version))
    again = publish(run, metrics={"epe_m": 0.3}, **common)
    assert not again.created
    assert again.manifest == first.manifest
    assert store.get_bytes(model_manifest_key(NAME, first.manifest.version)) == manifest_bytes
    assert len(catalog.list_models(NAME)) == 1
    # The same version name for other weights is refused (store write-once, catalog sha).
    with pytest.raises(RefusedError):
        publish(make_run(tmp_path / "other", seed=5), metrics={"epe_m": 0.2},
                version=first.manifest.version, **common)  # fmt: skip
    # Rejected weights published again are refused again, not silently accepted.
    rejected_run = make_run(tmp_path / "worse", seed=6)
    with pytest.raises(ModelGateError):
        publish(rejected_run, metrics={"epe_m": 0.9}, **common)
    with pytest.raises(ModelGateError, match="rejected"):
        publish(rejected_run, metrics={"epe_m": 0.9}, **common)


def test_rollback_serves_the_version_promoted_before(
    tmp_path: Path,
    store: FileStore,
    catalog: Catalog,
    keys: tuple[bytes, bytes],
    common: dict[str, Any],
) -> None:
    publish(make_run(tmp_path / "a", seed=1), metrics={"epe_m": 0.3}, version="v1", **common)
    publish(make_run(tmp_path / "b", seed=2), metrics={"epe_m": 0.2}, version="v2", **common)
    back = rollback(catalog, NAME, store=store, private_key=keys[0])
    assert back.record.version == "v2"
    assert catalog.latest_promoted(NAME).version == "v1"  # type: ignore[union-attr]


def test_model_commands_keygen_publish_list_rollback(tmp_path: Path) -> None:
    from visc.cli import main

    data = ["--data-dir", str(tmp_path / "data")]
    key = tmp_path / "keys" / "signing.key"
    assert main([*data, "model", "keygen", "--out", str(key)]) == 0
    assert main([*data, "model", "keygen", "--out", str(key)]) == 2  # never overwritten
    metrics = tmp_path / "metrics.json"
    metrics.write_text(json.dumps({"epe_m": 0.25}))
    run = make_run(tmp_path / "run")
    publish_args = ["model", "publish", str(run), "--name", NAME, "--key", str(key),
                    "--metrics", str(metrics), "--version", "v1"]  # fmt: skip
    assert main([*data, *publish_args]) == 0
    metrics.write_text(json.dumps({"epe_m": 0.5}))
    worse = make_run(tmp_path / "worse", seed=9)
    worse_args = [*publish_args[:2], str(worse), *publish_args[3:-1], "v2"]
    assert main([*data, *worse_args]) == GateError.exit_code
    assert main([*data, "model", "list", "--name", NAME]) == 0
    assert main([*data, "model", "rollback", NAME, "--key", str(key)]) == 0


def test_a_publish_that_crashed_before_the_catalog_finishes_with_its_stored_manifest(
    tmp_path: Path, store: FileStore, keys: tuple[bytes, bytes]
) -> None:
    run = make_run(tmp_path / "run")
    lost = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'lost.sqlite'}"))
    try:  # stands for a publish whose catalog write never happened
        first = publish(run, name=NAME, private_key=keys[0], store=store, catalog=lost,
                        metrics={"epe_m": 0.3}, version="v1", now=lambda: 1.0e9)  # fmt: skip
    finally:
        lost.close()
    fresh = open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'fresh.sqlite'}"))
    try:
        again = publish(run, name=NAME, private_key=keys[0], store=store, catalog=fresh,
                        metrics={"epe_m": 0.3}, version="v1", now=lambda: 2.0e9)  # fmt: skip
        assert again.created
        assert again.manifest == first.manifest  # the stored one, not a re-signed copy
        assert again.record.state == ModelState.PROMOTED
        with pytest.raises(RefusedError, match="choose another version"):
            publish(make_run(tmp_path / "other", seed=7), name=NAME, private_key=keys[0],
                    store=store, catalog=fresh, metrics={"epe_m": 0.3}, version="v1")  # fmt: skip
    finally:
        fresh.close()


def sequences(catalog: Catalog) -> list[tuple[int, str]]:
    return [(r.sequence, r.version) for r in catalog.list_releases(NAME)]


def test_every_change_of_the_latest_is_a_new_signed_release_with_the_next_sequence(
    tmp_path: Path,
    store: FileStore,
    catalog: Catalog,
    keys: tuple[bytes, bytes],
    common: dict[str, Any],
) -> None:
    run1 = make_run(tmp_path / "a", seed=1)
    first = publish(run1, metrics={"epe_m": 0.3}, version="v1", **common)
    assert first.release is not None
    assert (first.release.sequence, first.release.version) == (1, "v1")
    publish(make_run(tmp_path / "b", seed=2), metrics={"epe_m": 0.2}, version="v2", **common)
    with pytest.raises(ModelGateError):  # a rejected candidate releases nothing
        publish(make_run(tmp_path / "c", seed=3), metrics={"epe_m": 0.9}, version="v3", **common)
    again = publish(run1, metrics={"epe_m": 0.3}, **common)  # nothing new: no new release
    assert not again.created
    assert sequences(catalog) == [(1, "v1"), (2, "v2")]
    # The operator's rollback is a new record naming the older version, with a higher number.
    back = rollback(catalog, NAME, store=store, private_key=keys[0])
    assert back.release is not None
    assert (back.release.sequence, back.release.version) == (3, "v1")
    refreshed = issue_release(catalog, store, NAME, keys[0], ttl_s=3600, now=lambda: 2.0e9)
    assert (refreshed.sequence, refreshed.version) == (4, "v1")
    assert refreshed.record["expires_at"] == utc_stamp(2.0e9 + 3600)
    # Each stored record is signed by the trainer key and names the stored manifest exactly.
    for stored in catalog.list_releases(NAME):
        rel = ModelRelease.from_dict(stored.record)
        verify_release(rel, TrustedKeys([keys[1]]))
        served = ModelManifest.from_json(store.get_bytes(model_manifest_key(NAME, rel.version)))
        check_binding(rel, served)
        assert rel.sequence == stored.sequence
    # Withdrawing everything leaves no release to issue.
    rollback(catalog, NAME, store=store, private_key=keys[0])
    assert rollback(catalog, NAME, "v1", store=store, private_key=keys[0]).release is None
    with pytest.raises(NotFoundError):
        issue_release(catalog, store, NAME, keys[0])


def test_a_publish_that_crashed_before_its_release_issues_it_when_run_again(
    tmp_path: Path, store: FileStore, catalog: Catalog, keys: tuple[bytes, bytes]
) -> None:
    run = make_run(tmp_path / "run")
    publish(run, name=NAME, private_key=keys[0], store=store, catalog=catalog,
            metrics={"epe_m": 0.3}, version="v1")  # fmt: skip
    v2 = make_run(tmp_path / "v2", seed=2)
    # Stands for a publish of v2 that promoted it and died before signing its release.
    with open_lost(tmp_path) as lost:  # stores v2's objects; its catalog writes are lost
        publish(v2, name=NAME, private_key=keys[0], store=store, catalog=lost,
                metrics={"epe_m": 0.2}, version="v2")  # fmt: skip
    stored = ModelManifest.from_json(store.get_bytes(model_manifest_key(NAME, "v2")))
    catalog.add_model(NAME, "v2", stored.weights.sha256, model_key(NAME, "v2"),
                      dict(stored.metrics), stored.to_dict())  # fmt: skip
    catalog.promote_model(NAME, "v2")
    assert sequences(catalog) == [(1, "v1")]
    result = publish(v2, name=NAME, private_key=keys[0], store=store, catalog=catalog,
                     metrics={"epe_m": 0.2}, version="v2")  # fmt: skip
    assert not result.created
    assert sequences(catalog) == [(1, "v1"), (2, "v2")]


def test_release_expiry_under_a_second_is_an_input_error(
    tmp_path: Path, store: FileStore, catalog: Catalog, keys: tuple[bytes, bytes]
) -> None:
    publish(make_run(tmp_path / "run"), name=NAME, private_key=keys[0], store=store,
            catalog=catalog, metrics={"epe_m": 0.3}, version="v1")  # fmt: skip
    with pytest.raises(InvalidInputError, match="at least 1 s"):
        issue_release(catalog, store, NAME, keys[0], ttl_s=0.5)


def test_model_release_command_reissues_and_rollback_needs_the_key(tmp_path: Path) -> None:
    from visc.cli import main

    data = ["--data-dir", str(tmp_path / "data")]
    key = tmp_path / "signing.key"
    assert main([*data, "model", "keygen", "--out", str(key)]) == 0
    metrics = tmp_path / "metrics.json"
    metrics.write_text(json.dumps({"epe_m": 0.25}))
    assert main([*data, "model", "publish", str(make_run(tmp_path / "run")), "--name", NAME,
                 "--key", str(key), "--metrics", str(metrics), "--version", "v1"]) == 0  # fmt: skip
    assert main([*data, "model", "release", NAME, "--key", str(key), "--expires-in", "60"]) == 0
    assert main([*data, "model", "release", "no-such-model", "--key", str(key)]) == 4
    with pytest.raises(SystemExit) as exited:  # argparse: --key is required
        main([*data, "model", "rollback", NAME])
    assert exited.value.code == 2
    with open_catalog(
        CatalogSettings(url=f"sqlite:///{tmp_path / 'data' / 'catalog.sqlite'}")
    ) as c:
        assert [(r.sequence, r.version) for r in c.list_releases(NAME)] == [(1, "v1"), (2, "v1")]
        assert c.latest_release(NAME).record["expires_at"]  # type: ignore[union-attr]


def open_lost(tmp_path: Path) -> Catalog:
    """A catalog the test then forgets (its writes stand for ones that never happened)."""
    return open_catalog(CatalogSettings(url=f"sqlite:///{tmp_path / 'lost.sqlite'}"))
