"""Evaluation tables: rich on the terminal, JSON and Markdown files."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, TextIO

from rich.console import Console
from rich.table import Table

from shared.files import write_text_atomic
from trainer.evaluation.harness import EvalMetrics

COLUMNS = (
    ("epe_m", "EPE m", "{:.3f}"),
    ("epe_static_m", "EPE static", "{:.3f}"),
    ("epe_dynamic_m", "EPE dyn", "{:.3f}"),
    ("acc_s", "AccS", "{:.3f}"),
    ("acc_r", "AccR", "{:.3f}"),
    ("rte_m", "RTE m", "{:.3f}"),
    ("rae_deg", "RAE °", "{:.3f}"),
    ("miou", "mIoU", "{:.3f}"),
    ("pairs", "pairs", "{}"),
)

Row = tuple[str, EvalMetrics]
Column = tuple[str, str, str]  # (key, heading, format)


def render_table(
    rows: Sequence[tuple[str, Mapping[str, Any]]],
    columns: Sequence[Column],
    stream: TextIO,
    title: str,
    width: int = 160,
) -> None:
    """Print one row per method (its figures by key) under ``columns``; None prints as a dash."""
    table = Table(title=title, title_justify="left")
    table.add_column("method")
    for _, head, _ in columns:
        table.add_column(head, justify="right")
    for name, d in rows:
        table.add_row(name, *("–" if d[k] is None else f.format(d[k]) for k, _, f in columns))
    Console(file=stream, width=width).print(table)


def report_dict(rows: Sequence[Row], meta: dict[str, Any]) -> dict[str, Any]:
    """The JSON form: ``meta``, one entry per method, and the methods' table order."""
    return {
        **meta,
        "order": [name for name, _ in rows],
        "methods": {name: m.to_dict() for name, m in rows},
    }


def render(rows: Sequence[Row], stream: TextIO, title: str = "Scene flow") -> None:
    """Print the side-by-side table."""
    render_table([(name, m.to_dict()) for name, m in rows], COLUMNS, stream, title)


def markdown(rows: Sequence[Row], title: str = "Scene flow") -> str:
    """The table as GitHub Markdown."""
    lines = [
        f"### {title}",
        "",
        "| method | " + " | ".join(h for _, h, _ in COLUMNS) + " |",
        "| --- | " + " | ".join("---:" for _ in COLUMNS) + " |",
    ]
    for name, m in rows:
        d = m.to_dict()
        lines.append(f"| {name} | " + " | ".join(f.format(d[k]) for k, _, f in COLUMNS) + " |")
    return "\n".join(lines) + "\n"


def write_report(folder: Path, rows: Sequence[Row], meta: dict[str, Any]) -> list[Path]:
    """``eval.json`` and ``eval.md`` in ``folder``."""
    folder.mkdir(parents=True, exist_ok=True)
    js, md = folder / "eval.json", folder / "eval.md"
    write_text_atomic(js, json.dumps(report_dict(rows, meta), indent=2, sort_keys=True) + "\n")
    write_text_atomic(md, markdown(rows))
    return [js, md]
