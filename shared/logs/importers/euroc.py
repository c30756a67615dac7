"""EuRoC/ASL folders (``mav0/``: ``imu0``, ``cam0``/``cam1``, optional ground truth).

Body is the IMU's frame: each camera's extrinsic is ``inv(T_B_imu) @ T_B_cam`` from the two
``sensor.yaml`` ``T_BS``. The images are copied as they are (PNG); the IMU is clipped to the
camera's time span when both are there (a log is labelled where it has both).
``state_groundtruth_estimate0`` becomes the report's ground truth (poses of the IMU).
"""

from __future__ import annotations

import struct
from pathlib import Path
from typing import Any

import numpy as np

from shared.logs.importers.calibration import (
    SourceCalibration,
    camera_info,
    load_yaml,
    numbers,
    read_bounded,
    rigid,
)
from shared.logs.importers.errors import ImportSourceError
from shared.logs.importers.options import ImportOptions, Progress
from shared.logs.importers.output import ImportedLog, TimeWindow
from shared.logs.importers.report import GroundTruth
from shared.logs.pixels import image_size
from shared.logs.records import ImuSample
from shared.logs.transforms import invert

_NS = 1_000_000_000


def mav_root(path: Path) -> Path | None:
    """The ``mav0`` folder of a EuRoC source (the folder itself or its child), or None."""
    for candidate in (path, path / "mav0"):
        if (candidate / "imu0" / "data.csv").is_file() or (candidate / "cam0").is_dir():
            return candidate
    return None


def read_csv(path: Path, columns: int, max_bytes: int) -> np.ndarray:
    """The first ``columns`` fields of each row of a bounded EuRoC CSV (``#`` header), as
    strings (timestamps are parsed as integers, not floats, so nanoseconds stay exact)."""
    text = read_bounded(path, max_bytes, "CSV").decode("utf-8", "replace")
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    rows = [[c.strip() for c in ln.split(",")] for ln in lines]
    bad = next((i for i, r in enumerate(rows) if len(r) < columns), None)
    if bad is not None:
        raise ImportSourceError(f"{path}: row {bad + 1} has fewer than {columns} columns")
    return np.array([r[:columns] for r in rows], dtype=object).reshape(len(rows), columns)


def _t_bs(doc: dict[str, Any], where: str) -> np.ndarray:
    if "T_BS" not in doc:
        return np.eye(4)
    raw = doc["T_BS"]
    data = raw.get("data") if isinstance(raw, dict) else raw
    T = numbers(data, 16, f"{where}: T_BS").reshape(4, 4)
    return T


def _stamps(column: np.ndarray, where: Path) -> np.ndarray:
    try:
        return np.array([int(str(v)) for v in column], np.int64)
    except (ValueError, OverflowError) as err:
        raise ImportSourceError(f"{where}: a timestamp is not integer nanoseconds: {err}") from err


def _floats(rows: np.ndarray, where: Path) -> np.ndarray:
    try:
        return rows.astype(np.float64)
    except ValueError as err:
        raise ImportSourceError(f"{where}: not numeric: {err}") from err


def read_truth(mav: Path, max_bytes: int) -> GroundTruth | None:
    """The ground-truth poses (t, p, q_wxyz) of ``state_groundtruth_estimate0``, if any."""
    path = mav / "state_groundtruth_estimate0" / "data.csv"
    if not path.is_file():
        return None
    rows = read_csv(path, 8, max_bytes)
    if len(rows) == 0:
        return None
    t_ns = _stamps(rows[:, 0], path)
    values = _floats(rows[:, 1:8], path)
    poses = np.stack([rigid(v[0:3], np.r_[v[4:7], v[3]], f"{path}: pose") for v in values])
    return GroundTruth(t_ns, poses)


def euroc_calibration(mav: Path, camera: str, max_bytes: int) -> SourceCalibration:
    """The camera's intrinsics and body (IMU) -> camera extrinsic from the sensor.yaml files."""
    imu_doc = (
        load_yaml(mav / "imu0" / "sensor.yaml", max_bytes)
        if (mav / "imu0" / "sensor.yaml").is_file()
        else {}
    )
    cam_yaml = mav / camera / "sensor.yaml"
    if not cam_yaml.is_file():
        return SourceCalibration()
    doc = load_yaml(cam_yaml, max_bytes)
    T_b_imu = _t_bs(imu_doc, str(mav / "imu0" / "sensor.yaml"))
    T_b_cam = _t_bs(doc, str(cam_yaml))
    return SourceCalibration(invert(T_b_imu) @ T_b_cam, None, camera_info(doc, str(cam_yaml)))


def import_euroc(
    path: Path,
    out: Path,
    options: ImportOptions,
    calibration: SourceCalibration,
    window: TimeWindow,
    metadata: dict[str, str],
    progress: Progress | None,
) -> tuple[ImportedLog, dict[str, str], list[str], GroundTruth | None]:
    """Convert a EuRoC folder into a log at ``out``: (log, sources, notes, truth)."""
    mav = mav_root(path)
    if mav is None:
        raise ImportSourceError(f"{path}: no mav0/imu0/data.csv or mav0/cam0 (not EuRoC/ASL)")
    limits = options.limits
    camera = options.topics.get("image", "cam0")
    found = sorted(p.name for p in mav.iterdir() if p.is_dir())
    imu_csv = mav / "imu0" / "data.csv"
    if not imu_csv.is_file():
        raise ImportSourceError(f"{mav}: no imu0/data.csv (found {', '.join(found)})")
    imu = read_csv(imu_csv, 7, limits.text_bytes)
    if len(imu) == 0:
        raise ImportSourceError(f"{imu_csv}: no IMU samples")
    imu_t = _stamps(imu[:, 0], imu_csv)
    imu_v = _floats(imu[:, 1:7], imu_csv)
    notes: list[str] = ["no radar in a EuRoC folder: the log has no /radar/points"]
    sources = {"imu": str(imu_csv)}
    cam_csv = mav / camera / "data.csv"
    frames = np.zeros((0, 2), dtype=object)
    if cam_csv.is_file():
        frames = read_csv(cam_csv, 2, limits.text_bytes)
        sources["image"] = str(cam_csv)
    elif "image" in options.topics:
        raise ImportSourceError(f"{mav}: no {camera}/data.csv (found {', '.join(found)})")
    else:
        notes.append(f"no {camera}/data.csv: the log has no camera")
    cal = calibration.over(euroc_calibration(mav, camera, limits.text_bytes))
    cam_t = _stamps(frames[:, 0], cam_csv) if len(frames) else np.zeros(0, np.int64)
    if len(cam_t):
        keep = (imu_t >= cam_t.min()) & (imu_t <= cam_t.max())
        if not keep.all():
            notes.append(
                f"IMU clipped to the camera's span: {int((~keep).sum())} of {len(imu_t)} "
                "samples outside it left out"
            )
        imu_t, imu_v = imu_t[keep], imu_v[keep]
    window.begin(int(min(imu_t.min(initial=2**62), cam_t.min(initial=2**62))))
    log = ImportedLog(
        out, window, metadata, cal.T_body_camera, None, cal.camera if len(cam_t) else None
    )
    try:
        _write(log, mav / camera / "data", imu_t, imu_v, cam_t, frames, options, progress)
    finally:
        log.close()
    return log, sources, notes, read_truth(mav, limits.text_bytes)


def _write(
    log: ImportedLog,
    image_dir: Path,
    imu_t: np.ndarray,
    imu_v: np.ndarray,
    cam_t: np.ndarray,
    frames: np.ndarray,
    options: ImportOptions,
    progress: Progress | None,
) -> None:
    total = len(imu_t) + len(cam_t)
    i = j = 0
    while i < len(imu_t) or j < len(cam_t):
        if j >= len(cam_t) or (i < len(imu_t) and imu_t[i] <= cam_t[j]):
            v = imu_v[i]
            log.write_imu(ImuSample(int(imu_t[i]), v[3:6], v[0:3]))
            i += 1
        else:
            image = image_dir / str(frames[j, 1])
            data = read_bounded(image, options.limits.message_bytes, "image")
            try:
                width, height = image_size(data)
            except (ValueError, IndexError, struct.error) as err:
                raise ImportSourceError(f"{image}: not a PNG or JPEG: {err}") from err
            if width * height > options.limits.image_pixels:
                raise ImportSourceError(f"{image}: {width} x {height} pixels is over the bound")
            fmt = "jpeg" if data[:2] == b"\xff\xd8" else "png"
            log.write_image(int(cam_t[j]), data, fmt)
            j += 1
        done = i + j
        if progress is not None and (done % 500 == 0 or done == total):
            progress(done, total)
