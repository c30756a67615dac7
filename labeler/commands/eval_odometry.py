"""``visc eval odometry LOG.mcap --gt GT``: RTE, RAE, ATE and drift of each odometry method."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.table import Table

from labeler.commands.odometry import _odometer
from labeler.settings import LabelerSettings
from odometry.pipeline import run_odometry
from odometry.pipeline.causal import CAUSAL_LAG_S, causal_settings
from odometry.pipeline.evaluation import MethodMetrics, evaluate, load_ground_truth
from odometry.pipeline.plot import plot_trajectories
from shared.cli import settings_from_args
from shared.geometry import interpolate_poses
from shared.logs import read_log


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``odometry`` under ``visc eval`` (a ``visc.eval`` entry point)."""
    parser = subparsers.add_parser(
        "odometry",
        help="accuracy of IMU-only, VIO, learned odometer and fused trajectories",
        description=(
            "RTE (m) and RAE (deg): mean error of the relative motion between consecutive "
            "radar frames; ATE (m): RMSE after a rigid alignment; drift: final position error "
            "per 100 m of path with the first pose aligned."
        ),
    )
    parser.add_argument("log", type=Path, help="drive log (.mcap)")
    parser.add_argument("--gt", type=Path, required=True, help="ground truth: .gt.npz or TUM")
    parser.add_argument("--odometer", type=Path, help="learned odometer checkpoint directory")
    parser.add_argument(
        "--causal",
        action="store_true",
        help=(
            "the paper's setting: a causal fixed-lag VIO (each pose from the data up to its "
            "time, as VINS-Fusion runs) and the stage (b) fitted for it; the rows imu, vio, "
            "odometer and fused are then all of that run"
        ),
    )
    parser.add_argument(
        "--lag",
        type=float,
        default=CAUSAL_LAG_S,
        help=(
            "with --causal: stage (b)'s fixed lag in seconds, each keyframe's VIO state as its "
            "window re-solved it up to this much later (the fused row's lag_s in --json; 0: "
            "none, every fused pose from the data up to its time)"
        ),
    )
    parser.add_argument(
        "--without-doppler",
        action="store_true",
        help=(
            "also run the stages with a visual-inertial-only VIO (no radar ego-velocity, as in "
            "the paper): extra rows vio_nodoppler (and odometer_/fused_nodoppler); with "
            "--causal, the causal VIO itself runs without it (no extra rows)"
        ),
    )
    parser.add_argument(
        "--fusion-errors",
        choices=("independent", "random_walk"),
        default=None,
        help=(
            "stage (b)'s model of the learned-inertial position error (default: the "
            "labeler.odometry.fusion_errors setting)"
        ),
    )
    parser.add_argument(
        "--plot", type=Path, help="PNG of the top-down trajectories (truth, VIO, fused)"
    )
    parser.add_argument(
        "--window",
        type=_interval,
        metavar="START:END",
        help=(
            "also the metrics of the radar frames from START to END s after the truth's first "
            "sample (rows METHOD_window), e.g. a camera blackout"
        ),
    )
    parser.add_argument("--json", action="store_true", help="one object per method")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the stages on the log and print the table."""
    settings = settings_from_args(args, LabelerSettings)
    gt_t, gt_T = load_ground_truth(args.gt)
    log = read_log(args.log)
    odometer = _odometer(args.odometer)
    odometry = settings.labeler.odometry
    if args.causal:
        odometry = causal_settings(odometry, not args.without_doppler, args.lag)
    result = run_odometry(log, odometry, odometer, args.fusion_errors)
    window = None
    if args.window is not None:
        window = (int(gt_t[0] + args.window[0] * 1e9), int(gt_t[0] + args.window[1] * 1e9))
    metrics = evaluate(result, gt_t, gt_T)
    windowed = {f"{k}_window": v for k, v in evaluate(result, gt_t, gt_T, window).items()}
    tracks: dict[str, np.ndarray] = {
        k: result.trajectories[k] for k in ("vio", "fused") if k in result.trajectories
    }
    if args.without_doppler and not args.causal:
        visual = run_odometry(
            log, odometry.model_copy(update={"use_doppler": False}), odometer, args.fusion_errors
        )
        for name, m in evaluate(visual, gt_t, gt_T).items():
            if name != "imu":
                metrics[f"{name}_nodoppler"] = m
        for name, m in evaluate(visual, gt_t, gt_T, window).items():
            if name != "imu":
                windowed[f"{name}_nodoppler_window"] = m
        if len(visual.t_ns) == len(result.t_ns) and (visual.t_ns == result.t_ns).all():
            tracks["vio (no Doppler)"] = visual.trajectories["vio"]
    if window is not None:
        metrics.update(windowed)
    if args.plot is not None:
        gt = interpolate_poses(gt_t, gt_T, result.t_ns)
        plot_trajectories(args.plot, f"{args.log.name}", gt, tracks)
    if args.json:
        doc: dict[str, dict[str, float | int]] = {k: v.to_dict() for k, v in metrics.items()}
        if args.causal and "fused" in doc:
            doc["fused"]["lag_s"] = odometry.vio.causal_lag_s
        print(json.dumps(doc, indent=2))
    else:
        render(metrics, str(args.log))
    return 0


def _interval(text: str) -> tuple[float, float]:
    start, _, end = text.partition(":")
    try:
        bounds = float(start), float(end)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: expected START:END in seconds") from err
    if not bounds[0] < bounds[1]:
        raise argparse.ArgumentTypeError(f"{text!r}: START must be before END")
    return bounds


def render(metrics: dict[str, MethodMetrics], title: str) -> None:
    """The table of methods × metrics on stdout."""
    table = Table(title=title, title_justify="left")
    for col in ("method", "RTE m", "RAE deg", "ATE m", "drift %/100 m", "pairs"):
        table.add_column(col, justify="left" if col == "method" else "right")
    for name, m in metrics.items():
        table.add_row(
            name,
            f"{m.rte_m:.4f}",
            f"{m.rae_deg:.4f}",
            f"{m.ate_m:.3f}",
            f"{m.drift_pct:.2f}",
            str(m.pairs),
        )
    Console(file=sys.stdout).print(table)
