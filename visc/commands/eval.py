"""``visc eval WHAT``: the evaluation commands of every package, under one word.

Subcommands come from the ``visc.eval`` entry points (the trainer registers ``flow``; the
labeler may add ``odometry`` and ``labels``), as for :mod:`visc.commands.train`.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from visc.commands.groups import add_group

ENTRY_POINT_GROUP = "visc.eval"


def register(
    subparsers: argparse._SubParsersAction,  # type: ignore[type-arg,unused-ignore]
    argv: Sequence[str] | None = None,
) -> None:
    """Add ``visc eval`` and its registered subcommands (``argv``: the tokens after the word)."""
    add_group(subparsers, "eval", "evaluate a model or labels", ENTRY_POINT_GROUP, argv)
