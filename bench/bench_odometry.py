"""Odometry speed and accuracy: ``python bench/bench_odometry.py LOG.mcap... [--odometer DIR]``.

Runs every odometry stage (radar Doppler, KLT front end, VIO, IMU baseline and, with an
odometer, the learned odometer and the two-stage fusion) on each log, pinned to one CPU core
with one torch/BLAS thread, and reports seconds per stage and the real-time factor (log
seconds per wall second; above 1 is faster than real time). With ``--gt`` (default: the log's
``.gt.npz`` beside it) it also prints RTE/RAE/ATE/drift per method; ``--plot DIR`` draws the
top-down trajectories (ground truth, VIO, fused) as PNGs; ``--json`` prints everything;
``--window START:END`` scores only the radar frames in that stretch (seconds from the log
start), to compare runs that start at different times over the same span.

Without logs it simulates a 60 s urban drive (seed 101) into a temporary folder first.
``--simulate OUT --scenario S --seed N [--smoke D] [--vibration] [--blackout START:END]`` only
writes one drive (as ``visc sim`` does) — with ``--vibration`` its IMU feels speed-dependent
wheel and road vibration (``ImuConfig.vibration``, as ``visc sim --imu-vibration``); with
``--blackout`` the camera's frames are black in that interval (``CameraConfig.blackouts``: an
unlit tunnel), the other sensors unchanged. ``--trait NAME`` (repeatable) adds one of the real
sensors' traits (:data:`TRAITS`, docs/simulator.md): ``lines`` (engine or rotor lines with the
road vibration, ``sim.config.real_vibration``), ``gyro-bias`` (0.08 rad/s about z), ``sparse``
(sparse texture), ``rolling`` (30 ms readout), ``blur`` (10 ms exposure), ``lens`` (EuRoC cam0's
plumb_bob distortion), ``camera-offset`` (image stamps 20 ms late).
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path
from typing import Any

#: ``--trait`` names and the simulator fields each sets (merged per block).
TRAITS: dict[str, dict[str, dict[str, Any]]] = {
    "gyro-bias": {"imu": {"gyro_bias_offset": (0.0, 0.0, 0.08)}},
    "sparse": {"camera": {"sparse_texture": True}},
    "rolling": {"camera": {"readout_s": 0.03}},
    "blur": {"camera": {"exposure_s": 0.01}},
    "lens": {"camera": {"distortion": (-0.28, 0.07, 2e-4, -2e-4, 0.0)}},
    "camera-offset": {"timing": {"camera_time_offset_ns": 20_000_000}},
}


def trait_fields(scenario: str, traits: list[str]) -> dict[str, dict[str, Any]]:
    """The ``make_config`` blocks of ``--trait`` names (``lines`` depends on the scenario)."""
    from sim.config import real_vibration

    out: dict[str, dict[str, Any]] = {}
    for name in traits:
        if name == "lines":
            blocks = {"imu": {"vibration": real_vibration(scenario)}}
        else:
            blocks = TRAITS[name]
        for block, values in blocks.items():
            out[block] = {**out.get(block, {}), **values}
    return out


def _single_core(core: int) -> None:
    if core >= 0:
        os.sched_setaffinity(0, {core})
    import torch

    torch.set_num_threads(1)


def bench_log(
    path: Path,
    odometer: Any,
    gt: Path | None,
    plot: Path | None,
    causal: bool = False,
    window_s: tuple[float, float] | None = None,
) -> dict[str, Any]:
    """Time the stages on one log; metrics and a plot when the truth is there. ``causal``: the
    paper's causal setting (:func:`odometry.pipeline.causal.causal_settings`, with or without
    Doppler as the settings' ``use_doppler`` says), as ``visc eval odometry --causal`` runs.
    ``window_s``: the metrics of the radar frames inside it only (seconds from the log start),
    so that two runs that start at different times can be scored over the same stretch."""
    from labeler.settings import LabelerSettings
    from odometry.pipeline import run_odometry
    from odometry.pipeline.evaluation import evaluate, load_ground_truth
    from shared.config import load_settings
    from shared.geometry import interpolate_poses
    from shared.logs import read_log

    tic = time.perf_counter()
    log = read_log(path)
    read_s = time.perf_counter() - tic
    tic = time.perf_counter()
    # The same settings as `visc odometry`: VISC_CONFIG file and VISC_* environment variables.
    settings = load_settings(LabelerSettings).labeler.odometry
    if causal:
        from odometry.pipeline.causal import causal_settings

        settings = causal_settings(settings, use_doppler=settings.use_doppler)
    result = run_odometry(log, settings, odometer=odometer)
    run_s = time.perf_counter() - tic
    row: dict[str, Any] = {
        "log": str(path),
        "log_s": round(log.duration_s, 2),
        "read_s": round(read_s, 2),
        "stages_s": {k: round(v, 2) for k, v in result.timings.items()},
        "odometry_s": round(run_s, 2),
        "realtime_factor": round(log.duration_s / run_s, 2),
        "init_mode": result.vio.init_mode,
        "vio_start_s": round((int(result.vio.t_ns[0]) - log.start_ns) / 1e9, 2),
        "degraded_s": round(sum(d.seconds for d in result.degraded if d.reason == "camera"), 2),
    }
    truth = gt or path.with_name(path.name.replace(".mcap", ".gt.npz"))
    if truth.is_file():
        gt_t, gt_T = load_ground_truth(truth)
        window = None
        if window_s is not None:
            window = (
                log.start_ns + round(window_s[0] * 1e9),
                log.start_ns + round(window_s[1] * 1e9),
            )
            row["window_s"] = list(window_s)
        metrics = evaluate(result, gt_t, gt_T, window)
        row["metrics"] = {k: v.to_dict() for k, v in metrics.items()}
        if plot is not None:
            from odometry.pipeline.plot import plot_trajectories

            at_radar = interpolate_poses(gt_t, gt_T, result.t_ns)
            tracks = {
                str(k): result.trajectories[k] for k in ("vio", "fused") if k in result.trajectories
            }
            name = f"{path.parent.parent.name}-{path.stem}"  # sim layout: DIR/<vehicle>/<log>
            plot_trajectories(plot / f"{name}.png", name, at_radar, tracks)
    return row


def simulate(
    out: Path,
    scenario: str,
    seed: int,
    smoke: float,
    seconds: float,
    vib: bool,
    blackouts: tuple[tuple[float, float], ...] = (),
    traits: tuple[str, ...] = (),
) -> Path:
    """Write one drive under ``out`` (vibrating IMU with ``vib``, black camera frames inside
    ``blackouts``); its MCAP path."""
    from sim import ImuVibrationConfig, make_config, simulate_drive

    fields: dict[str, Any] = {"scenario": scenario, "seconds": seconds, "seed": seed}
    fields["smoke"] = {"density": smoke}
    if vib:
        fields["imu"] = {"vibration": ImuVibrationConfig()}
    if blackouts:
        fields["camera"] = {"blackouts": blackouts}
    for block, values in trait_fields(scenario, list(traits)).items():
        fields[block] = {**fields.get(block, {}), **values}
    return Path(simulate_drive(make_config(**fields), out).mcap)


def _interval(text: str) -> tuple[float, float]:
    start, _, end = text.partition(":")
    try:
        return float(start), float(end)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START:END in seconds") from err


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--simulate", type=Path, help="only write one drive into this folder")
    parser.add_argument("--scenario", default="urban-car", help="with --simulate")
    parser.add_argument("--seed", type=int, default=101, help="with --simulate")
    parser.add_argument("--smoke", type=float, default=0.0, help="with --simulate")
    parser.add_argument("--seconds", type=float, default=60.0, help="with --simulate")
    parser.add_argument("--vibration", action="store_true", help="with --simulate")
    parser.add_argument(
        "--blackout",
        type=_interval,
        action="append",
        default=[],
        metavar="START:END",
        help="with --simulate: black camera frames from START to END s (repeatable)",
    )
    parser.add_argument(
        "--trait",
        choices=["lines", *TRAITS],
        action="append",
        default=[],
        help="with --simulate: a real sensor trait (repeatable)",
    )
    parser.add_argument("logs", type=Path, nargs="*")
    parser.add_argument("--odometer", type=Path, help="learned odometer checkpoint")
    parser.add_argument("--gt", type=Path, help="ground truth (only with one log)")
    parser.add_argument("--plot", type=Path, help="folder for trajectory PNGs")
    parser.add_argument("--core", type=int, default=0, help="CPU core to pin to (-1: none)")
    parser.add_argument(
        "--causal",
        action="store_true",
        help="the paper's causal VIO (visc eval odometry --causal; Doppler as the settings say)",
    )
    parser.add_argument(
        "--window",
        type=_interval,
        help="metrics over START:END only (seconds from the log start; ATE of that stretch)",
    )
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.simulate is not None:
        path = simulate(
            args.simulate,
            args.scenario,
            args.seed,
            args.smoke,
            args.seconds,
            args.vibration,
            tuple(args.blackout),
            tuple(args.trait),
        )
        print(f"wrote {path}")
        return
    _single_core(args.core)
    from odometry.odometer import load_odometer

    odometer = load_odometer(args.odometer) if args.odometer else None
    logs = list(args.logs)
    tmp = None
    if not logs:
        from sim import make_config, simulate_drive

        tmp = tempfile.TemporaryDirectory()
        config = make_config(scenario="urban-car", seconds=60.0, seed=101, depth={"enabled": False})
        logs = [simulate_drive(config, Path(tmp.name)).mcap]
    gt = args.gt if len(logs) == 1 else None
    rows = [bench_log(p, odometer, gt, args.plot, args.causal, args.window) for p in logs]
    if args.json:
        print(json.dumps(rows, indent=2))
    else:
        print(f"one core, load {os.getloadavg()[0]:.1f}")
        for row in rows:
            stages = " ".join(f"{k}={v}" for k, v in row["stages_s"].items())
            print(
                f"{Path(row['log']).name}: {row['log_s']} s of log in {row['odometry_s']} s "
                f"(x{row['realtime_factor']} real time; {stages})"
            )
            for name, m in row.get("metrics", {}).items():
                print(
                    f"  {name:9s} RTE {m['rte_m']:.4f} m  RAE {m['rae_deg']:.4f} deg  "
                    f"ATE {m['ate_m']:.3f} m  drift {m['drift_pct']:.2f} %"
                )
    if tmp is not None:
        tmp.cleanup()


if __name__ == "__main__":
    main()
