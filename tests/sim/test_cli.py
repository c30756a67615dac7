"""`visc sim`: one log per vehicle, a JSON report, clean errors on bad arguments."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from visc.cli import main


def _visc(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "visc", "sim", *args],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_cli_writes_one_log_per_vehicle_and_reports_json(tmp_path: Path) -> None:
    result = _visc(
        "--scenario",
        "campus-drone",
        "--seconds",
        "0.6",
        "--seed",
        "3",
        "--vehicles",
        "2",
        "--out",
        str(tmp_path),
        "--json",
    )
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert [r["vehicle"] for r in report] == ["sim-drone-000", "sim-drone-001"]
    assert [r["log"] for r in report] == ["campus-drone-s3-000", "campus-drone-s3-001"]
    for r in report:
        assert Path(r["mcap"]).is_file()
        assert Path(r["truth"]).is_file()
        assert r["images"] == 12
        assert r["radar_frames"] == 6
        assert r["mcap_bytes"] > 0
    assert "100%" in result.stderr  # plain progress lines when stderr is not a terminal


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--smoke", "1.5"], "smoke.density"),
        (["--seconds", "0"], "seconds"),
        (["--radar-rate", "30"], "radar.rate_hz"),
        (["--imu-rate", "150"], "imu.rate_hz"),
        (["--vehicles", "0"], "--vehicles"),
    ],
)
def test_cli_rejects_bad_arguments_with_exit_code_2(
    args: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sim", *args, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("visc sim: error:")
    assert message in err
    assert not any(tmp_path.iterdir()) if tmp_path.exists() else True


def test_cli_rejects_an_unknown_scenario(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["sim", "--scenario", "moon-rover"])
    assert exc.value.code == 2
    assert "moon-rover" in capsys.readouterr().err
