"""`visc log` and `visc store`: real files and a real store; every bad input is one clean line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from shared.logs import LogWriter


def visc(*args: str, data_dir: Path) -> subprocess.CompletedProcess[str]:
    env_free = [sys.executable, "-m", "visc", "--data-dir", str(data_dir)]
    return subprocess.run([*env_free, *args], capture_output=True, text=True, timeout=120)


def write_small_log(path: Path) -> None:
    with LogWriter(path) as writer:
        for i in range(50):
            writer.write_imu(1_000_000_000 + i * 10_000_000, [0.0, 0.0, 9.81], [0.0, 0.0, 0.01])
        for i in range(5):
            points = np.zeros((4, 5), dtype=np.float32)
            writer.write_radar(1_000_000_000 + i * 100_000_000, points)


def assert_clean_error(result: subprocess.CompletedProcess[str], code: int, text: str) -> None:
    assert result.returncode == code, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, lines
    assert text in lines[0]


def test_log_inspect_reports_topics_counts_and_rates(tmp_path: Path) -> None:
    path = tmp_path / "drive.mcap"
    write_small_log(path)
    result = visc("log", "inspect", str(path), "--json", data_dir=tmp_path)
    assert result.returncode == 0, result.stderr
    doc = json.loads(result.stdout)
    topics = {t["topic"]: t for t in doc["topics"]}
    assert topics["/imu"]["count"] == 50
    assert topics["/imu"]["rate_hz"] == pytest.approx(100.0)
    assert topics["/radar/points"]["count"] == 5
    assert doc["truncated"] is False


def test_log_inspect_of_a_non_mcap_file_is_exit_3(tmp_path: Path) -> None:
    path = tmp_path / "notes.mcap"
    path.write_bytes(b"these are not the bytes you are looking for")
    assert_clean_error(visc("log", "inspect", str(path), data_dir=tmp_path), 3, str(path))


def test_log_inspect_of_a_missing_file_is_exit_4(tmp_path: Path) -> None:
    path = tmp_path / "absent.mcap"
    assert_clean_error(visc("log", "inspect", str(path), data_dir=tmp_path), 4, str(path))


def test_log_salvage_recovers_a_cut_log(tmp_path: Path) -> None:
    path = tmp_path / "drive.mcap"
    write_small_log(path)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size - 200])
    out = tmp_path / "saved.mcap"
    result = visc("log", "salvage", str(cut), str(out), "--json", data_dir=tmp_path)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["truncated"] is True
    again = json.loads(visc("log", "inspect", str(out), "--json", data_dir=tmp_path).stdout)
    assert again["truncated"] is False
    assert again["message_count"] > 0


def test_store_put_ls_head_get_roundtrip(tmp_path: Path) -> None:
    blob = tmp_path / "blob.bin"
    blob.write_bytes(b"x" * 1000)
    assert visc("store", "put", str(blob), "logs/car-1/a.mcap", data_dir=tmp_path).returncode == 0
    listing = json.loads(visc("store", "ls", "logs/", "--json", data_dir=tmp_path).stdout)
    assert [entry["key"] for entry in listing] == ["logs/car-1/a.mcap"]
    head = json.loads(visc("store", "head", "logs/car-1/a.mcap", data_dir=tmp_path).stdout)
    assert head["size"] == 1000
    out = tmp_path / "copy.bin"
    assert visc("store", "get", "logs/car-1/a.mcap", str(out), data_dir=tmp_path).returncode == 0
    assert out.read_bytes() == blob.read_bytes()


def test_store_missing_object_is_exit_4(tmp_path: Path) -> None:
    result = visc("store", "head", "logs/car-1/none.mcap", data_dir=tmp_path)
    assert_clean_error(result, 4, "logs/car-1/none.mcap")


def test_store_invalid_key_is_exit_3(tmp_path: Path) -> None:
    blob = tmp_path / "blob.bin"
    blob.write_bytes(b"x")
    result = visc("store", "put", str(blob), "../escape", data_dir=tmp_path)
    assert_clean_error(result, 3, "../escape")


def test_store_rewrite_with_other_content_is_refused_exit_6(tmp_path: Path) -> None:
    one, two = tmp_path / "one", tmp_path / "two"
    one.write_bytes(b"1")
    two.write_bytes(b"2")
    assert visc("store", "put", str(one), "models/m/1/model.bin", data_dir=tmp_path).returncode == 0
    result = visc("store", "put", str(two), "models/m/1/model.bin", data_dir=tmp_path)
    assert_clean_error(result, 6, "models/m/1/model.bin")


def test_unreachable_s3_endpoint_names_the_url_exit_5(tmp_path: Path) -> None:
    import socket

    with socket.socket() as probe:  # a port that nothing listens on
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    config = tmp_path / "s3.toml"
    config.write_text(
        "[store]\n"
        'backend = "s3"\n'
        f's3_endpoint = "http://127.0.0.1:{port}"\n'
        's3_access_key = "test"\ns3_secret_key = "test"\n'
        "connect_timeout_s = 1\nmax_attempts = 1\n"
    )
    result = subprocess.run(
        [sys.executable, "-m", "visc", "--config", str(config), "store", "ls"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_clean_error(result, 5, f"http://127.0.0.1:{port}")


def test_unreachable_database_names_the_masked_url_exit_5(tmp_path: Path) -> None:
    config = tmp_path / "pg.toml"
    config.write_text(
        '[catalog]\nurl = "postgresql://visc:hunter2@127.0.0.1:1/visc"\nconnect_timeout_s = 1\n'
    )
    result = subprocess.run(
        [sys.executable, "-m", "visc", "--config", str(config), "status"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_clean_error(result, 5, "127.0.0.1:1")
    assert "hunter2" not in result.stderr
