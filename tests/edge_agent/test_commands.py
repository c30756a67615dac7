"""``visc edge upload`` and ``visc edge queue`` (in-process through the ``visc`` entry point)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from edge_agent.spool import Spool
from shared.protocol import generate_keypair, save_private_key
from tests.edge_agent.logs import write_log
from visc.cli import main


def visc_edge(tmp_path: Path, *args: str) -> int:
    spool = ["--vehicle", "car-9", "--spool", str(tmp_path / "spool")]
    return main(["--data-dir", str(tmp_path / "data"), "edge", args[0], *spool, *args[1:]])


def test_upload_enqueues_files_and_queue_shows_them_in_upload_order(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    a = write_log(tmp_path / "a.mcap", seconds=0.5)
    b = write_log(tmp_path / "b.mcap", seconds=0.5, seed=1)
    assert visc_edge(tmp_path, "upload", str(a)) == 0
    assert visc_edge(tmp_path, "upload", "--priority", "2", "--json", str(b)) == 0
    out = capsys.readouterr().out.splitlines()
    assert " -> car-9-" in out[0]
    added = json.loads(out[1])
    assert (added["file"], added["priority"], added["state"]) == (str(b), 2, "recorded")

    assert visc_edge(tmp_path, "queue", "--json") == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["logs"][0]["log"] == added["log"]  # higher priority first
    assert [row["progress"] for row in doc["logs"]] == [0.0, 0.0]
    assert doc["usage_bytes"] > a.stat().st_size + b.stat().st_size

    Spool(tmp_path / "spool", "car-9", 1 << 20).update(added["log"], state="committed")
    assert visc_edge(tmp_path, "queue") == 0
    text = capsys.readouterr().out
    assert "committed" in text
    assert "recorded" in text


def test_upload_refuses_a_file_that_is_not_a_log_and_adds_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    good = write_log(tmp_path / "a.mcap", seconds=0.5)
    bad = tmp_path / "notes.txt"
    bad.write_text("hello")
    assert visc_edge(tmp_path, "upload", str(good), str(bad)) == 3
    assert "notes.txt" in capsys.readouterr().err
    assert Spool(tmp_path / "spool", "car-9", 1 << 20).entries() == []


def test_run_without_a_private_key_is_a_configuration_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert visc_edge(tmp_path, "run") == 2
    assert "private key" in capsys.readouterr().err


def test_run_without_a_trusted_ingest_key_is_a_configuration_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    key = save_private_key(tmp_path / "car-9.key", generate_keypair()[0])
    assert visc_edge(tmp_path, "run", "--private-key", str(key)) == 2
    assert "edge.ingest_keys is empty" in capsys.readouterr().err
    assert visc_edge(tmp_path, "run", "--private-key", str(key), "--ingest-key", "nope") == 3
    assert "trusted ingest key" in capsys.readouterr().err


def test_requeue_reorders_and_gives_a_rejected_log_another_try(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spool = Spool(tmp_path / "spool", "car-9", 1 << 20)
    log = spool.add_file(write_log(tmp_path / "a.mcap", seconds=0.5)).log
    spool.update(log, state="rejected", reasons=("bad",))
    assert visc_edge(tmp_path, "requeue", log, "--priority", "7", "--pin", "--json") == 0
    row = json.loads(capsys.readouterr().out)
    assert (row["state"], row["priority"], row["pinned"], row["reasons"]) == (
        "recorded",
        7,
        True,
        [],
    )
    assert visc_edge(tmp_path, "requeue", "no-such-log") == 4
    assert "no-such-log" in capsys.readouterr().err
