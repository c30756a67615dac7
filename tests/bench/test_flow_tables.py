"""``bench/flow_tables.py`` keeps urban-car's work folders, puts other scenarios beside them,
trains at ``visc train flow``'s defaults when asked and knows when an early-stopped run is done."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import pytest

from tests.bench.modules import bench_module
from trainer.training.config import TrainConfig


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    return bench_module("flow_tables")


def write_run(
    run: Path,
    step: int,
    history: list[tuple[int, float]],
    drop: dict[str, float] | None = None,
    **budget: float,
) -> None:
    """A run folder's manifests as the trainer writes them (the fields the bench reads)."""
    config = TrainConfig.model_validate(
        {"data": "d", "supervision": "visc", "out": str(run), **budget}
    )
    run.mkdir(parents=True)
    best = min(history, key=lambda h: h[1])[0]
    for name, at in (("last", step), ("best", best)):
        manifest: dict[str, object] = {
            "step": at,
            "history": history,
            "train_config": config.model_dump(mode="json"),
        }
        if drop is not None:
            manifest["lr_drop"] = drop
        (run / f"{name}.json").write_text(json.dumps(manifest))


def test_urban_car_keeps_its_folders_and_other_scenarios_get_their_own(
    bench: ModuleType, tmp_path: Path
) -> None:
    assert bench.scenario_root(tmp_path, "urban-car") == tmp_path
    root = bench.scenario_root(tmp_path, "arterial-car")
    assert root == tmp_path / "arterial-car"
    mcap = bench.drive_path(tmp_path, "urban-car", "clear", "train", 101)
    assert mcap == tmp_path / "clear" / "train" / "sim-car-000" / "urban-car-s101-000.mcap"
    assert bench.drive_path(root, "arterial-car", "clear", "eval", 201).name == (
        "arterial-car-s201-000.mcap"
    )


def test_defaults_pass_no_budget_and_steps_pass_the_whole_budget(bench: ModuleType) -> None:
    fixed = bench.plan_of(quick=False, steps=200, defaults=False)
    assert (fixed.steps, fixed.val_every, fixed.batch_size) == (200, 50, 8)
    assert bench.plan_of(quick=False, steps=None, defaults=False) == bench.FULL
    defaults = bench.plan_of(quick=False, steps=None, defaults=True)
    assert defaults.steps is None
    assert defaults.train_seeds == bench.FULL.train_seeds
    cmd = bench.train_command(Path("D"), "self", Path("R"), defaults)
    assert not {"--steps", "--epochs", "--val-every", "--batch-size"} & set(cmd)
    assert cmd[cmd.index("--supervision") + 1] == "self"
    fixed_cmd = bench.train_command(Path("D"), "visc", Path("R"), fixed)
    assert fixed_cmd[fixed_cmd.index("--steps") + 1] == "200"
    assert fixed_cmd[fixed_cmd.index("--val-every") + 1] == "50"


def test_an_early_stopped_run_is_done_and_an_improving_one_resumes(
    bench: ModuleType, tmp_path: Path
) -> None:
    stale = [(100, 1.0), (200, 0.5), (300, 0.6), (400, 0.6), (500, 0.55), (600, 0.7)]
    write_run(tmp_path / "stale", 600, stale)
    assert bench.trained(tmp_path / "stale", None)
    improving = [(100, 1.0), (200, 0.5), (300, 0.4)]
    write_run(tmp_path / "improving", 300, improving)
    assert not bench.trained(tmp_path / "improving", None)
    assert bench.trained(tmp_path / "improving", 300)
    assert not bench.trained(tmp_path / "improving", 400)
    assert not bench.trained(tmp_path / "missing", None)
    # a fixed-budget run that stopped on its budget is never "early stopped"
    write_run(tmp_path / "fixed", 600, stale, steps=600)
    assert not bench.trained(tmp_path / "fixed", None)


def test_training_table_gives_steps_best_and_cost(bench: ModuleType, tmp_path: Path) -> None:
    run = tmp_path / "runs" / "clear" / "visc"
    write_run(run, 600, [(300, 0.5), (450, 0.4), (600, 0.45)])
    usage = [{"cpu_s": 60.0, "wall_s": 100.0, "load": [2.0, 3.0]}] * 2
    run.with_suffix(".cpu.json").write_text("".join(json.dumps(u) + "\n" for u in usage))
    plain = tmp_path / "runs" / "clear" / "self"
    write_run(plain, 300, [(300, 0.5)])
    rows = bench.training_table({"VISC": run, "self": plain}).splitlines()
    # 600 steps of 8 pairs over 120 CPU-s and 200 wall-s
    assert rows[2] == "| VISC | 600 (450) | early stopping | 2.0 | 40.0 | 24.0 | 2.0-3.0 |"
    assert rows[3].startswith("| self | 300 (300) | early stopping |")


def test_labels_table_ends_with_the_mean_of_the_drives(bench: ModuleType) -> None:
    keys = [k for k, _ in bench.LABEL_COLS]
    scores = {"s1": dict.fromkeys(keys, 0.1), "s2": dict.fromkeys(keys, 0.3)}
    rows = bench.labels_table(scores).splitlines()
    assert len(rows) == 5
    assert rows[-1] == "| mean | " + " | ".join(["0.2000"] * len(keys)) + " |"


def test_heavy_writes_the_output_to_the_log_and_raises_on_failure(
    bench: ModuleType, tmp_path: Path
) -> None:
    log = tmp_path / "out.log"
    cpu = bench.heavy([sys.executable, "-c", "print('hello')"], log)
    assert log.read_text().strip() == "hello"
    assert cpu >= 0.0
    with pytest.raises(subprocess.CalledProcessError):
        bench.heavy([sys.executable, "-c", "raise SystemExit(3)"], log)


def test_each_inference_setting_gets_its_report_folder_and_table_caption(
    bench: ModuleType, tmp_path: Path
) -> None:
    assert bench.report_dir(tmp_path, "clear") == tmp_path / "reports" / "clear"
    assert bench.report_dir(tmp_path, "clear", "plain") == tmp_path / "reports" / "clear-plain"
    metrics = {"epe_m": 0.05, "pairs": 357}
    report = {
        "order": ["VISC (label shards)"],
        "methods": {"VISC (label shards)": metrics},
        "models": {"VISC (label shards)": {"step": 450, "inference": "plain"}},
    }
    js = tmp_path / "eval.json"
    js.write_text(json.dumps(report))
    lines = bench.table(js, "clear", bench.FULL, 0.0).splitlines()
    assert lines[0] == "#### clear (smoke 0.0), models under plain inference"
    assert lines[4].startswith("| VISC (label shards) | 0.050 |")
    assert "357 evaluation pairs" in lines[6]
    assert "VISC 450" in lines[6]


def test_a_run_with_a_drop_phase_is_done_only_after_it(bench: ModuleType, tmp_path: Path) -> None:
    stale = [(100, 1.0), (200, 0.5), (300, 0.6), (400, 0.6), (500, 0.55), (600, 0.7)]
    phase = {"lr_drop": 0.1, "drop_steps": 300}
    write_run(tmp_path / "before", 600, stale, None, **phase)  # patience ran out, no drop yet
    assert not bench.trained(tmp_path / "before", None)
    drop = {"at_step": 600, "from_step": 200, "lr": 1e-4}
    write_run(tmp_path / "during", 700, [*stale, (700, 0.4)], drop, **phase)
    assert not bench.trained(tmp_path / "during", None)
    write_run(tmp_path / "after", 900, [*stale, (700, 0.4), (900, 0.45)], drop, **phase)
    assert bench.trained(tmp_path / "after", None)
