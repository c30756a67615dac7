"""VIO on a real EuRoC/ASL folder: ``python bench/bench_vio_real.py PATH/mav0 [--json]``.

Reads the folder directly with ``visc log import``'s EuRoC pieces
(``shared.logs.importers.euroc``: ``cam0/data.csv`` + PNGs, the ``sensor.yaml`` extrinsics, the
IMU as the body frame), runs the KLT front end on the real images at the
back end's keyframe rate and the VIO on its tracks, and reports whether and when it
initialised, how (standstill or motion), the estimated gyro bias, tracks per frame and the
extent of the trajectory (a platform that stands should stay within centimetres); the ATE
too where the folder has ``state_groundtruth_estimate0``. With
``--seconds S`` only the first S seconds of images are used; ``--max-features N`` caps the
tracker (24 imitates a sparsely textured scene); ``--camera cam1`` uses the other camera;
``--no-standstill-factors`` leaves vision and the IMU alone to hold the platform after the start
(their drift), where by default the standstill factors hold it. Real data is never committed:
pass the path of a fetched copy (e.g. Kimera-VIO's ``tests/data/MicroEurocDataset/mav0``).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

_MAX_TEXT = 1 << 26  # bytes of one CSV or YAML file
_MAX_IMAGE = 1 << 24  # bytes of one image file


def read_imu(mav: Path) -> Any:
    """``imu0/data.csv`` as an :class:`shared.logs.ImuSeries` (rate first, then specific force)."""
    from shared.logs import ImuSeries
    from shared.logs.importers.euroc import read_csv

    rows = read_csv(mav / "imu0" / "data.csv", 7, _MAX_TEXT)
    t_ns = np.array([int(str(r)) for r in rows[:, 0]], np.int64)
    values = rows[:, 1:7].astype(np.float64)
    return ImuSeries(t_ns, values[:, 3:6], values[:, 0:3])


def read_images(mav: Path, camera: str = "cam0") -> tuple[np.ndarray, list[Path]]:
    """Image times and files of ``camera``."""
    from shared.logs.importers.euroc import read_csv

    rows = read_csv(mav / camera / "data.csv", 2, _MAX_TEXT)
    t_ns = np.array([int(str(r)) for r in rows[:, 0]], np.int64)
    return t_ns, [mav / camera / "data" / str(name) for name in rows[:, 1]]


def run(
    root: Path,
    seconds: float | None,
    max_features: int | None = None,
    camera: str = "cam0",
    standstill_factors: bool = True,
) -> dict[str, Any]:
    """Track, estimate and summarise one ASL folder (``max_features``: the tracker's cap;
    without ``standstill_factors`` only vision and the IMU hold a standing platform)."""
    from odometry.frontend import KltTracker, TrackerParams
    from odometry.vio import VioParams, estimate_trajectory
    from odometry.vio.smoother import select_keyframes
    from shared.logs.importers.calibration import read_bounded
    from shared.logs.importers.euroc import euroc_calibration, mav_root, read_truth

    mav = mav_root(root)
    if mav is None:
        raise SystemExit(f"{root}: not a EuRoC/ASL folder (no mav0/imu0/data.csv)")
    calibration = euroc_calibration(mav, camera, _MAX_TEXT)
    if calibration.camera is None or calibration.T_body_camera is None:
        raise SystemExit(f"{mav}: no {camera}/sensor.yaml")
    image_t, files = read_images(mav, camera)
    imu = read_imu(mav)
    params = VioParams(standstill_factors=standstill_factors)
    tracker_params = (
        TrackerParams() if max_features is None else TrackerParams(max_features=max_features)
    )
    tracker = KltTracker(calibration.camera, tracker_params)
    end = image_t[0] + (seconds * 1e9 if seconds else np.inf)
    frames = []
    tic = time.perf_counter()
    missing = 0
    for t, path in zip(image_t, files, strict=True):
        if t > end:
            break
        if not path.is_file():  # listed in data.csv but not in the folder (a trimmed copy)
            missing += 1
            continue
        data = np.frombuffer(read_bounded(path, _MAX_IMAGE, "image"), np.uint8)
        gray = cv2.imdecode(data, cv2.IMREAD_GRAYSCALE)
        if gray is None:
            raise ValueError(f"{path}: not an image")
        frames.append(tracker.track(int(t), gray))
    track_s = time.perf_counter() - tic
    counts = np.array([len(f) for f in frames])
    kf = [frames[i] for i in select_keyframes(frames, params.keyframe_interval_s)]
    survive = [
        len(np.intersect1d(a.track_ids, b.track_ids)) for a, b in zip(kf, kf[5:], strict=False)
    ]
    row: dict[str, Any] = {
        "path": str(root),
        "camera": camera,
        "max_features": tracker_params.max_features,
        "standstill_factors": standstill_factors,
        "frames": len(frames),
        "images_listed_but_missing": missing,
        "log_s": round((frames[-1].t_ns - frames[0].t_ns) / 1e9, 2),
        "tracks_per_frame_median": float(np.median(counts)),
        "tracks_per_frame_min": int(counts.min()),
        "tracks_surviving_0_5s_median": float(np.median(survive)) if survive else 0.0,
        "track_s": round(track_s, 2),
    }
    tic = time.perf_counter()
    try:
        T_body_camera = calibration.T_body_camera
        traj = estimate_trajectory(imu, frames, T_body_camera, params, source=str(mav))
    except Exception as err:  # the bench reports the failure instead of a traceback
        row.update(initialised=False, error=f"{type(err).__name__}: {err}")
        return row
    pos = traj.positions
    row.update(
        initialised=True,
        init_mode=traj.init_mode,
        init_at_s=round(traj.stats["init_delay_s"], 3),
        gyro_bias_first=[round(float(x), 4) for x in traj.gyro_bias[0]],
        gyro_bias_last=[round(float(x), 4) for x in traj.gyro_bias[-1]],
        keyframes=len(traj),
        still_keyframes=int(traj.stats["still_keyframes"]),
        extent_m=round(float(np.linalg.norm(pos.max(axis=0) - pos.min(axis=0))), 4),
        max_distance_m=round(float(np.linalg.norm(pos - pos[0], axis=1).max()), 4),
        end_speed_ms=round(float(np.linalg.norm(traj.velocity[-1])), 4),
        vio_s=round(time.perf_counter() - tic, 2),
    )
    truth = read_truth(mav, _MAX_TEXT)
    if truth is not None:  # EuRoC's poses of the IMU, the body here
        from shared.geometry import interpolate_poses
        from shared.metrics import ate

        inside = (traj.t_ns >= truth.t_ns[0]) & (traj.t_ns <= truth.t_ns[-1])
        gt = interpolate_poses(truth.t_ns, truth.T_world_body, traj.t_ns[inside])
        row["ate_m"] = round(float(ate(pos[inside], gt[:, :3, 3])), 4)
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("path", type=Path, help="the ASL folder (mav0)")
    parser.add_argument("--seconds", type=float, default=None, help="use only the first S s")
    parser.add_argument(
        "--max-features", type=int, default=None, help="the tracker's cap (sparse texture: 24)"
    )
    parser.add_argument("--camera", default="cam0", help="which camera folder (cam0, cam1)")
    parser.add_argument(
        "--no-standstill-factors",
        action="store_true",
        help="no zero-velocity factors after the start: the drift of vision and IMU alone",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    row = run(
        args.path, args.seconds, args.max_features, args.camera, not args.no_standstill_factors
    )
    if args.json:
        print(json.dumps(row, indent=2))
    else:
        for key, value in row.items():
            print(f"{key:>30}: {value}")


if __name__ == "__main__":
    main()
