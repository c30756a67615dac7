"""``visc log``: look into a drive log (ROS 2 MCAP) and rescue a cut one."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from shared.logs import inspect_log, salvage


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``visc log inspect`` and ``visc log salvage``."""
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
