"""``visc train odometer LOG.mcap... --out DIR``: the learned inertial odometer from logs.

Self-supervised: the targets are each log's own VIO translations. Prints one line per epoch
and writes the checkpoint (weights in safetensors, config and history in JSON) after each.

``--calibrate CAL.mcap...`` then fits the variance inflation of the predicted covariance on
calibration drives (not training drives) and stores it in the checkpoint; with no training logs
it calibrates the checkpoint already in ``--out``.
"""

from __future__ import annotations

import argparse
import json
import logging
from pathlib import Path

from labeler.settings import LabelerSettings
from odometry.odometer import (
    EpochReport,
    OdometerCheckpointError,
    OdometerConfig,
    OdometerError,
    OdometerTrainConfig,
    calibrate,
    load_checkpoint,
    train,
)
from odometry.odometer.checkpoint import save_calibration
from odometry.odometer.targets import log_segments
from shared.cli import fail, settings_from_args
from shared.observability import configure_logging, event

LOG = logging.getLogger("visc.odometry.odometer")


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``odometer`` under ``visc train`` (a ``visc.train`` entry point)."""
    parser = subparsers.add_parser("odometer", help="train the learned inertial odometer")
    parser.add_argument(
        "logs",
        type=Path,
        nargs="*",
        metavar="LOG.mcap",
        help="training logs (none: only --calibrate the checkpoint in --out)",
    )
    parser.add_argument("--out", type=Path, required=True, help="checkpoint directory")
    d = OdometerTrainConfig()
    parser.add_argument("--epochs", type=int, default=d.epochs)
    parser.add_argument("--mse-epochs", type=int, default=d.mse_epochs, help="MSE before NLL")
    parser.add_argument("--batch-size", type=int, default=d.batch_size)
    parser.add_argument("--lr", type=float, default=d.lr)
    parser.add_argument("--history-s", type=float, default=OdometerConfig().history_s)
    parser.add_argument("--seed", type=int, default=d.seed)
    parser.add_argument("--no-random-yaw", action="store_true", help="disable the yaw perturbation")
    parser.add_argument(
        "--yaw-range-deg",
        type=float,
        default=d.yaw_range_deg,
        help="the yaw perturbation's range, ± degrees (default 180: any yaw)",
    )
    parser.add_argument(
        "--calibrate",
        type=Path,
        nargs="+",
        metavar="CAL.mcap",
        help="calibration drives (neither training nor evaluation drives): fit the covariance's "
        "variance inflation per axis so its NIS is unbiased on them",
    )
    parser.add_argument("--json", action="store_true", help="print the history as JSON")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Build the targets, train, checkpoint."""
    settings = settings_from_args(args, LabelerSettings)
    configure_logging(settings.log_level, settings.log_format)
    missing = [str(p) for p in [*args.logs, *(args.calibrate or [])] if not p.is_file()]
    if missing:
        raise fail(f"no such log: {', '.join(missing)}")
    if not args.logs:
        if not args.calibrate:
            raise fail("give training logs, --calibrate CAL.mcap..., or both")
        return run_calibration(args)
    if args.epochs < 1 or args.mse_epochs < 0 or args.batch_size < 1:
        raise fail("--epochs and --batch-size must be positive, --mse-epochs not negative")
    model_config = OdometerConfig(history_s=args.history_s)
    config = OdometerTrainConfig(
        epochs=args.epochs,
        mse_epochs=args.mse_epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        random_yaw=not args.no_random_yaw,
        yaw_range_deg=args.yaw_range_deg,
    )
    sets = []
    for path in args.logs:
        seg = log_segments(path, model_config, args.out / "targets")
        event(LOG, "odometer_targets", log=str(path), segments=len(seg), valid=int(seg.valid.sum()))
        if not args.json:
            print(
                f"{path}: {int(seg.valid.sum())}/{len(seg)} segments with VIO targets", flush=True
            )
        sets.append(seg)
    summary = {
        "logs": [str(p) for p in args.logs],
        "segments": [int(s.valid.sum()) for s in sets],
        "targets": "vio",
    }

    def progress(r: EpochReport) -> None:
        event(LOG, "odometer_epoch", epoch=r.epoch, loss=r.loss, train=r.train, val=r.validation)
        if not args.json:
            print(
                f"epoch {r.epoch}/{config.epochs} {r.loss}: train {r.train:.5f} "
                f"val {r.validation:.5f} ({r.seconds:.1f} s)",
                flush=True,
            )

    result = train(sets, args.out, model_config, config, summary, progress)
    if args.json and not args.calibrate:
        print(json.dumps({"out": str(args.out), "epochs": [vars(e) for e in result.epochs]}))
    elif not args.json:
        print(f"wrote {args.out}")
    return run_calibration(args) if args.calibrate else 0


def run_calibration(args: argparse.Namespace) -> int:
    """Fit the checkpoint's variance inflation on the ``--calibrate`` drives and store it."""
    try:
        model, meta = load_checkpoint(args.out)
    except OdometerCheckpointError as err:
        raise fail(str(err)) from err
    trained = {Path(p).resolve() for p in meta.get("data", {}).get("logs", [])}
    overlap = [str(p) for p in args.calibrate if p.resolve() in trained]
    if overlap:
        raise fail(f"calibration drives must not be training drives: {', '.join(overlap)}")
    sets = []
    for path in args.calibrate:
        seg = log_segments(path, model.config, args.out / "targets")
        event(LOG, "odometer_calibration_log", log=str(path), valid=int(seg.valid.sum()))
        sets.append(seg)
    try:
        calibration = calibrate(model, sets, [str(p) for p in args.calibrate])
    except OdometerError as err:
        raise fail(str(err)) from err
    save_calibration(args.out, calibration.to_dict())
    s = calibration.variance_scale
    event(LOG, "odometer_calibrated", scale=list(s), nis_before=calibration.nis_before)
    if args.json:
        print(json.dumps({"out": str(args.out), "calibration": calibration.to_dict()}))
    else:
        print(
            f"calibrated {args.out} on {calibration.segments} segments: variance x "
            f"{s[0]:.2f} {s[1]:.2f} {s[2]:.2f} (NIS {calibration.nis_before:.2f} -> "
            f"{calibration.nis_after:.2f}, expected 3)"
        )
    return 0
