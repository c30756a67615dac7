"""The subcommand contract every service's ``visc`` commands use.

A service's command module exposes ``register(subparsers)`` and is named in ``pyproject.toml``'s
``visc.commands`` entry points (:data:`ENTRY_POINT_GROUP`); its commands parse the settings once
with :func:`settings_from_args` and raise :func:`fail` for a bad command line. The ``visc`` entry
that loads them (``main``, ``build_parser``) is the application's, in :mod:`visc.cli`.
"""

from __future__ import annotations

import argparse
from typing import Any, TypeVar, overload

from shared.config import Settings, load_settings
from shared.errors import ConfigError

ENTRY_POINT_GROUP = "visc.commands"
S = TypeVar("S", bound=Settings)


@overload
def settings_from_args(args: argparse.Namespace, cls: None = None) -> Settings: ...
@overload
def settings_from_args(args: argparse.Namespace, cls: type[S]) -> S: ...
def settings_from_args(args: argparse.Namespace, cls: type[Settings] | None = None) -> Settings:
    """Parse the settings once, from ``--config``, the environment and the global flags."""
    overrides: dict[str, Any] = {}
    if getattr(args, "data_dir", None) is not None:
        overrides["data_dir"] = args.data_dir
    if getattr(args, "log_level", None) is not None:
        overrides["log_level"] = args.log_level
    return load_settings(cls or Settings, getattr(args, "config", None), overrides)


def fail(message: str) -> ConfigError:
    """A command-line error to raise from a subcommand (exit code 2)."""
    return ConfigError(message)
