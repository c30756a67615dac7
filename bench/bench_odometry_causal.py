"""The paper's Table III in its own setting: a causal VIO without Doppler, the learned odometer,
and their fusion, on held-out drives.

``python bench/bench_odometry_causal.py LOG.mcap... --odometer DIR [--doppler] [--json]``

Each log (ground truth: the ``.gt.npz`` beside it) runs once through ``run_odometry`` with
:func:`odometry.pipeline.causal.causal_settings` (exactly what ``visc eval odometry LOG --gt GT
--odometer DIR --causal --without-doppler`` runs): rows ``imu``, ``vio``, ``odometer`` and
``fused`` with RTE, RAE, ATE and drift, the ratio fused/VIO RTE (the paper's 0.66), and whether
the causal VIO drifts enough for the odometer to help: ``odometer/vio``, the odometer's RTE over
the VIO's, and the best ratio two independent errors of those sizes could fuse to,
``odo / √(vio² + odo²)``. ``--doppler`` also runs the causal VIO with the radar's Doppler
(``--doppler-only``: that alone).
``--lag S`` is stage (b)'s fixed lag (default ``odometry.pipeline.causal.CAUSAL_LAG_S``; 0:
none, each fused position from the data up to its keyframe's time): each row gives it as
``lag_s`` with the causal window's length (``window_s``, the lag where it is longer than
``VioParams.window_s``; ``window_keyframes``: the keyframes it holds) and the latency it had
(``lag_median_s``: the median time from a keyframe to the solve its state was taken from),
the ratio at lag 0 from the same VIO run (``fused_lag0_over_vio``) and the fixed-lag VIO's own
positions over the published ones (``vio_lagged_over_vio``: what the lag alone gives the VIO).

``--calibrate CAL.mcap...`` fits stage (b) for the causal VIO on calibration drives (never
held-out ones), per Doppler mode (``--doppler``: both) at the ``--lag`` given: the velocity
sigma of the IMU-bridged steps (:mod:`odometry.fusion.bridge`), ``1.4826 × median |e_b / dt|``
over every step and axis (``e_b`` the bridged step's error against the truth), and the VIO
position sigma of the causal (forward-only) filter, the value of ``--position-sigmas`` whose
worst fused/VIO RTE over that mode's calibration drives is smallest among those that leave the
fused ATE at most ``--ate-tolerance`` times the VIO's on each of them (if none does, the one
with the smallest worst ATE ratio; with ``--odometer``, the network's translations are fused as
in the pipeline); the values of ``odometry.pipeline.causal.CAUSAL_BRIDGE_VELOCITY_SIGMA_MS``
and ``CAUSAL_POSITION_SIGMA_M``.
It also prints the step variance scale ``median(e²/w) / 0.455`` (``e`` the VIO increment's
error, ``w`` the unscaled step model of :mod:`odometry.pipeline.vio_steps`), the values of
``CAUSAL_STEP_VARIANCE_SCALES`` (the per-frame confidence). Each table row also gives
``fused_without_network_over_vio``: stage (b) with the network left out (the bridged steps and
the VIO's positions alone), what the odometer adds, and ``fused_smoothed_over_vio``: stage (b)
with the backward pass added (hindsight, not causal: what the causal filter gives up).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
from calibrate_vio_steps import _CHI2_1_MEDIAN, step_errors
from fusion_bound import result_velocities

METHODS = ("imu", "vio", "odometer", "fused")
ROOT = Path(__file__).resolve().parents[1]


def _truth(path: Path) -> tuple[np.ndarray, np.ndarray]:
    from odometry.pipeline.evaluation import load_ground_truth

    return load_ground_truth(path.with_name(path.name.removesuffix(".mcap") + ".gt.npz"))


def table_rows(path: Path, odometer: Any, doppler: bool, lag_s: float) -> dict[str, Any]:
    """The four methods' metrics on one log in the causal setting, stage (b) at ``lag_s``."""
    from labeler.settings import LabelerSettings
    from odometry.pipeline import run_odometry
    from odometry.pipeline.causal import causal_fusion, causal_settings
    from odometry.pipeline.evaluation import evaluate
    from shared.config import load_settings
    from shared.logs import read_log

    settings = causal_settings(load_settings(LabelerSettings).labeler.odometry, doppler, lag_s)
    tic = time.perf_counter()
    log = read_log(path)
    result = run_odometry(log, settings, odometer)
    metrics = evaluate(result, *_truth(path))
    vio, odo = metrics["vio"].rte_m, metrics["odometer"].rte_m
    network = odometer.predict(log.imu, result.vio.t_ns, result.vio.T_world_body)
    smoothed = causal_fusion(log.imu, result.vio, network, settings, smooth=True)[0]
    lagged = result.vio.lagged
    at_time = dataclasses.replace(result.vio, lagged=None)
    lag0 = causal_fusion(log.imu, at_time, network, settings)[0]
    latency = 0.0 if lagged is None else float(np.median(lagged.solved_ns - result.vio.t_ns))
    return {
        "log": str(path),
        "doppler": doppler,
        "lag_s": lag_s,
        "window_s": settings.vio.window_s,
        "window_keyframes": _window_keyframes(result.vio.t_ns, settings.vio.window_s),
        "lag_median_s": round(latency / 1e9, 3),
        "path_m": round(metrics["vio"].path_m, 1),
        "methods": {k: metrics[k].to_dict() for k in METHODS},
        "fused_over_vio": round(metrics["fused"].rte_m / vio, 4),
        "odometer_over_vio": round(odo / vio, 3),
        "independent_bound": round(odo / float(np.hypot(vio, odo)), 4),
        "fused_without_network_over_vio": round(
            _fused_metrics(result, causal_fusion(log.imu, result.vio, None, settings)[0], path)[0],
            4,
        ),
        "fused_smoothed_over_vio": round(_fused_metrics(result, smoothed, path)[0], 4),
        "fused_lag0_over_vio": round(_fused_metrics(result, lag0, path)[0], 4),
        "vio_lagged_over_vio": None
        if lagged is None
        else round(_fused_metrics(result, lagged.positions, path)[0], 4),
        "init_mode": result.vio.init_mode,
        # the causal window's landmarks rejected as outliers, its restarts after a runaway
        # solve (each keyframe is still scored), all its restarts and its indeterminate steps
        # solved again with weak priors instead of a restart
        "window_outliers": result.vio.stats.get("window_outliers", 0.0),
        "diverged_steps": result.vio.stats.get("diverged_steps", 0.0),
        "window_restarts": result.vio.stats.get("window_restarts", 0.0),
        "window_steadied": result.vio.stats.get("window_steadied", 0.0),
        "seconds": round(time.perf_counter() - tic, 1),
    }


def _window_keyframes(t_ns: np.ndarray, window_s: float) -> int:
    """The median number of keyframes a causal window of ``window_s`` holds."""
    ends = np.searchsorted(t_ns, t_ns + round(window_s * 1e9), side="right")
    return int(np.median((ends - np.arange(len(t_ns)))[ends < len(t_ns)]))


def calibration_runs(
    paths: list[Path], doppler_modes: tuple[bool, ...], lag_s: float
) -> list[dict[str, Any]]:
    """The causal VIO on each calibration log, with what the step model needs."""
    from labeler.settings import LabelerSettings
    from odometry.pipeline import run_odometry
    from odometry.pipeline.causal import causal_settings
    from shared.config import load_settings
    from shared.geometry import interpolate_poses
    from shared.logs import read_log

    base = load_settings(LabelerSettings).labeler.odometry
    runs = []
    for path in paths:
        log = read_log(path)
        gt_t, gt_T = _truth(path)
        for doppler in doppler_modes:
            settings = causal_settings(base, doppler, lag_s)
            result = run_odometry(log, settings)
            runs.append(
                {
                    "log": str(path),
                    "doppler": doppler,
                    "settings": settings,
                    "drive": log,
                    "result": result,
                    "vio": result.vio,
                    "velocities": tuple(result_velocities(log, settings)) if doppler else (),
                    "gt": interpolate_poses(gt_t, gt_T, result.vio.t_ns),
                    "truth": (gt_t, gt_T),
                }
            )
    return runs


def unscaled_step_variance(run: dict[str, Any]) -> np.ndarray:
    """(K - 1, 3) the step model's variance before any calibration scale."""
    from odometry.pipeline.vio_steps import vio_step_variance

    s = run["settings"]
    return vio_step_variance(
        run["vio"],
        run["velocities"],
        s.vio,
        s.vio_camera_step_sigma_m,
        s.vio_scale_drift,
        s.vio_accel_walk,
    )


def _fused_metrics(result: Any, positions: np.ndarray, path: Path) -> tuple[float, float]:
    """fused/VIO RTE and ATE with these fused keyframe positions (VIO attitudes)."""
    from odometry.pipeline.evaluation import evaluate
    from shared.geometry import interpolate_poses

    vio = result.vio
    T = vio.T_world_body.copy()
    T[:, :3, 3] = positions
    trajectories = {"vio": result.trajectories["vio"]}
    trajectories["fused"] = interpolate_poses(vio.t_ns, T, result.t_ns)
    probe = dataclasses.replace(result, trajectories=trajectories)
    metrics = evaluate(probe, *_truth(path))
    return (
        metrics["fused"].rte_m / metrics["vio"].rte_m,
        metrics["fused"].ate_m / metrics["vio"].ate_m,
    )


def pick_position_sigma(
    worst_rte: dict[float, float], worst_ate: dict[float, float], ate_tolerance: float
) -> float:
    """The sigma with the smallest worst fused/VIO RTE among those whose worst fused/VIO ATE
    is at most ``ate_tolerance``; if there is none, the one with the smallest worst ATE."""
    ok = [s for s in worst_rte if worst_ate[s] <= ate_tolerance]
    if not ok:
        return min(worst_ate, key=lambda s: worst_ate[s])
    return min(ok, key=lambda s: worst_rte[s])


def calibrate(
    paths: list[Path],
    odometer: Any,
    doppler_modes: tuple[bool, ...],
    position_sigmas: list[float],
    ate_tolerance: float = 1.0,
    lag_s: float = 0.0,
) -> dict[str, Any]:
    """Stage (b)'s constants per Doppler mode at ``lag_s`` and, per run, its errors and the
    sigma grid."""
    from odometry.fusion import bridged_steps
    from odometry.pipeline.causal import causal_fusion, stage_b_states

    runs = calibration_runs(paths, doppler_modes, lag_s)
    errors = [step_errors(run) for run in runs]
    w = [unscaled_step_variance(run) for run in runs]
    bridged_errors, rates = [], []
    for run, e in zip(runs, errors, strict=True):
        vio = run["vio"]
        bridged, dt = bridged_steps(
            run["drive"].imu, vio.t_ns, *stage_b_states(vio), run["settings"].vio.imu
        )
        eb = e + bridged - np.diff(vio.positions, axis=0)
        bridged_errors.append(eb)
        rates.append(eb / dt[:, None])
    scales, velocity_sigma, position_sigma = {}, {}, {}
    networks = [
        None
        if odometer is None
        else odometer.predict(run["drive"].imu, run["vio"].t_ns, run["vio"].T_world_body)
        for run in runs
    ]
    grid: dict[int, dict[str, tuple[float, float]]] = {i: {} for i in range(len(runs))}
    for doppler in doppler_modes:
        mine = [i for i, run in enumerate(runs) if run["doppler"] == doppler]
        ratios = np.concatenate([(errors[i] ** 2 / w[i]).ravel() for i in mine])
        scales[doppler] = float(np.median(ratios) / _CHI2_1_MEDIAN)
        pooled = np.concatenate([np.abs(rates[i]).ravel() for i in mine])
        velocity_sigma[doppler] = float(1.4826 * np.median(pooled))
        worst_rte, worst_ate = {}, {}
        for sigma in position_sigmas:
            for i in mine:
                run = runs[i]
                fused, _ = causal_fusion(
                    run["drive"].imu,
                    run["vio"],
                    networks[i],
                    run["settings"],
                    velocity_sigma[doppler],
                    sigma,
                )
                rte, ate = _fused_metrics(run["result"], fused, Path(run["log"]))
                grid[i][f"{sigma:g}"] = (round(rte, 4), round(ate, 3))
            worst_rte[sigma] = max(grid[i][f"{sigma:g}"][0] for i in mine)
            worst_ate[sigma] = max(grid[i][f"{sigma:g}"][1] for i in mine)
        position_sigma[doppler] = pick_position_sigma(worst_rte, worst_ate, ate_tolerance)
    rows = []
    for i, run in enumerate(runs):
        e, eb = errors[i], bridged_errors[i]
        nis = e**2 / (scales[run["doppler"]] * w[i])
        rows.append(
            {
                "log": run["log"],
                "doppler": run["doppler"],
                "steps": len(e),
                "median_nis": round(float(np.median(nis) / _CHI2_1_MEDIAN), 3),
                "mean_nis": round(float(np.mean(nis)), 2),
                "vio_step_err_mm": round(1e3 * float(np.linalg.norm(e, axis=1).mean()), 3),
                "bridged_step_err_mm": round(1e3 * float(np.linalg.norm(eb, axis=1).mean()), 3),
                "fused_over_vio_rte_ate": grid[i],
            }
        )
    mode = {True: "doppler", False: "no_doppler"}
    return {
        "lag_s": lag_s,
        "step_variance_scale": {mode[k]: round(v, 3) for k, v in scales.items()},
        "velocity_sigma_ms": {mode[k]: round(v, 4) for k, v in velocity_sigma.items()},
        "position_sigma_m": {mode[k]: v for k, v in position_sigma.items()},
        "runs": rows,
    }


def _commit() -> str:
    out = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
    )
    return out.stdout.strip() or _export_commit()


def _export_commit() -> str:
    """The commit an export (``git archive``, no ``.git``) names in its ``COMMIT`` file."""
    marker = ROOT / "COMMIT"
    return marker.read_text().strip() if marker.is_file() else ""


def _markdown(rows: list[dict[str, Any]]) -> str:
    lines = [
        "| drive | method | RTE m | RAE ° | ATE m | drift % |",
        "| --- | --- | --- | --- | --- | --- |",
    ]
    for row in rows:
        name = f"{Path(row['log']).name} ({'Doppler' if row['doppler'] else 'no Doppler'})"
        if "failed" in row:
            lines.append(f"| {name} | VIO failed: {row['failed']} | | | | |")
            continue
        for i, method in enumerate(METHODS):
            m = row["methods"][method]
            lines.append(
                f"| {name if i == 0 else ''} | {method} | {m['rte_m']:.5f} | {m['rae_deg']:.4f} "
                f"| {m['ate_m']:.3f} | {m['drift_pct']:.2f} |"
            )
    lines += [
        "",
        "| drive | lag s | fused/VIO RTE | at lag 0 | fixed-lag VIO/VIO | without the network "
        "| smoothed (hindsight) | odometer/VIO RTE | independent bound |",
    ]
    lines.append("| --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for row in (r for r in rows if "failed" not in r):
        name = f"{Path(row['log']).name} ({'Doppler' if row['doppler'] else 'no Doppler'})"
        lagged = row["vio_lagged_over_vio"]
        lines.append(
            f"| {name} | {row['lag_median_s']:g} | {row['fused_over_vio']:.3f} "
            f"| {row['fused_lag0_over_vio']:.3f} | {'–' if lagged is None else f'{lagged:.3f}'} "
            f"| {row['fused_without_network_over_vio']:.3f} "
            f"| {row['fused_smoothed_over_vio']:.3f} | {row['odometer_over_vio']:.2f} "
            f"| {row['independent_bound']:.3f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("logs", type=Path, nargs="+", help="drive logs with .gt.npz beside them")
    parser.add_argument("--odometer", type=Path, help="odometer checkpoint (required for tables)")
    parser.add_argument("--doppler", action="store_true", help="also the causal VIO with Doppler")
    parser.add_argument(
        "--calibrate", action="store_true", help="the logs are calibration drives: fit stage (b)"
    )
    parser.add_argument(
        "--lag",
        type=float,
        default=None,
        help="stage (b)'s fixed lag, s (default: odometry.pipeline.causal.CAUSAL_LAG_S; 0: none)",
    )
    parser.add_argument(
        "--position-sigmas",
        type=float,
        nargs="+",
        default=[0.005, 0.01, 0.015, 0.02, 0.03, 0.05, 0.1, 0.2, 0.5, 1.0],
        help="--calibrate: the VIO position sigmas (m) tried",
    )
    parser.add_argument(
        "--ate-tolerance",
        type=float,
        default=1.0,
        help=(
            "--calibrate: the largest fused/VIO ATE a position sigma may leave on any drive "
            "(1.0: stage (b) never worse than the VIO in ATE there; 1.1 until 2026-12-21)"
        ),
    )
    parser.add_argument(
        "--doppler-only", action="store_true", help="only the causal VIO with Doppler"
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    odometer = None
    if args.odometer is not None:
        from odometry.odometer import load_odometer

        odometer = load_odometer(args.odometer)
    from shared.errors import VISCError

    modes = (False, True) if args.doppler else (False,)
    if args.doppler_only:
        modes = (True,)
    from odometry.pipeline.causal import CAUSAL_LAG_S

    lag_s = CAUSAL_LAG_S if args.lag is None else args.lag
    header = {"commit": _commit(), "load_before": round(os.getloadavg()[0], 2)}
    if args.calibrate:
        report = {
            **header,
            **calibrate(
                args.logs, odometer, modes, args.position_sigmas, args.ate_tolerance, lag_s
            ),
        }
        report["load_after"] = round(os.getloadavg()[0], 2)
        print(json.dumps(report, indent=None if args.json else 2))
        return
    if odometer is None:
        parser.error("--odometer is required for the table")
    rows = []
    for path in args.logs:
        for doppler in modes:
            try:
                row = table_rows(path, odometer, doppler, lag_s)
            except VISCError as err:  # a causal VIO that diverges or cannot start is a result
                row = {"log": str(path), "doppler": doppler, "failed": str(err)}
            rows.append(row)
            if args.json:
                print(json.dumps(row), flush=True)
    if not args.json:
        print(_markdown(rows))
        load = round(os.getloadavg()[0], 2)
        print(f"\ncommit {header['commit']}, load {header['load_before']} -> {load}")


if __name__ == "__main__":
    main()
