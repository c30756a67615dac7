"""Open a Zenoh session from :class:`shared.config.ZenohSettings`.

The optional Zenoh JSON5 file (``config_file``) is loaded first, so it can carry what the
settings do not (TLS, user/password, ACL, tuning); the settings' mode, endpoints and scouting
switch are then written over it. With ``scouting`` off (the default) neither multicast nor
gossip scouting runs, so a process only joins the network it was pointed at, and a peer listens
only where it is told to (Zenoh's peer default is every interface).

Every session is bounded against hostile peers (:data:`BOUNDS`): how long and how many links may
sit in Zenoh's handshake before authentication, how many sessions a node keeps, and the largest
message it reassembles (Zenoh's own 1 GiB would let one peer make it buffer 1 GiB per channel),
and shared memory is off (a message passed in it skips that size bound).
A bound set in the settings wins; one left at its default yields to a value the file sets.

A :class:`zenoh.Session` is its own context manager (``with open_session(s) as session:``
closes it). Close every session you open: an open one keeps the interpreter from exiting.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping
from typing import Any, Final

import zenoh

from shared.config import ZenohSettings
from shared.transport.errors import TransportConfigError, TransportUnavailableError

_RUST_LOCATION = re.compile(r"\s+at /\S+\.rs:\d+\.?")

#: Zenoh's built-in config, to tell the values a file or the settings set from its defaults.
_BUILTIN: Final = zenoh.Config()

#: The endpoint parameter of a TLS listener's handshake timeout (zenoh-link-tls).
TLS_HANDSHAKE_TIMEOUT: Final = "tls_handshake_timeout_ms"

#: Zenoh config path of each bound, and the :class:`ZenohSettings` field that sets it.
BOUNDS: Final = {
    "transport/unicast/accept_timeout": "accept_timeout_ms",
    "transport/unicast/accept_pending": "accept_pending",
    "transport/unicast/max_sessions": "max_sessions",
    "transport/link/rx/max_message_size": "max_message_bytes",
    # A message in shared memory arrives as a reference, unbounded by max_message_size.
    "transport/shared_memory/enabled": "shared_memory",
}


def zenoh_message(err: BaseException) -> str:
    """A ZError's text without the Rust source location zenoh appends to it."""
    return _RUST_LOCATION.sub("", str(err)).strip()


def insert(config: zenoh.Config, key: str, value: Any) -> None:
    """Set one Zenoh config value (``key`` is a ``/`` path, ``value`` any JSON value)."""
    try:
        config.insert_json5(key, json.dumps(value))
    except zenoh.ZError as err:
        raise TransportConfigError(
            f"zenoh config {key}={json.dumps(value)}: {zenoh_message(err)}"
        ) from err


def build_config(
    settings: ZenohSettings,
    *,
    mode: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> zenoh.Config:
    """The Zenoh config for ``settings``.

    Args:
        settings: the ``zenoh`` settings section.
        mode: use this mode instead of ``settings.mode`` (the router always runs as "router").
        overrides: more values by config path, applied last, e.g.
            ``{"transport/auth/usrpwd/user": "veh-1"}``.
    """
    mode = mode or settings.mode
    if settings.config_file is not None:
        try:
            config = zenoh.Config.from_file(str(settings.config_file))
        except zenoh.ZError as err:
            raise TransportConfigError(
                f"zenoh config file {settings.config_file}: {zenoh_message(err)}"
            ) from err
    else:
        config = zenoh.Config()
    insert(config, "mode", mode)
    if settings.connect:
        insert(config, "connect/endpoints", list(settings.connect))
    if settings.listen:
        insert(config, "listen/endpoints", list(settings.listen))
    if not settings.scouting:
        insert(config, "scouting/multicast/enabled", False)
        insert(config, "scouting/gossip/enabled", False)
        if mode == "peer" and _is_zenoh_default(config, "listen/endpoints"):
            # Zenoh's peer default listens on every interface (tcp/[::]:0): reachable by anyone
            # who scans for it, past the router's TLS and ACL, and of no use without scouting.
            insert(config, "listen/endpoints", [])
    _insert_bounds(config, settings)
    for key, value in _credentials(settings).items():
        insert(config, key, value)
    for key, value in (overrides or {}).items():
        insert(config, key, value)
    _bound_tls_handshakes(config, settings.accept_timeout_ms)
    if mode == "client" and not settings.scouting and not _endpoints(config, "connect"):
        raise TransportConfigError(
            "a zenoh client with scouting off needs connect endpoints (zenoh.connect)"
        )
    return config


def _is_zenoh_default(config: zenoh.Config, key: str) -> bool:
    """Whether ``key`` still has Zenoh's built-in value (neither file nor settings set it)."""
    return config.get_json(key) == _BUILTIN.get_json(key)


def _insert_bounds(config: zenoh.Config, settings: ZenohSettings) -> None:
    """Write each bound unless the settings left it at its default and the file sets it."""
    for key, field in BOUNDS.items():
        if field in settings.model_fields_set or _is_zenoh_default(config, key):
            insert(config, key, getattr(settings, field))


def _bound_tls_handshakes(config: zenoh.Config, timeout_ms: int) -> None:
    """Give each TLS listener a handshake timeout unless its endpoint names one.

    The TLS handshake comes before Zenoh's own (which ``accept_timeout`` bounds) and has its
    own 10 s default, set per endpoint (``tls/host:port#tls_handshake_timeout_ms=N``).
    """
    listen = json.loads(config.get_json("listen/endpoints"))
    groups = listen if isinstance(listen, dict) else {"": listen}
    changed = False
    for mode, endpoints in groups.items():
        bounded = [_with_tls_timeout(str(e), timeout_ms) for e in endpoints or []]
        changed = changed or bounded != endpoints
        groups[mode] = bounded
    if changed:
        insert(config, "listen/endpoints", groups if isinstance(listen, dict) else groups[""])


def _with_tls_timeout(endpoint: str, timeout_ms: int) -> str:
    if not endpoint.startswith("tls/") or f"{TLS_HANDSHAKE_TIMEOUT}=" in endpoint:
        return endpoint
    separator = ";" if "#" in endpoint else "#"
    return f"{endpoint}{separator}{TLS_HANDSHAKE_TIMEOUT}={timeout_ms}"


def _credentials(settings: ZenohSettings) -> dict[str, Any]:
    """Config paths for the settings' user/password and TLS files (only those that are set)."""
    values: dict[str, Any] = {}
    if settings.user is not None:
        values["transport/auth/usrpwd/user"] = settings.user
    if settings.password is not None:
        values["transport/auth/usrpwd/password"] = settings.password.get_secret_value()
    if settings.tls_root_ca is not None:
        values["transport/link/tls/root_ca_certificate"] = str(settings.tls_root_ca)
    if settings.tls_client_cert is not None:
        values["transport/link/tls/connect_certificate"] = str(settings.tls_client_cert)
    if settings.tls_client_key is not None:
        values["transport/link/tls/connect_private_key"] = str(settings.tls_client_key)
    return values


def open_session(
    settings: ZenohSettings,
    *,
    mode: str | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> zenoh.Session:
    """Open a session, or raise TransportUnavailableError naming the endpoints it tried."""
    config = build_config(settings, mode=mode, overrides=overrides)
    try:
        return zenoh.open(config)
    except zenoh.ZError as err:
        mode = mode or settings.mode
        where = f"connect={_endpoints(config, 'connect')}"
        if mode != "client":
            where += f", listen={_endpoints(config, 'listen')}"
        raise TransportUnavailableError(
            f"cannot open a zenoh {mode} session ({where}): {zenoh_message(err)}"
        ) from err


def _endpoints(config: zenoh.Config, section: str) -> list[str] | dict[str, list[str]]:
    value = json.loads(config.get_json(f"{section}/endpoints"))
    return value if isinstance(value, list | dict) else []
