"""The causal no-Doppler VIO's window on development drives: its error against the truth per
keyframe, with the window's outlier rejection at several thresholds (the choice of
``odometry.pipeline.causal.CAUSAL_WINDOW_OUTLIER_THRESHOLD``).

``python bench/bench_causal_window.py LOG.mcap... [--thresholds 0 0.004 0.006 0.012] [--mask]
[--lag 1] [--json]``

Each log (truth: the ``.gt.npz`` beside it) goes once through the front end without the radar
(as ``--causal --without-doppler`` runs it; ``--mask`` adds the radar's moving-point mask, the
Doppler setting's front end, to tell moving objects from other causes), then through the causal
VIO of :func:`odometry.pipeline.causal.causal_settings` once per threshold. Per run: the mean
RTE of the published keyframe steps (m; ``rte_m``) and of the fixed-lag states
(``lagged_rte_m``), the ATE after rigid alignment, the window's restarts, outliers and
diverged steps, and the CPU seconds; with ``--trace S`` also every S-th keyframe's body-frame
velocity error, position error (aligned at the first keyframe), accelerometer bias and tilt
error (the angle between the estimated and the true body z axes, degrees: a tilt the
accelerometer's horizontal bias can stand in for). ``--accel-bias-prior`` replaces the causal
setting's accelerometer-bias prior at the window's start
(``odometry.pipeline.causal.CAUSAL_ACCEL_BIAS_PRIOR_SIGMA``; 0.1: the labeler's).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np


def _truth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from odometry.pipeline.evaluation import load_ground_truth

    return load_ground_truth(path.with_name(path.name.removesuffix(".mcap") + ".gt.npz"))


def runs(
    path: Path,
    thresholds: list[float],
    mask: bool,
    lag_s: float,
    trace: int,
    accel_bias_prior: float | None = None,
) -> list[Any]:
    """One row per threshold on ``path``."""
    from labeler.settings import LabelerSettings
    from odometry.pipeline.causal import causal_settings
    from odometry.pipeline.features import log_images, track_images
    from odometry.pipeline.radar_inputs import radar_evidence
    from odometry.vio import estimate_trajectory
    from shared.config import load_settings
    from shared.geometry import interpolate_poses
    from shared.logs import read_log
    from shared.metrics import ate, relative_pose_errors

    base = causal_settings(load_settings(LabelerSettings).labeler.odometry, False, lag_s)
    if accel_bias_prior is not None:
        imu = base.vio.imu.model_copy(update={"accel_bias_prior_sigma": accel_bias_prior})
        base = base.model_copy(update={"vio": base.vio.model_copy(update={"imu": imu})})
    log = read_log(path)
    calibration = log.calibration
    radar = None
    if mask:
        floors = base.doppler_sigma_floor, base.doppler_elevation_sigma_floor
        radar = radar_evidence(log.radar, log.imu, calibration, *floors)
    images, period_ns = log_images(log)
    interval = base.vio.keyframe_interval_s
    frames = track_images(images, calibration, interval, base.tracker, radar, str(path), period_ns)
    gt_t, gt_T = _truth(path)
    out = []
    for threshold in thresholds:
        params = base.vio.model_copy(update={"window_outlier_threshold": threshold})
        tic = time.process_time()
        vio = estimate_trajectory(log.imu, frames, calibration.T_body_camera, params, (), str(path))
        cpu = time.process_time() - tic
        keep = (vio.t_ns >= gt_t[0]) & (vio.t_ns <= gt_t[-1])
        G = interpolate_poses(gt_t, gt_T, vio.t_ns[keep])
        E = vio.T_world_body[keep]
        lagged = E if vio.lagged is None else vio.lagged.T_world_body[keep]
        row: dict[str, Any] = {
            "log": str(path),
            "mask": mask,
            "threshold": threshold,
            "accel_bias_prior": params.imu.accel_bias_prior_sigma,
            "rte_m": round(float(np.mean(relative_pose_errors(G, E).rte_m)), 4),
            "lagged_rte_m": round(float(np.mean(relative_pose_errors(G, lagged).rte_m)), 4),
            "ate_m": round(ate(E[:, :3, 3], G[:, :3, 3]), 3),
            **{k: vio.stats.get(k, 0.0) for k in _STATS},
            "cpu_s": round(cpu, 1),
        }
        if trace:
            row["trace"] = _trace(vio, G, keep, trace)
        out.append(row)
    return out


_STATS = ("window_restarts", "window_outliers", "diverged_steps", "window_steadied")


def _trace(vio: Any, G: np.ndarray, keep: np.ndarray, every: int) -> list[list[float]]:
    """Every ``every``-th keyframe: time (s), true speed, body-frame velocity error (3), the
    position error with the track aligned at its first keyframe, the accelerometer bias (3),
    the tilt error (degrees)."""
    E = vio.T_world_body[keep]
    P = (G[0] @ np.linalg.inv(E[0]) @ E)[:, :3, 3]
    t = (vio.t_ns[keep] - vio.t_ns[keep][0]) / 1e9
    dt = np.diff(t)[:, None]
    gv = np.vstack([np.zeros(3), np.diff(G[:, :3, 3], axis=0) / dt])
    gvb = np.einsum("kji,kj->ki", G[:, :3, :3], gv)
    vb = np.einsum("kji,kj->ki", E[:, :3, :3], vio.velocity[keep])
    ba = vio.accel_bias[keep]
    cos_tilt = np.clip(np.einsum("ki,ki->k", E[:, :3, 2], G[:, :3, 2]), -1.0, 1.0)
    tilt = np.degrees(np.arccos(cos_tilt))
    rows = []
    for i in range(1, len(t), every):
        err = float(np.linalg.norm(P[i] - G[i, :3, 3]))
        rows.append(
            [
                round(float(x), 3)
                for x in (t[i], np.linalg.norm(gvb[i]), *(vb[i] - gvb[i]), err, *ba[i], tilt[i])
            ]
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", nargs="+", type=Path)
    parser.add_argument("--thresholds", type=float, nargs="+", default=[0.0, 0.004, 0.006, 0.012])
    parser.add_argument("--mask", action="store_true", help="the radar's moving-point mask")
    parser.add_argument("--lag", type=float, default=1.0, help="the causal lag (s)")
    parser.add_argument("--trace", type=int, default=0, help="every S-th keyframe's errors")
    parser.add_argument(
        "--accel-bias-prior",
        type=float,
        default=None,
        help="the window start's accelerometer-bias prior, m/s² (default: the causal setting's)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    for path in args.logs:
        rows = runs(path, args.thresholds, args.mask, args.lag, args.trace, args.accel_bias_prior)
        for row in rows:
            print(json.dumps(row) if args.json else row, flush=True)


if __name__ == "__main__":
    main()
