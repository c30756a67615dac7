"""EuRoC/ASL folders: IMU and camera with their sensor.yaml geometry, and the ground truth."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ingest.settings import ValidationSettings
from ingest.validation import validate_log
from odometry.pipeline.tum import read_tum
from shared.logs import TopicNames, read_log
from shared.logs.importers import ImportOptions, ImportSourceError, import_log
from tests.shared.logs.importers.sources import EUROC_T_B_CAM, T0, imu_values, write_euroc
from visc.cli import main


def test_a_euroc_folder_imports_camera_and_imu_clipped_to_the_camera(tmp_path: Path) -> None:
    out = tmp_path / "out.mcap"
    report = import_log(write_euroc(tmp_path / "euroc"), out)
    assert report.format == "euroc"
    log = read_log(out)
    assert len(log.images) == 20
    assert log.images[0].format == "png"
    assert log.imu.t_ns.min() == T0
    assert log.imu.t_ns.max() <= T0 + 950_000_000
    first = 100  # the IMU starts 0.5 s (100 samples) before the camera
    accel, gyro = imu_values(first)
    np.testing.assert_allclose(log.imu.accel[0], accel)
    np.testing.assert_allclose(log.imu.gyro[0], gyro)
    assert int(log.images[3].decode(grayscale=True)[0, 0]) == 15
    cam = log.camera_info
    assert cam is not None
    assert (cam.width, cam.height) == (32, 24)
    np.testing.assert_allclose(cam.K, [[30, 0, 16], [0, 31, 12], [0, 0, 1]])
    assert cam.distortion_model == "plumb_bob"
    assert len(cam.D) == 5
    transforms = {(t.parent, t.child): t.T for t in log.static_transforms}
    np.testing.assert_allclose(transforms["base_link", "camera_optical"], EUROC_T_B_CAM, atol=1e-12)
    reasons = validate_log(out, TopicNames(), ValidationSettings(), 1 << 40)[0]
    assert reasons == [
        "missing_topic:/radar/points",
        "no_calibration:no transform base_link->radar in /tf_static",
    ]
    assert report.truth is not None
    assert len(report.truth.t_ns) == 191
    np.testing.assert_allclose(report.truth.T_world_body[10][:3, 3], [0.1, 0.0, 1.0])


def test_the_cli_writes_the_truth_as_tum_and_reports_validation(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = write_euroc(tmp_path / "euroc")
    out = tmp_path / "out.mcap"
    assert main(["log", "import", str(src), "--out", str(out), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["counts"]["/camera/image/compressed"] == 20
    assert doc["validation"][0] == "missing_topic:/radar/points"
    t_ns, poses = read_tum(Path(doc["truth_file"]))
    assert len(t_ns) == 191
    assert abs(poses[0][2, 3] - 1.0) < 1e-9


def test_the_cli_turns_a_refusal_into_an_error_line_and_exit_code(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = write_euroc(tmp_path / "euroc")
    code = main(["log", "import", str(src), "--out", str(tmp_path / "o.mcap"), "--map", "imu"])
    assert code == 3
    assert "not ROLE=VALUE" in capsys.readouterr().err


def test_a_euroc_folder_with_bad_rows_or_no_imu_is_refused(tmp_path: Path) -> None:
    src = write_euroc(tmp_path / "euroc", truth=False)
    (src / "mav0" / "imu0" / "data.csv").write_text("#t\n1,2,3\n")
    with pytest.raises(ImportSourceError, match="row 1 has fewer than 7 columns"):
        import_log(src, tmp_path / "o.mcap")
    (src / "mav0" / "imu0" / "data.csv").unlink()
    with pytest.raises(ImportSourceError, match=r"no imu0/data\.csv"):
        import_log(src, tmp_path / "o.mcap", ImportOptions(format="euroc"))
