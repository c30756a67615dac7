"""``visc log``: look into a drive log (ROS 2 MCAP), rescue a cut one, import other formats."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from shared.logs import inspect_log, salvage
from shared.logs.importers import (
    FORMATS,
    ImportOptions,
    ImportReport,
    import_log,
    parse_pairs,
)


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``visc log inspect``, ``visc log salvage`` and ``visc log import``."""
    parser = subparsers.add_parser("log", help="inspect or salvage a drive log (MCAP)")
    verbs = parser.add_subparsers(dest="verb", metavar="VERB", required=True)
    inspect = verbs.add_parser("inspect", help="topics, types, counts and rates of a log")
    inspect.add_argument("path", type=Path)
    inspect.add_argument("--json", action="store_true", help="machine-readable output")
    inspect.set_defaults(func=run_inspect)
    rescue = verbs.add_parser("salvage", help="copy the complete records of a cut log")
    rescue.add_argument("path", type=Path, help="the cut (or whole) log")
    rescue.add_argument("out", type=Path, help="the new, indexed log")
    rescue.add_argument("--json", action="store_true", help="machine-readable output")
    rescue.set_defaults(func=run_salvage)
    _register_import(verbs)


def _register_import(verbs: argparse._SubParsersAction) -> None:
    imp = verbs.add_parser(
        "import",
        help="convert a ROS 1 bag, rosbag2 folder or EuRoC folder into a drive log",
        description="Convert a source into the log contract (docs/log-import.md), then run "
        "the ingest validator on the result and say what it lacks.",
    )
    imp.add_argument("source", type=Path, help="a .bag file, a rosbag2 folder or a EuRoC folder")
    imp.add_argument("--out", type=Path, required=True, help="the log to write (.mcap)")
    imp.add_argument("--format", choices=FORMATS, default="auto")
    imp.add_argument(
        "--map",
        action="append",
        metavar="ROLE=TOPIC",
        help="source topic of a role (imu, image, camera_info, radar, tf; EuRoC: image=cam1); "
        "repeatable; unmapped roles are found by message type",
    )
    imp.add_argument(
        "--frame",
        action="append",
        metavar="ROLE=FRAME",
        help="the source's TF frame id of imu (the body), camera (optical) or radar, where the "
        "messages' own frame ids are empty or wrong; repeatable",
    )
    imp.add_argument("--calibration", type=Path, help="YAML extrinsics/intrinsics (overrides)")
    imp.add_argument("--start", type=float, default=0.0, metavar="S", help="seconds to skip")
    imp.add_argument("--duration", type=float, metavar="S", help="seconds to keep")
    imp.add_argument("--doppler-field", help="PointCloud2 field of the radial velocity")
    imp.add_argument("--rcs-field", help="PointCloud2 field of RCS/intensity/SNR/power")
    imp.add_argument(
        "--doppler-approaching",
        action="store_true",
        help="the source's Doppler is positive for approaching targets (negated on import)",
    )
    imp.add_argument(
        "--radar-trigger",
        metavar="TOPIC",
        help="std_msgs/Header trigger topic: unstamped scans take the latest trigger's stamp",
    )
    imp.add_argument(
        "--radar-min-latency",
        type=float,
        default=0.0,
        metavar="S",
        help="least time from a scan's trigger to its arrival (default 0)",
    )
    imp.add_argument("--image-format", choices=("png", "jpeg"), default="png")
    imp.add_argument(
        "--truth",
        type=Path,
        help="where to write the source's ground truth (TUM; default "
        "OUT with .tum when the source has one)",
    )
    imp.add_argument("--json", action="store_true", help="machine-readable output")
    imp.set_defaults(func=run_import)


def _jsonable(record: Any) -> dict[str, Any]:
    return json.loads(json.dumps(dataclasses.asdict(record), default=str))


def run_inspect(args: argparse.Namespace) -> int:
    """Print a log's summary; a malformed file is an InvalidInputError (exit 3)."""
    summary = inspect_log(args.path)
    if args.json:
        doc = _jsonable(summary)
        doc["duration_s"] = summary.duration_s
        topics: list[dict[str, Any]] = doc["topics"]
        for topic, entry in zip(summary.topics, topics, strict=True):
            entry["rate_hz"] = round(topic.rate_hz, 3)
        print(json.dumps(doc, indent=2))
        return 0
    state = "truncated: " + summary.reason if summary.truncated else "complete"
    table = Table(title=f"{summary.path} ({summary.size_bytes / 1e6:.1f} MB, {state})")
    for column in ("topic", "type", "messages", "rate Hz"):
        table.add_column(column, justify="right" if column in ("messages", "rate Hz") else "left")
    for topic in summary.topics:
        table.add_row(topic.topic, topic.schema_name, str(topic.count), f"{topic.rate_hz:.1f}")
    console = Console()
    console.print(table)
    console.print(
        f"duration {summary.duration_s:.2f} s, {summary.message_count} messages, "
        f"{summary.chunk_count} chunks ({', '.join(summary.compression) or 'none'})"
    )
    return 0


def run_salvage(args: argparse.Namespace) -> int:
    """Write the complete records of ``path`` into ``out``."""
    report = salvage(args.path, args.out)
    if args.json:
        print(json.dumps(_jsonable(report), indent=2))
    else:
        cut = f"cut ({report.reason})" if report.truncated else "complete"
        print(
            f"{report.path_in}: {cut}; {report.messages} messages recovered into {report.path_out}"
        )
    return 0


def _options(args: argparse.Namespace) -> ImportOptions:
    return ImportOptions(
        format=args.format,
        topics=parse_pairs(args.map, "--map"),
        frames=parse_pairs(args.frame, "--frame"),
        calibration=args.calibration,
        start_s=args.start,
        duration_s=args.duration,
        doppler_field=args.doppler_field,
        rcs_field=args.rcs_field,
        doppler_sign=-1.0 if args.doppler_approaching else 1.0,
        radar_trigger=args.radar_trigger,
        radar_min_latency_s=args.radar_min_latency,
        image_format=args.image_format,
    )


def _validate(path: Path) -> list[str]:
    from ingest.settings import ValidationSettings
    from ingest.validation import validate_log
    from shared.logs import TopicNames

    reasons, _ = validate_log(path, TopicNames(), ValidationSettings(), path.stat().st_size + 1)
    return reasons


def _write_truth(report: ImportReport, path: Path | None) -> Path | None:
    if report.truth is None or len(report.truth.t_ns) == 0:
        return None
    from odometry.pipeline.tum import write_tum

    target = path or Path(report.out).with_suffix(".tum")
    write_tum(target, report.truth.t_ns, report.truth.T_world_body)
    return target


def run_import(args: argparse.Namespace) -> int:
    """Import ``source`` into ``--out``, write its truth, validate the log; exit 0 when written
    (a log the validator refuses is still written, with the reasons printed)."""
    options = _options(args)
    console = Console(stderr=True)
    if args.json:
        report = import_log(args.source, args.out, options)
    else:
        from rich.progress import Progress

        with Progress(console=console, transient=True) as bar:
            task = bar.add_task(f"importing {args.source.name}", total=None)
            report = import_log(
                args.source,
                args.out,
                options,
                lambda done, total: bar.update(task, completed=done, total=total),
            )
    truth = _write_truth(report, args.truth)
    reasons = _validate(Path(report.out))
    if args.json:
        doc = report.to_json()
        doc["truth_file"] = None if truth is None else str(truth)
        doc["validation"] = reasons
        print(json.dumps(doc, indent=2))
        return 0
    table = Table(title=f"{report.source} ({report.format}) -> {report.out}")
    table.add_column("topic")
    table.add_column("messages", justify="right")
    table.add_column("from")
    by_out = {"/imu": "imu", "/camera/image/compressed": "image", "/radar/points": "radar"}
    for topic, n in report.counts.items():
        table.add_row(topic, str(n), report.sources.get(by_out.get(topic, ""), ""))
    out = Console()
    out.print(table)
    out.print(f"duration {report.duration_s:.2f} s")
    for reason, n in report.dropped.items():
        out.print(f"dropped {n}: {reason}")
    for note in report.notes:
        out.print(f"note: {note}")
    if truth is not None:
        out.print(f"ground truth ({len(report.truth.t_ns) if report.truth else 0} poses): {truth}")
    if reasons:
        out.print("not yet valid for labelling (ingest validator): " + "; ".join(reasons))
    else:
        out.print("valid for labelling (ingest validator: no reasons)")
    return 0
