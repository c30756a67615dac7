"""``visc train fleet`` through the real ``visc`` entry: a round promotes and prints its JSON
(with the harness's figures of ``--eval-data``), the next skips (exit 0, with its reason),
settings come from ``[trainer.fleet]`` and ``VISC_TRAINER__FLEET__*``, and bad flags are one
clean line with exit 2; ``--every`` runs rounds until SIGTERM."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from shared.catalog import Catalog
from shared.releases import write_signing_key
from shared.store import ObjectStore
from tests.trainer.fleet.conftest import MODEL, add_logs, fraction_holding_out, names
from visc.cli import main


def config_file(tmp_path: Path, catalog_url: str, fraction: float) -> Path:
    """Settings of the fleet's file store, catalog and a fast round."""
    config = tmp_path / "visc.toml"
    config.write_text(
        f'data_dir = "{tmp_path / "data"}"\n'
        f'[store]\nroot = "{tmp_path / "store"}"\n'
        f'[catalog]\nurl = "{catalog_url}"\n'
        f"[trainer.fleet]\nholdout_fraction = {fraction!r}\nbatch_size = 4\n"
        'max_points = 64\ndevice = "cpu"\n'
    )
    return config


def test_a_round_promotes_then_the_next_skips(
    catalog: Catalog, catalog_url: str, file_store: ObjectStore, drive: tuple[Path, Path],
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
) -> None:  # fmt: skip
    logs = names(4)
    add_logs(catalog, file_store, drive, logs)
    config = config_file(tmp_path, catalog_url, fraction_holding_out(logs, 1))
    monkeypatch.setenv("VISC_TRAINER__FLEET__STEPS", "2")
    key = write_signing_key(tmp_path / "model.key")[0]
    argv = ["--config", str(config), "train", "fleet", "--model", MODEL, "--key", str(key),
            "--json"]  # fmt: skip
    truth = drive[0].parent.parent  # the simulated drives, with .gt.npz
    assert main([*argv, "--round-id", "first", "--eval-data", str(truth)]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["outcome"] == "promoted"
    assert first["summary"]["train_logs"] == 3
    promoted = catalog.latest_promoted(MODEL)
    assert promoted is not None
    assert promoted.version == first["summary"]["candidate"]
    # The harness's figures are recorded too (a later `visc train round` gates on epe_m).
    assert promoted.metrics["epe_m"] > 0
    assert promoted.metrics["fleet_index"] == 1.0
    assert (tmp_path / "data" / "fleet" / "rounds" / "first" / "run" / "best.json").is_file()

    assert main([*argv, "--round-id", "second"]) == 0
    second = json.loads(capsys.readouterr().out)
    assert second["outcome"] == "skipped"
    assert "too little new data" in second["summary"]["reason"]


@pytest.mark.parametrize(
    ("extra", "text"),
    [(["--every", "0"], "--every"), (["--round-id", "r1", "--every", "60"], "--round-id")],
)
def test_bad_flags_are_one_clean_line_and_exit_2(
    tmp_path: Path, extra: list[str], text: str, capsys: pytest.CaptureFixture[str]
) -> None:
    key = write_signing_key(tmp_path / "model.key")[0]
    code = main(["--data-dir", str(tmp_path / "d"), "train", "fleet", "--model", MODEL,
                 "--key", str(key), *extra])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1
    assert text in err[0]


def test_rounds_on_a_schedule_skip_until_sigterm(
    catalog: Catalog, catalog_url: str, tmp_path: Path
) -> None:
    config = config_file(tmp_path, catalog_url, 0.2)  # an empty fleet: every round skips at once
    key = write_signing_key(tmp_path / "model.key")[0]
    command = [sys.executable, "-m", "visc", "--config", str(config), "train", "fleet",
               "--model", MODEL, "--key", str(key), "--every", "0.2"]  # fmt: skip
    proc = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    watchdog = threading.Timer(120.0, proc.kill)
    watchdog.start()
    try:
        assert proc.stdout is not None
        lines = [proc.stdout.readline() for _ in range(2)]
        proc.send_signal(signal.SIGTERM)
        _out, err = proc.communicate(timeout=60)
    finally:
        watchdog.cancel()
    assert all("skipped: the fleet is too small" in line for line in lines), lines
    assert proc.returncode == 0, err[-2000:]
    assert "fleet_round_skipped" in err
    assert "fleet_rounds_stopped" in err
