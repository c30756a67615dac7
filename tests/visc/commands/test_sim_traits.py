"""`visc sim`'s real-sensor trait flags reach the written log and truth; without them the
configuration is the default one; malformed or out-of-range values exit 2 naming the flag."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from shared.logs import read_log
from shared.truth import load_truth
from sim.config import real_vibration
from visc.cli import build_parser, main
from visc.commands.sim_traits import add_trait_flags, trait_blocks

LENS = "-0.28,0.07,2e-4,-2e-4,0"
SHORT = ["--scenario", "urban-car", "--seconds", "0.3", "--seed", "4", "--no-depth"]


def _blocks(*flags: str) -> dict[str, dict[str, object]]:
    return trait_blocks(build_parser().parse_args(["sim", *flags]))


def _sim(out: Path, *flags: str) -> tuple[Path, Path]:
    assert main(["sim", *SHORT, "--out", str(out), *flags]) == 0
    (mcap,) = out.rglob("*.mcap")
    (truth,) = out.rglob("*.gt.npz")
    return mcap, truth


def test_no_trait_flag_leaves_every_block_empty() -> None:
    assert _blocks() == {"imu": {}, "camera": {}, "timing": {}}


def test_each_flag_sets_its_config_field() -> None:
    blocks = _blocks(
        "--scenario=campus-drone",
        "--vibration-lines",
        "--gyro-bias=-0.08,0.05,0",
        f"--lens={LENS}",
        "--rolling-shutter=0.03,4",
        "--motion-blur=0.01,5",
        "--sparse-texture",
        "--camera-offset-ms=-12.5",
    )
    assert blocks["imu"] == {
        "vibration": real_vibration("campus-drone").model_dump(),
        "gyro_bias_offset": (-0.08, 0.05, 0.0),
    }
    assert blocks["camera"] == {
        "distortion": (-0.28, 0.07, 2e-4, -2e-4, 0.0),
        "readout_s": 0.03,
        "shutter_bands": 4,
        "exposure_s": 0.01,
        "blur_samples": 5,
        "sparse_texture": True,
    }
    assert blocks["timing"] == {"camera_time_offset_ns": -12_500_000}
    alone = _blocks("--rolling-shutter", "0.02", "--motion-blur", "0.004")["camera"]
    assert alone == {"readout_s": 0.02, "exposure_s": 0.004}  # bands, samples: defaults


def test_trait_flags_reach_the_log_and_the_truth(tmp_path: Path) -> None:
    plain_mcap, plain_truth = _sim(tmp_path / "plain")
    mcap, truth_path = _sim(
        tmp_path / "traits",
        "--vibration-lines",
        "--gyro-bias=0.08,-0.05,0.03",
        f"--lens={LENS}",
        "--rolling-shutter=0.03,2",
        "--motion-blur=0.01,2",
        "--camera-offset-ms=20",
    )
    truth, plain = load_truth(truth_path), load_truth(plain_truth)
    log, plain_log = read_log(mcap), read_log(plain_mcap)
    assert log.camera_info is not None
    np.testing.assert_allclose(log.camera_info.D, [-0.28, 0.07, 2e-4, -2e-4, 0.0])
    np.testing.assert_allclose(truth["camera_D"], log.camera_info.D)
    assert float(truth["camera_readout_s"]) == 0.03
    assert float(truth["camera_exposure_s"]) == 0.01
    assert truth.camera_time_offset_ns == 20_000_000
    assert np.array_equal([im.t_ns for im in log.images], truth["camera_t_ns"])
    assert np.array_equal(truth.camera_capture_t_ns, plain["camera_t_ns"])
    bias_shift = truth["imu_gyro_bias"].astype(float) - plain["imu_gyro_bias"]
    np.testing.assert_allclose(
        bias_shift, np.tile([0.08, -0.05, 0.03], (len(bias_shift), 1)), atol=1e-6
    )
    lines = log.imu.accel - plain_log.imu.accel  # the bias offset moves the gyro only
    assert np.abs(lines).max() > 0.05
    assert not {"camera_D", "camera_readout_s", "camera_exposure_s"} & set(plain.arrays)


def test_sparse_texture_flag_changes_the_frames_only(tmp_path: Path) -> None:
    plain_mcap, plain_truth = _sim(tmp_path / "plain")
    mcap, truth_path = _sim(tmp_path / "sparse", "--sparse-texture")
    plain, sparse = read_log(plain_mcap), read_log(mcap)
    assert [im.data for im in plain.images] != [im.data for im in sparse.images]
    assert np.array_equal(plain.imu.accel, sparse.imu.accel)
    assert np.array_equal(
        load_truth(plain_truth)["camera_pose"], load_truth(truth_path)["camera_pose"]
    )


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--lens", "0.1,0.2"], "--lens: needs 5 comma-separated numbers, got 2"),
        (["--gyro-bias", "a,b,c"], "--gyro-bias: 'a,b,c' is not comma-separated numbers"),
        (["--rolling-shutter", "0.01,2,3"], "--rolling-shutter: needs 1 or 2"),
        (["--rolling-shutter", "0.5"], "camera.readout_s"),
        (["--rolling-shutter", "0.01,1"], "camera.shutter_bands"),
        (["--motion-blur", "0.01,2.5"], "--motion-blur: SAMPLES must be a whole number"),
        (["--motion-blur=-0.01"], "camera.exposure_s"),
    ],
)
def test_bad_trait_values_exit_2_naming_the_flag_or_field(
    flags: list[str], message: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["sim", *flags, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("visc sim: error:")
    assert message in err
    assert not any(tmp_path.iterdir())


def test_help_says_each_trait_is_off_by_default() -> None:
    parser = argparse.ArgumentParser()
    add_trait_flags(parser)
    flags = [a for a in parser._actions if a.dest != "help"]
    assert len(flags) == 7
    for action in flags:
        assert action.default is None or action.default is False
        assert "(default off" in str(action.help), action.option_strings
