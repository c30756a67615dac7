"""``bench/bench_fed_visc.py`` gates on the validation drives it is given: their own round ids
and caches beside the default drive's, and only those drives' logs."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path
from types import ModuleType

import pytest

from tests.bench.modules import bench_module
from trainer.federated import RoundRules


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("bench_fed_visc")


def test_the_default_validation_drive_keeps_its_round_ids_and_caches(bench: ModuleType) -> None:
    plan = bench.FULL
    assert plan.val_seeds == (1811,)
    assert plan.val_tag == ""
    assert plan.val_cache(Path("runs/r1")) == Path("runs/r1/val.json")
    arm = bench.FedArm("η 1.5 from r2", "visc", server_lr=1.5, lr_from=2)
    assert arm.prefix(plan) == "fedvisc-visc-lr1.5from2"


def test_more_validation_drives_get_their_own_round_ids_and_caches(bench: ModuleType) -> None:
    plan = replace(bench.FULL, val_seeds=(1811, 1812, 1813))
    assert plan.val_tag == "-val1811-1812-1813"
    assert plan.val_cache(Path("runs/r1")) == Path("runs/r1/val-val1811-1812-1813.json")
    arm = bench.FedArm("η 1.5 from r2", "visc", server_lr=1.5, lr_from=2)
    assert arm.prefix(plan) == "fedvisc-visc-lr1.5from2-val1811-1812-1813"


def test_a_work_folder_takes_other_validation_drives_but_not_another_plan(
    bench: ModuleType, tmp_path: Path
) -> None:
    bench.check_plan(tmp_path, bench.FULL)
    bench.check_plan(tmp_path, replace(bench.FULL, val_seeds=(1811, 1812)))
    bench.check_plan(tmp_path, replace(bench.FULL, rounds=8))
    with pytest.raises(SystemExit, match="another plan"):
        bench.check_plan(tmp_path, replace(bench.FULL, local_steps=50))


def drives(folder: Path, seeds: list[int]) -> None:
    for seed in seeds:
        (folder / f"s{seed}").mkdir(parents=True)
        (folder / f"s{seed}" / f"suburban-car-s{seed}-000.mcap").write_bytes(b"")


def test_validation_logs_are_those_of_the_named_drives_only(
    bench: ModuleType, tmp_path: Path
) -> None:
    drives(tmp_path, [1811, 1812, 1813])
    one = bench.validation_logs(tmp_path, (1811,))
    assert [files.vehicle for files in one] == ["s1811"]
    two = bench.validation_logs(tmp_path, (1813, 1811))
    assert [files.mcap.name for files in two] == [
        "suburban-car-s1811-000.mcap",
        "suburban-car-s1813-000.mcap",
    ]


def test_a_missing_validation_drive_is_refused(bench: ModuleType, tmp_path: Path) -> None:
    drives(tmp_path, [1811])
    with pytest.raises(SystemExit, match="1812"):
        bench.validation_logs(tmp_path, (1811, 1812))


def test_a_work_folder_of_a_plan_written_before_the_batch_field_still_opens(
    bench: ModuleType, tmp_path: Path
) -> None:
    bench.check_plan(tmp_path, bench.FULL)
    kept = json.loads((tmp_path / "plan.json").read_text())
    del kept["batch_pairs"]  # as every work folder written before --batch
    (tmp_path / "plan.json").write_text(json.dumps(kept))
    bench.check_plan(tmp_path, bench.FULL)
    with pytest.raises(SystemExit, match="another plan"):
        bench.check_plan(tmp_path, replace(bench.FULL, batch_pairs=8))


def test_the_round_recipe_of_a_plan_reaches_the_rules_the_vehicles_train_with(
    bench: ModuleType,
) -> None:
    # the bench's own recipe, whatever the rules' defaults: its old tables stay reproducible
    assert bench.FULL.rules() == RoundRules(local_steps=25, max_pairs=48, learning_rate=1e-4,
                                            batch_pairs=4)  # fmt: skip
    plan = replace(bench.FULL, local_steps=100, max_pairs=256, learning_rate=1e-3, batch_pairs=8)
    rules = plan.rules()
    assert (rules.local_steps, rules.max_pairs, rules.learning_rate, rules.batch_pairs) == (
        100,
        256,
        1e-3,
        8,
    )
    assert replace(rules, local_steps=25, max_pairs=48, learning_rate=1e-4, batch_pairs=4) == (
        bench.FULL.rules()
    )
