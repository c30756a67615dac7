"""``visc status``: vehicles, logs, jobs by state and models, from the catalog."""

from __future__ import annotations

import argparse
import json
import sys
from typing import TextIO

from rich.console import Console
from rich.table import Table

from shared.catalog import CatalogSummary, open_catalog
from shared.cli import settings_from_args


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``visc status``."""
    parser = subparsers.add_parser("status", help="show vehicles, logs, jobs and models")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the catalog summary (a CatalogUnavailableError becomes exit code 5 in ``main``)."""
    settings = settings_from_args(args)
    with open_catalog(settings.catalog) as catalog:
        summary = catalog.summary()
    if args.json:
        print(json.dumps(summary.to_dict(), indent=2, sort_keys=True))
    else:
        render(summary, sys.stdout)
    return 0


def render(summary: CatalogSummary, stream: TextIO) -> None:
    """Write the summary as tables: counts by state, then the promoted model of each name."""
    console = Console(file=stream, width=max(80, Console(file=stream).width))
    console.print(
        f"catalog: {summary.backend} {summary.url}", markup=False, highlight=False, soft_wrap=True
    )

    counts = Table(title="Catalog", title_justify="left")
    counts.add_column("records")
    counts.add_column("state")
    counts.add_column("count", justify="right")
    counts.add_row("vehicles", "enabled", str(summary.vehicles - summary.vehicles_disabled))
    counts.add_row("", "disabled", str(summary.vehicles_disabled))
    sections = (
        ("logs", summary.logs),
        ("label jobs", summary.jobs),
        ("models", summary.models),
        ("federated rounds", summary.rounds),
    )
    for name, by_state in sections:
        counts.add_section()
        for i, (state, count) in enumerate(by_state.items()):
            counts.add_row(name if i == 0 else "", state, str(count))
    counts.add_section()
    counts.add_row("label sets", "", str(summary.labels))
    console.print(counts)

    models = Table(title="Promoted models", title_justify="left")
    models.add_column("model")
    models.add_column("version")
    for name, version in sorted(summary.latest_promoted.items()):
        models.add_row(name, version)
    if not summary.latest_promoted:
        models.add_row("(none)", "")
    console.print(models)
