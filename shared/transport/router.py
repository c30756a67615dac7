"""A Zenoh router run from Python (DESIGN §6: embedded on one machine, a mesh in a fleet).

The router is an ordinary Zenoh session in mode ``router``: it listens on the settings' endpoints
(default ``tcp/127.0.0.1:7447``, loopback only, so nothing outside the machine joins by
accident), connects to other routers in ``connect`` (a mesh), and takes TLS, authentication and
access control from the Zenoh JSON5 file in ``config_file`` (see ``deploy/zenoh/``).

Its bounds (``shared.transport.session.BOUNDS``) keep a flood of connections that never
authenticate from locking vehicles out: up to ``accept_pending`` links may sit in the handshake
at once, each for ``accept_timeout_ms`` at most. Each link is a file descriptor, so opening the
router also raises this process's soft open-file limit (towards the hard limit) to cover them
and every session: at a common soft limit of 1024, a thousand idle connections would exhaust it,
and the router could then accept nobody.
"""

from __future__ import annotations

import json
import resource
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Final, Self

import zenoh

from shared.config import ZenohSettings
from shared.signals import wait_in_main_thread
from shared.transport.errors import TransportUnavailableError
from shared.transport.session import build_config, insert, zenoh_message

DEFAULT_LISTEN: Final = "tcp/127.0.0.1:7447"

#: Descriptors a router process needs beyond one per link (its own files, the embedding
#: service's catalog, store and staging files).
OPEN_FILES_MARGIN: Final = 256


@dataclass
class Router:
    """A running router: its session, the endpoints it listens on, and its open-file limit.

    ``open_files`` is the process's soft descriptor limit once the router is open;
    ``open_files_wanted`` is what its bounds may need (pending links + sessions + a margin).
    """

    session: zenoh.Session
    endpoints: list[str]
    open_files: int = 0
    open_files_wanted: int = 0

    def close(self) -> None:
        """Stop routing and close every link."""
        self.session.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()


def router_config(
    settings: ZenohSettings, overrides: Mapping[str, Any] | None = None
) -> tuple[zenoh.Config, list[str]]:
    """The router's Zenoh config and its listen endpoints.

    Endpoints come from ``settings.listen``, else from the config file, else
    :data:`DEFAULT_LISTEN` (Zenoh's own default would listen on every interface).
    """
    config = build_config(settings, mode="router", overrides=overrides)
    listen = config.get_json("listen/endpoints")
    if not settings.listen and listen == zenoh.Config().get_json("listen/endpoints"):
        insert(config, "listen/endpoints", [DEFAULT_LISTEN])
        listen = config.get_json("listen/endpoints")
    endpoints = json.loads(listen)
    if isinstance(endpoints, dict):  # per-mode form: {"router": [...], "peer": [...]}
        endpoints = endpoints.get("router", [])
    return config, [str(e) for e in endpoints]


def open_router(settings: ZenohSettings, overrides: Mapping[str, Any] | None = None) -> Router:
    """Start a router, or raise TransportUnavailableError (e.g. the port is taken).

    ``overrides`` are Zenoh config values by path, applied last (see ``build_config``).
    """
    config, endpoints = router_config(settings, overrides)
    wanted = open_files_wanted(config)
    limit = raise_open_files(wanted)
    try:
        session = zenoh.open(config)
    except zenoh.ZError as err:
        raise TransportUnavailableError(
            f"cannot start a zenoh router listening on {endpoints}: {zenoh_message(err)}"
        ) from err
    return Router(session, endpoints, open_files=limit, open_files_wanted=wanted)


def open_files_wanted(config: zenoh.Config) -> int:
    """Descriptors a router with ``config`` may hold: one per pending link and per session."""
    pending = int(json.loads(config.get_json("transport/unicast/accept_pending")))
    sessions = int(json.loads(config.get_json("transport/unicast/max_sessions")))
    links = int(json.loads(config.get_json("transport/unicast/max_links")))
    return pending + sessions * links + OPEN_FILES_MARGIN


def raise_open_files(wanted: int) -> int:
    """Raise the soft RLIMIT_NOFILE to ``wanted`` (at most the hard limit, never lower it).

    Returns the soft limit afterwards (``wanted`` when it is unlimited), below ``wanted`` only
    when the hard limit is.
    """
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY or soft >= wanted:
        return wanted if soft == resource.RLIM_INFINITY else soft
    target = wanted if hard == resource.RLIM_INFINITY else min(wanted, hard)
    if target > soft:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (target, hard))
        except (ValueError, OSError):
            return soft
        return target
    return soft


def run_router(
    settings: ZenohSettings,
    stop_event: threading.Event,
    on_ready: Callable[[Router], None] | None = None,
) -> None:
    """Route until ``stop_event`` is set; ``on_ready(router)`` is called once it listens."""
    with open_router(settings) as router:
        if on_ready is not None:
            on_ready(router)
        wait_in_main_thread(stop_event)
