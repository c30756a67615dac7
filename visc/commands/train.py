"""``visc train WHAT``: the training commands of every package, under one word.

What can be trained comes from the ``visc.train`` entry points in ``pyproject.toml`` (the
trainer registers ``flow``, the labeler its ``odometer``); each names a module with
``register(subparsers)`` that adds its parser and sets ``func(args) -> int``. So ``shared``
imports neither package, and neither imports the other.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence

from visc.commands.groups import add_group

ENTRY_POINT_GROUP = "visc.train"


def register(
    subparsers: argparse._SubParsersAction,  # type: ignore[type-arg,unused-ignore]
    argv: Sequence[str] | None = None,
) -> None:
    """Add ``visc train`` and its registered subcommands (``argv``: the tokens after the word)."""
    add_group(subparsers, "train", "train a model", ENTRY_POINT_GROUP, argv)
