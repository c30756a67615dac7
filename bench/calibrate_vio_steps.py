"""Calibrate the VIO step-noise model: ``python bench/calibrate_vio_steps.py LOG.mcap... [--json]``.

For each log (ground truth: the ``.gt.npz`` beside it) the VIO runs with and without the radar's
Doppler factors; each keyframe increment's error against the truth (both expressed in the VIO's
frame at the increment's start, so heading drift accumulated before it does not count) is set
against the unscaled variance of :func:`odometry.pipeline.vio_steps.vio_step_variance`. The
printed scale is ``median(e² / w) / 0.455`` over all increments and axes (both VIO variants
pooled),
the value for ``labeler.odometry.vio_step_variance_scale``; the camera's scale drift
(``vio_scale_drift``) and the unmodelled acceleration walk (``vio_accel_walk``) are chosen from
``--drifts`` and ``--walks`` (see :func:`fit`). Per log and per kind
of step (camera seen, blind on IMU + Doppler, blind on IMU only) it also prints the mean NIS
with that scale (1 is honest). Use calibration drives only, never held-out ones.

``--cache DIR`` keeps each VIO run (pickled) so that a second call only refits.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pickle
from pathlib import Path
from typing import Any

import numpy as np


def vio_runs(path: Path, cache: Path | None) -> list[dict[str, Any]]:
    """The VIO with and without Doppler on one log (from ``cache`` when there)."""
    from odometry.pipeline import radar_evidence, run_odometry
    from odometry.pipeline.evaluation import load_ground_truth
    from odometry.settings import OdometrySettings
    from shared.geometry import interpolate_poses
    from shared.logs import read_log

    out = []
    log = None
    for doppler in (True, False):
        settings = OdometrySettings(use_doppler=doppler)
        file = cache / f"{_cache_key(path, settings)}.pkl" if cache else None
        if file is not None and file.is_file():
            out.append(pickle.loads(file.read_bytes()))
            continue
        log = log or read_log(path)
        vio = run_odometry(log, settings).vio
        velocities: tuple[Any, ...] = ()
        if doppler:
            cal = log.calibration
            velocities = radar_evidence(
                log.radar,
                log.imu,
                cal,
                settings.doppler_sigma_floor,
                settings.doppler_elevation_sigma_floor,
            ).velocities
        gt_t, gt_T = load_ground_truth(path.with_name(path.name.replace(".mcap", ".gt.npz")))
        run: dict[str, Any] = {
            "log": str(path),
            "doppler": doppler,
            "vio": vio,
            "velocities": tuple(velocities),
            "gt": interpolate_poses(gt_t, gt_T, vio.t_ns),
        }
        if file is not None:
            file.parent.mkdir(parents=True, exist_ok=True)
            file.write_bytes(pickle.dumps(run))
        out.append(run)
    return out


def _cache_key(path: Path, settings: Any) -> str:
    """What the VIO run depends on (not stage (b)'s settings)."""
    fields = {"tracker", "vio", "use_doppler", "doppler_sigma_floor"}
    fields.add("doppler_elevation_sigma_floor")
    text = f"{path.resolve()}|{settings.model_dump_json(include=fields)}"
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def step_errors(run: dict[str, Any]) -> np.ndarray:
    """(K - 1, 3) VIO increment errors in the VIO's world axes, heading drift removed."""
    vio, gt = run["vio"], run["gt"]
    R_v, R_g = vio.T_world_body[:-1, :3, :3], gt[:-1, :3, :3]
    dv = np.diff(vio.positions, axis=0)
    dg = np.diff(gt[:, :3, 3], axis=0)
    dg_in_vio = np.einsum("kij,kjl,kl->ki", R_v, np.transpose(R_g, (0, 2, 1)), dg)
    return np.asarray(dv - dg_in_vio)


_CHI2_1_MEDIAN = 0.4549  # median of e²/σ² for a Gaussian error


def fit(
    runs: list[dict[str, Any]], drifts: list[float], walks: list[float], camera_sigma_m: float
) -> tuple[tuple[float, float, float], list[np.ndarray], list[dict[str, float]]]:
    """(scale drift, acceleration walk, variance scale) that make the model about equally
    honest on every run and kind of step.

    For each (drift, walk) the scale is ``median(e²/w) / 0.455`` over all steps and axes (a
    median, so that a run where the VIO itself went wrong does not set every other's weights);
    kept is the pair whose groups (run × kind of step, at least 30 steps) have median NIS
    closest to 1: least mean ``|log NIS|``.
    """
    from odometry.pipeline.vio_steps import step_kinds, vio_step_variance
    from odometry.settings import OdometrySettings

    params = OdometrySettings().vio
    errors = [step_errors(run) for run in runs]
    kinds = [step_kinds(run["vio"], run["velocities"]) for run in runs]
    best: tuple[tuple[float, float, float], float, list[np.ndarray]] | None = None
    grid = []
    for drift in drifts:
        for walk in walks:
            w = [
                vio_step_variance(
                    run["vio"], run["velocities"], params, camera_sigma_m, drift, walk
                )
                for run in runs
            ]
            ratios = [e**2 / wr for e, wr in zip(errors, w, strict=True)]
            scale = float(np.median(np.concatenate(ratios)) / _CHI2_1_MEDIAN)
            groups = [
                np.median(r[k == kind]) / _CHI2_1_MEDIAN / scale
                for r, k in zip(ratios, kinds, strict=True)
                for kind in set(k.tolist())
                if (k == kind).sum() >= 30
            ]
            misfit = float(np.mean(np.abs(np.log(groups))))
            grid.append(
                {
                    "scale_drift": drift,
                    "accel_walk": walk,
                    "scale": round(scale, 4),
                    "misfit": round(misfit, 4),
                }
            )
            if best is None or misfit < best[1]:
                best = ((drift, walk, scale), misfit, w)
    assert best is not None
    return best[0], best[2], grid


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("logs", type=Path, nargs="+")
    parser.add_argument("--cache", type=Path, help="folder for the VIO runs")
    parser.add_argument(
        "--drifts",
        type=float,
        nargs="+",
        default=[1e-4, 3e-4, 1e-3, 3e-3, 1e-2, 3e-2],
        help="scale-drift values (1/√s) tried",
    )
    parser.add_argument(
        "--walks",
        type=float,
        nargs="+",
        default=[0.0, 3e-3, 1e-2, 2e-2, 3e-2, 5e-2],
        help="unmodelled acceleration walks (m/s²/√s) tried",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    from odometry.pipeline.vio_steps import step_kinds
    from odometry.settings import OdometrySettings

    runs = [run for path in args.logs for run in vio_runs(path, args.cache)]
    sigma = OdometrySettings().vio_camera_step_sigma_m
    (drift, walk, scale), w, grid = fit(runs, args.drifts, args.walks, sigma)
    report: dict[str, Any] = {
        "scale_drift": drift,
        "accel_walk": walk,
        "scale": round(scale, 4),
        "camera_step_sigma_m": sigma,
        "steps": int(sum(len(x) for x in w)),
        "grid": grid,
        "load": round(os.getloadavg()[0], 2),
        "logs": [],
    }
    for run, wr in zip(runs, w, strict=True):
        e = step_errors(run)
        kinds = step_kinds(run["vio"], run["velocities"])
        entry: dict[str, Any] = {"log": run["log"], "doppler": run["doppler"]}
        for kind in ("seen", "blind_velocity", "blind_imu"):
            sel = kinds == kind
            if sel.any():
                r = e[sel] ** 2 / wr[sel] / scale
                entry[kind] = {
                    "steps": int(sel.sum()),
                    "nis": round(float(np.mean(r)), 3),
                    "median_nis": round(float(np.median(r) / _CHI2_1_MEDIAN), 3),
                    "rms_err_mm": round(1e3 * float(np.sqrt(np.mean(e[sel] ** 2))), 3),
                    "rms_sigma_mm": round(1e3 * float(np.sqrt(scale * np.mean(wr[sel]))), 3),
                }
        report["logs"].append(entry)
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(
        f"scale drift {drift:g} /√s, acceleration walk {walk:g} m/s²/√s, variance scale "
        f"{report['scale']} over {report['steps']} steps (load {report['load']})"
    )
    for g in grid:
        print(
            f"  drift {g['scale_drift']:g} walk {g['accel_walk']:g}: scale {g['scale']} "
            f"misfit {g['misfit']}"
        )
    for entry in report["logs"]:
        parts = [
            f"{k}: n={v['steps']} NIS {v['nis']} (median-based {v['median_nis']}) "
            f"err {v['rms_err_mm']} mm σ {v['rms_sigma_mm']} mm"
            for k, v in entry.items()
            if isinstance(v, dict)
        ]
        print(f"{Path(entry['log']).name} doppler={entry['doppler']}: " + "; ".join(parts))


if __name__ == "__main__":
    main()
