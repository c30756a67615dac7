"""The ``visc`` command.

Subcommands come from the ``visc.commands`` entry points in ``pyproject.toml`` (one table lists
them all); each names a module with ``register(subparsers)``, which adds its parsers and sets
``func(args) -> int`` (the contract is :mod:`shared.cli`). Only the named subcommand's module is
imported, so ``visc ingest`` never loads torch.
"""

from __future__ import annotations

import argparse
import sys
import traceback
from collections.abc import Sequence
from pathlib import Path

from shared import __version__
from shared.cli import ENTRY_POINT_GROUP
from shared.errors import VISCError
from visc.commands.groups import add_entry_commands


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The top-level parser.

    With ``argv`` naming a subcommand, only that subcommand's module is imported, so starting
    ``visc ingest`` never loads the trainer's torch; with ``argv`` naming none (``visc --help``)
    the subcommands are listed without importing any; with no ``argv`` every module is imported.
    """
    parser = argparse.ArgumentParser(
        prog="visc",
        description="VISC Fleet: radar scene flow from crowdsourced camera + IMU + 4D-radar logs.",
    )
    parser.add_argument("--version", action="version", version=f"visc {__version__}")
    parser.add_argument("--config", type=Path, help="TOML or YAML settings file (or VISC_CONFIG)")
    parser.add_argument("--data-dir", type=Path, help="where embedded state lives (VISC_DATA_DIR)")
    parser.add_argument("--log-level", choices=["debug", "info", "warning", "error"])
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    add_entry_commands(subparsers, ENTRY_POINT_GROUP, argv)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``visc``; a VISCError becomes one line on stderr and its exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except VISCError as err:
        print(f"visc {args.command}: error: {err}", file=sys.stderr)
        return err.exit_code
    except KeyboardInterrupt:
        print(f"visc {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception:  # a bug: show everything
        traceback.print_exc()
        return 1


if __name__ == "__main__":
    sys.exit(main())
