"""`visc sim realism` on tiny fixture folders: pairs, MCAP logs and TJ4D-style binaries."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from shared.logs import LogWriter
from trainer.realradar import pair_dict
from visc.cli import main


def _cloud(rng: np.random.Generator, n: int) -> np.ndarray:
    xyz = rng.uniform([5.0, -10.0, -2.0], [60.0, 10.0, 1.0], (n, 3))
    return np.column_stack([xyz, rng.normal(-5.0, 2.0, n), rng.normal(-3.0, 5.0, n)])


def _pairs(folder: Path, rng: np.random.Generator, count: int = 3) -> None:
    folder.mkdir()
    clouds = [_cloud(rng, 40) for _ in range(count + 1)]
    for k in range(count):
        data = pair_dict(clouds[k], clouds[k + 1], 0.1, np.eye(4))
        (folder / f"radar_seqs-0_samples-{k}.json").write_text(json.dumps(data))


def _log(folder: Path, rng: np.random.Generator, shift: float) -> None:
    (folder / "sim-car-000").mkdir(parents=True)
    with LogWriter(folder / "sim-car-000" / "a.mcap") as out:
        for k in range(4):
            c = _cloud(rng, 30)
            c[:, 2] += shift
            out.write_radar(1_000_000_000 + k * 100_000_000, c.astype(np.float32))


def test_json_report_ranks_the_closer_simulated_set(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(0)
    _pairs(tmp_path / "real", rng)
    _log(tmp_path / "far", rng, shift=5.0)
    _log(tmp_path / "near", rng, shift=0.0)
    figure = tmp_path / "realism.png"
    code = main(
        [
            "sim", "realism", "--real", str(tmp_path / "real"),
            "--sim", str(tmp_path / "far"), "--sim", str(tmp_path / "near"),
            "--json", "--figure", str(figure),
        ]
    )  # fmt: skip
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["schema_version"] == 1
    assert report["real"]["frames"] == 3
    far, near = report["comparisons"]
    assert far["sim"]["frames"] == near["sim"]["frames"] == 4
    z = [next(r for r in c["rows"] if r["key"] == "z") for c in (far, near)]
    assert z[0]["wasserstein"] > 4.0 > 1.0 > z[1]["wasserstein"]
    assert [r["key"] for r in near["rows"]][-3:] == ["points", "spacing", "displacement"]
    assert figure.read_bytes()[:4] == b"\x89PNG"


def test_table_output_compares_tj4d_binaries(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(1)
    _pairs(tmp_path / "real", rng)
    (tmp_path / "tj4d").mkdir()
    for k in range(2):
        rows = np.zeros((20, 8), "<f4")
        rows[:, [0, 1, 2, 3, 5]] = _cloud(rng, 20)
        rows.tofile(tmp_path / "tj4d" / f"07007{k}.bin")
    assert (
        main(["sim", "realism", "--real", str(tmp_path / "real"), "--sim", str(tmp_path / "tj4d")])
        == 0
    )
    out = capsys.readouterr().out
    assert "| range (m) |" in out
    assert "(2 frames, 40 points)" in out


def test_missing_and_malformed_folders_are_clean_errors(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    _pairs(tmp_path / "real", rng)
    assert (
        main(["sim", "realism", "--real", str(tmp_path / "real"), "--sim", str(tmp_path / "x")])
        == 4
    )
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "p.json").write_text("{not json")
    assert (
        main(["sim", "realism", "--real", str(tmp_path / "bad"), "--sim", str(tmp_path / "real")])
        == 3
    )
