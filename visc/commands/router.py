"""``visc router``: run a Zenoh router until SIGINT or SIGTERM."""

from __future__ import annotations

import argparse
import logging
import threading
from pathlib import Path

from shared.cli import settings_from_args
from shared.observability import configure_logging, event
from shared.signals import StopRequested, stop_signals
from shared.transport.router import DEFAULT_LISTEN, Router, run_router

logger = logging.getLogger("visc.router")


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    """Add ``visc router``."""
    parser = subparsers.add_parser(
        "router",
        help="run a Zenoh router",
        description=(
            f"Run a Zenoh router (default listen {DEFAULT_LISTEN}) until SIGINT or SIGTERM. "
            "TLS, authentication and access control come from a Zenoh JSON5 file "
            "(--zenoh-config or the zenoh.config_file setting; see deploy/zenoh/)."
        ),
    )
    parser.add_argument(
        "--listen",
        action="append",
        metavar="ENDPOINT",
        help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable; overrides zenoh.listen)",
    )
    parser.add_argument(
        "--connect",
        action="append",
        metavar="ENDPOINT",
        help="another router to join, making a mesh (repeatable; overrides zenoh.connect)",
    )
    parser.add_argument("--zenoh-config", type=Path, metavar="JSON5", help="Zenoh config file")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Start the router, log ``router_started``, route until a stop signal."""
    settings = settings_from_args(args)
    configure_logging(settings.log_level, settings.log_format)
    zenoh_settings = settings.zenoh.model_copy()
    if args.listen:
        zenoh_settings.listen = list(args.listen)
    if args.connect:
        zenoh_settings.connect = list(args.connect)
    if args.zenoh_config is not None:
        zenoh_settings.config_file = args.zenoh_config

    try:
        with stop_signals(ignore_repeats=False):  # a repeat just raises again
            run_router(
                zenoh_settings,
                threading.Event(),  # never set: a signal ends the wait by raising StopRequested
                on_ready=_started,
            )
    except StopRequested as stop:
        event(logger, "router_stopped", signal=stop.signal_name)
    return 0


def _started(router: Router) -> None:
    """Warn when the open-file limit cannot cover the bounds, then log ``router_started``."""
    if router.open_files < router.open_files_wanted:
        event(
            logger,
            "router_open_files_low",
            level=logging.WARNING,
            open_files=router.open_files,
            wanted=router.open_files_wanted,
            hint="raise the hard limit (ulimit -Hn, systemd LimitNOFILE) or lower "
            "zenoh.accept_pending / zenoh.max_sessions; at the limit new connections fail",
        )
    event(
        logger, "router_started", endpoints=",".join(router.endpoints), open_files=router.open_files
    )
