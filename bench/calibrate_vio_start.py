"""How the standstill tests of the VIO start read calibration drives:
``python bench/calibrate_vio_start.py LOG.mcap... [--json]`` (each with its ``.gt.npz``).

For every keyframe of each log (the KLT front end at the back end's keyframe rate, no radar
mask) it takes the window of ``init_window_s`` ending there and asks the three tests
``odometry.vio`` uses: the quiet IMU (``ImuStream.is_still``), the still camera
(``standstill.camera_still``) and the steady IMU (``standstill.steady_imu``). The truth says
whether the vehicle stood (fastest speed in the window below 0.01 m/s) or moved (above
0.05 m/s). A camera-first standstill is the still camera and the steady IMU together
(``camera_first``, with the fastest true speed of a window where it fired); ``quiet_first`` is
the quiet-IMU standstill as it always was. Neither should fire while moving, except in the
window where a smooth start begins. Run it on calibration drives only (never on the held-out ones).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def calibrate(path: Path) -> dict[str, Any]:
    """Counts of each test's answers on the still and the moving windows of one log."""
    from odometry.pipeline.evaluation import load_ground_truth
    from odometry.pipeline.features import track_images
    from odometry.vio import ImuStream, VioParams
    from odometry.vio.smoother import select_keyframes
    from odometry.vio.standstill import camera_still, feature_motion, steady_imu
    from shared.logs import read_log

    params = VioParams()
    log = read_log(path)
    frames = track_images(log.images, log.calibration, params.keyframe_interval_s)
    keyframes = [frames[i] for i in select_keyframes(frames, params.keyframe_interval_s)]
    stream = ImuStream(log.imu, str(path))
    gt_t, gt_T = load_ground_truth(path.with_name(path.name.replace(".mcap", ".gt.npz")))
    speed = np.linalg.norm(np.gradient(gt_T[:, :3, 3], gt_t / 1e9, axis=0), axis=1)
    t = np.array([f.t_ns for f in keyframes], np.int64)
    span = int(params.init_window_s * 1e9)
    counts = {
        kind: {
            "windows": 0,
            "quiet": 0,
            "quiet_first": 0,
            "camera": 0,
            "steady": 0,
            "camera_first": 0,
            "camera_first_fastest_ms": 0.0,
        }
        for kind in ("still", "moving")
    }
    for k in range(len(t)):
        j = int(np.searchsorted(t, t[k] - span))
        if t[k] - t[j] < span * 0.9 or t[j] < stream.start_ns or t[k] > stream.end_ns:
            continue
        inside = (gt_t >= t[j]) & (gt_t <= t[k])
        if not inside.any():
            continue
        fastest = float(speed[inside].max())
        kind = "still" if fastest < 0.01 else "moving" if fastest > 0.05 else None
        if kind is None:
            continue
        quiet = stream.is_still(
            int(t[j]), int(t[k]), params.static_gyro_std, params.static_accel_std
        )
        camera = camera_still(keyframes[j : k + 1], params)
        steady = steady_imu(stream, int(t[j]), int(t[k]), params)
        c = counts[kind]
        c["windows"] += 1
        c["quiet"] += quiet
        c["camera"] += camera
        c["steady"] += steady
        c["camera_first"] += camera and steady
        if camera and steady:
            c["camera_first_fastest_ms"] = round(max(c["camera_first_fastest_ms"], fastest), 3)
        # the quiet-IMU start as it always was: quiet, and the first and last frames' tracks
        # (static_min_tracks of them) not moving
        motion = feature_motion(keyframes[j], keyframes[k], params.static_min_tracks)
        c["quiet_first"] += quiet and motion <= params.static_feature_motion
    return {"log": str(path), **counts}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", type=Path)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    rows = [calibrate(p) for p in args.logs]
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    for row in rows:
        print(row["log"])
        for kind in ("still", "moving"):
            print(f"  {kind:>6}: {row[kind]}")


if __name__ == "__main__":
    main()
