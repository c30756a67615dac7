"""``visc sim``: simulate drives into ROS 2 MCAP logs with ground-truth side files.

``visc sim --scenario urban-car --seconds 60 --seed 7 --vehicles 2 --out DIR`` writes
``DIR/<vehicle>/<log>.mcap``, ``<log>.gt.npz`` and ``<log>.depth.npz`` per vehicle and prints
what it wrote (``--json``: a machine-readable list). ``--pictures DIR`` instead renders the
documentation's example pictures (docs/simulator.md). ``--imu-vibration`` adds the IMU's
speed-dependent wheel and road vibration (off by default); the real-sensor trait flags
(``--vibration-lines``, ``--gyro-bias``, ``--lens``, ``--rolling-shutter``, ``--motion-blur``,
``--sparse-texture``, ``--camera-offset-ms``) are :mod:`visc.commands.sim_traits`'s.
``visc sim realism`` compares simulated radar frames with real ones
(:mod:`visc.commands.sim_realism`).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from shared.cli import settings_from_args
from sim.config import SCENARIOS, SimConfig, make_config
from visc.commands import sim_realism
from visc.commands.sim_traits import add_trait_flags, trait_blocks

if TYPE_CHECKING:
    from sim.drive import DriveResult


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``visc sim``."""
    p = subparsers.add_parser("sim", help="simulate camera + IMU + 4D-radar drive logs")
    p.add_argument("--scenario", choices=SCENARIOS, default="urban-car")
    p.add_argument("--seconds", type=float, default=60.0, help="drive length (default 60)")
    p.add_argument("--seed", type=int, default=0, help="same seed, same bytes (default 0)")
    p.add_argument("--smoke", type=float, default=0.0, help="smoke/fog density 0-1 (default 0)")
    p.add_argument("--vehicles", type=int, default=1, help="drives, one per vehicle (default 1)")
    p.add_argument("--out", type=Path, help="output folder (default DATA_DIR/sim)")
    p.add_argument(
        "--dynamic-share",
        type=float,
        default=0.8,
        help="moving share of the targets the camera sees (default 0.8)",
    )
    p.add_argument("--imu-rate", type=int, default=100, help="100, 200 or 400 Hz")
    p.add_argument(
        "--imu-vibration",
        action="store_true",
        help="speed-dependent wheel and road vibration in the IMU (default off)",
    )
    p.add_argument("--radar-rate", type=float, default=10.0, help="10-20 Hz (default 10)")
    p.add_argument(
        "--radar-offset-ms",
        type=float,
        default=0.0,
        help="radar stamps minus true capture times (default 0)",
    )
    p.add_argument("--light", type=float, default=1.0, help="illumination 0-1; < 1 is low light")
    p.add_argument("--no-depth", action="store_true", help="skip the depth-sensor side file")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument(
        "--pictures",
        type=Path,
        metavar="DIR",
        help="render the documentation pictures into DIR instead",
    )
    add_trait_flags(p)
    p.set_defaults(func=run)
    sim_realism.register(p.add_subparsers(dest="sim_command", metavar="{realism}"))


def _config(args: argparse.Namespace, index: int) -> SimConfig:
    traits = trait_blocks(args)
    return make_config(
        scenario=args.scenario,
        seconds=args.seconds,
        seed=args.seed,
        vehicle_index=index,
        dynamic_share=args.dynamic_share,
        imu={**imu_fields(args.imu_rate, args.imu_vibration), **traits["imu"]},
        radar={"rate_hz": args.radar_rate},
        smoke={"density": args.smoke},
        camera={"light": args.light, **traits["camera"]},
        depth={"enabled": not args.no_depth},
        timing={"radar_time_offset_ns": round(args.radar_offset_ms * 1e6), **traits["timing"]},
    )


def imu_fields(rate_hz: int, vibration: bool) -> dict[str, Any]:
    """The ``imu`` block of :func:`make_config` for ``--imu-rate`` / ``--imu-vibration``.

    Vibration on takes :class:`~sim.config.ImuVibrationConfig`'s defaults; off leaves the
    field at its default (None), so such a drive is the one made before the option existed.
    """
    fields: dict[str, Any] = {"rate_hz": rate_hz}
    if vibration:
        fields["vibration"] = {}
    return fields


def _reporter(label: str) -> tuple[Callable[[float], None], Callable[[], None]]:
    """A rich progress bar on a terminal, else a plain line every 10 %."""
    if sys.stderr.isatty():
        from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

        bar = Progress(
            TextColumn(label),
            BarColumn(),
            TextColumn("{task.percentage:>3.0f}%"),
            TimeRemainingColumn(),
            transient=True,
        )
        task = bar.add_task(label, total=1.0)
        bar.start()
        return (lambda f: bar.update(task, completed=f)), bar.stop
    last = [-1]

    def plain(fraction: float) -> None:
        step = int(fraction * 10)
        if step > last[0]:
            last[0] = step
            print(f"{label}: {step * 10}%", file=sys.stderr, flush=True)

    return plain, lambda: None


def _line(r: DriveResult) -> str:
    extra = " + .depth.npz" if r.depth else ""
    return (
        f"wrote {r.mcap} ({r.seconds:g} s: {r.imu_samples} imu, {r.images} images, "
        f"{r.radar_frames} radar frames, {r.radar_points} points, "
        f"{r.mcap_bytes / 1e6:.1f} MB) + .gt.npz{extra}"
    )


def run(args: argparse.Namespace) -> int:
    """Simulate the requested drives (or pictures) and report."""
    if args.vehicles < 1 or args.vehicles > 1000:
        raise make_error(f"--vehicles must be 1-1000, got {args.vehicles}")
    configs = [_config(args, i) for i in range(args.vehicles)]  # validates before any work
    if args.pictures is not None:
        return _pictures(args, configs[0])
    from sim.drive import simulate_drive  # imported here: `visc --help` stays fast

    out = args.out if args.out is not None else settings_from_args(args).data_dir / "sim"
    results: list[DriveResult] = []
    for config in configs:
        update, done = _reporter(f"{config.scenario} vehicle {config.vehicle_index}")
        try:
            results.append(simulate_drive(config, out, update))
        finally:
            done()
        if not args.json:
            print(_line(results[-1]), flush=True)
    if args.json:
        print(json.dumps([r.as_dict() for r in results], indent=2))
    return 0


def _pictures(args: argparse.Namespace, config: SimConfig) -> int:
    from shared.truth import load_truth
    from sim.drive import simulate_drive
    from sim.pictures import busiest_frame, write_pictures

    written: list[Any] = []
    with tempfile.TemporaryDirectory() as tmp:
        clear = simulate_drive(
            config.model_copy(update={"seconds": min(config.seconds, 10.0)}), Path(tmp) / "clear"
        )
        frame = busiest_frame(load_truth(clear.truth), 3.0)
        written += write_pictures(clear.mcap, clear.truth, args.pictures, config.scenario, frame)
        fog = config.smoke.model_copy(update={"density": 0.6})
        smoky = simulate_drive(
            config.model_copy(update={"seconds": min(config.seconds, 10.0), "smoke": fog}),
            Path(tmp) / "smoke",
        )  # same seed: the same drive, in smoke
        written += write_pictures(
            smoky.mcap, smoky.truth, args.pictures, f"{config.scenario}_smoke", frame
        )
    for path in written:
        print(f"wrote {path}")
    return 0


def make_error(message: str) -> Exception:
    """A command-line error (exit code 2)."""
    from shared.cli import fail

    return fail(message)
