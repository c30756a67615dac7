"""Fleet rounds on SQLite and PostgreSQL, with the file store and the S3 endpoint: a round
promotes a model trained on the stored data (a new one under the refined inference) and never
on the held-out logs, a round with nothing new skips with its reason, a too-small fleet skips,
new data trains from the promoted model and is gated against it on the held-out split."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from radarflow.model import ModelConfig, inference_name
from shared.catalog import Catalog, ModelState, SplitPart
from shared.store import ObjectStore
from tests.trainer.fleet.conftest import MODEL, add_logs, fraction_holding_out, names, runner
from trainer.fleet import GATE_METRIC
from trainer.publishing import publish
from trainer.training import load_checkpoint


def trained_logs(run: Path) -> set[str]:
    """The log ids a run's best checkpoint trained and validated on."""
    data = load_checkpoint(run, "best").manifest["data"]
    return set(data["train"]["logs"]) | set(data["val"]["logs"])


def test_a_round_promotes_and_a_second_with_nothing_new_skips(
    catalog: Catalog, store: ObjectStore, drive: tuple[Path, Path], private_key: bytes,
    tmp_path: Path,
) -> None:  # fmt: skip
    logs = names(4)
    add_logs(catalog, store, drive, logs)
    fraction = fraction_holding_out(logs, 1)
    fleet = runner(catalog, store, private_key, tmp_path / "fleet", holdout_fraction=fraction)

    first = fleet.run("round-1")
    assert first.outcome == "promoted", first.message
    promoted = catalog.latest_promoted(MODEL)
    assert promoted is not None
    assert promoted.version == first.summary["candidate"]
    assert promoted.metrics[GATE_METRIC] == 1.0
    assert promoted.metrics["fleet_holdout_logs"] == 1
    assert promoted.manifest["training"]["fleet"]["train_logs"] == 3
    held = {r.log_id for r in catalog.list_split(SplitPart.HOLDOUT)}
    assert len(held) == 1
    used = trained_logs(tmp_path / "fleet" / "rounds" / "round-1" / "run")
    assert used == {log for _v, log in logs} - held  # the held-out log was never trained on
    # A new model is built as visc train flow builds one: under the refined inference.
    manifest = load_checkpoint(tmp_path / "fleet" / "rounds" / "round-1" / "run", "best").manifest
    assert inference_name(ModelConfig.from_dict(manifest["model_config"])) == "refined"

    events: list[tuple[str, dict[str, Any]]] = []
    fleet.progress = lambda name, fields: events.append((name, dict(fields)))
    second = fleet.run("round-2")
    assert second.outcome == "skipped"
    skipped = [fields for name, fields in events if name == "fleet_round_skipped"]
    assert len(skipped) == 1
    assert skipped[0]["reason"] == second.summary["reason"]
    assert "too little new data" in second.summary["reason"]
    assert second.summary["new_logs"] == 0
    assert len(catalog.list_models(MODEL)) == 1


def test_a_too_small_fleet_skips(
    catalog: Catalog, file_store: ObjectStore, drive: tuple[Path, Path], private_key: bytes,
    tmp_path: Path,
) -> None:  # fmt: skip
    add_logs(catalog, file_store, drive, names(2))
    result = runner(catalog, file_store, private_key, tmp_path / "fleet",
                    holdout_fraction=0.5, min_train_logs=2).run("small")  # fmt: skip
    assert result.outcome == "skipped"
    assert "too small" in result.message
    assert catalog.list_models(MODEL) == []


def test_new_data_trains_from_the_promoted_model_and_is_gated_on_the_held_out_split(
    catalog: Catalog, file_store: ObjectStore, drive: tuple[Path, Path], private_key: bytes,
    tmp_path: Path,
) -> None:  # fmt: skip
    logs = names(4)
    add_logs(catalog, file_store, drive, logs)
    fraction = fraction_holding_out(logs, 1)
    work = tmp_path / "fleet"
    first = runner(catalog, file_store, private_key, work, holdout_fraction=fraction).run("r1")
    assert first.outcome == "promoted"
    add_logs(catalog, file_store, drive, names(2, start=4))
    # Too few new logs for a stricter threshold: skipped, with the counts in the reason.
    strict = runner(catalog, file_store, private_key, work, holdout_fraction=fraction,
                    min_new_logs=5).run("r2")  # fmt: skip
    assert strict.outcome == "skipped"
    assert "need 5" in strict.summary["reason"]
    # An impossible gain is asked for: the warm-started candidate is scored and rejected.
    rejected = runner(catalog, file_store, private_key, work, holdout_fraction=fraction,
                      max_regression=-0.99).run("r3")  # fmt: skip
    assert rejected.outcome == "rejected", rejected.message
    metrics = rejected.summary["metrics"]
    assert metrics["fleet_baseline_version"] == first.summary["candidate"]
    assert metrics[GATE_METRIC] == pytest.approx(
        metrics["fleet_loss"] / metrics["fleet_baseline_loss"]
    )
    states = {r.version: r.state for r in catalog.list_models(MODEL)}
    assert sorted(states.values()) == [ModelState.PROMOTED, ModelState.REJECTED]
    # The rejected candidate saw that data: the next round skips until more arrives.
    again = runner(catalog, file_store, private_key, work, holdout_fraction=fraction).run("r4")
    assert again.outcome == "skipped"
    add_logs(catalog, file_store, drive, names(1, start=6))
    lenient = runner(catalog, file_store, private_key, work, holdout_fraction=fraction,
                     max_regression=10.0).run("r5")  # fmt: skip
    assert lenient.outcome == "promoted", lenient.message
    latest = catalog.latest_promoted(MODEL)
    assert latest is not None
    assert latest.version == lenient.summary["candidate"]
    assert latest.metrics["fleet_baseline_version"] == first.summary["candidate"]
    held = {r.log_id for r in catalog.list_split(SplitPart.HOLDOUT)}
    assert not trained_logs(work / "rounds" / "r5" / "run") & held


def test_a_promoted_model_without_the_fleet_index_starts_the_index_again(
    catalog: Catalog, file_store: ObjectStore, drive: tuple[Path, Path], private_key: bytes,
    tmp_path: Path,
) -> None:  # fmt: skip
    logs = names(4)
    add_logs(catalog, file_store, drive, logs)
    fraction = fraction_holding_out(logs, 1)
    work = tmp_path / "fleet"
    runner(catalog, file_store, private_key, work, holdout_fraction=fraction).run("r1")
    # The first round's weights published under another name, as `visc model publish` (or a
    # federated round) would: figures of its own, no fleet_index.
    other = publish(
        work / "rounds" / "r1" / "run", name="other", private_key=private_key,
        store=file_store, catalog=catalog, metrics={"epe_m": 0.2},
    )  # fmt: skip
    assert GATE_METRIC not in other.record.metrics
    add_logs(catalog, file_store, drive, names(1, start=4))
    fleet = runner(catalog, file_store, private_key, work, holdout_fraction=fraction,
                   max_regression=10.0)  # fmt: skip
    fleet.model = "other"
    result = fleet.run("r2")
    assert result.outcome == "promoted", result.message
    latest = catalog.latest_promoted("other")
    assert latest is not None
    assert latest.version == result.summary["candidate"]
    assert latest.metrics["fleet_baseline_version"] == other.record.version
    ratio = latest.metrics["fleet_loss"] / latest.metrics["fleet_baseline_loss"]
    assert latest.metrics[GATE_METRIC] == pytest.approx(ratio)
    # The catalog's record of the model it replaced is unchanged.
    replaced = [m for m in catalog.list_models("other") if m.version == other.record.version]
    assert GATE_METRIC not in replaced[0].metrics
