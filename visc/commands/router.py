"""``visc router``: run a Zenoh router until SIGINT or SIGTERM; ``visc router credentials``.

``visc router credentials --out DIR --vehicle ID ...`` writes what a fleet's router and clients
need (deploy/README.md): ``users.txt`` (one ``user:password`` per identity, new passwords from
:mod:`secrets`, the ones already in ``DIR/users.txt`` kept unless ``--rotate``), the per-vehicle
``access_control.json`` (:func:`shared.transport.acl.fleet_access_control`), ``router.json5``
(the shipped ``deploy/zenoh/router.json5`` with that section, the users file's and the TLS
files' paths put in, checked by Zenoh's own parser) and ``clients/ID.json5`` for every vehicle
and service identity (those of identities no longer listed are removed). Every file is written
atomically with mode 0600.
"""

from __future__ import annotations

import argparse
import json
import logging
import re
import secrets
import threading
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any, Final

import zenoh

from shared.cli import fail, settings_from_args
from shared.config import MiB
from shared.errors import InvalidInputError, NotFoundError
from shared.files import write_text_atomic
from shared.observability import configure_logging, event
from shared.signals import StopRequested, stop_signals
from shared.transport.acl import access_control_of, fleet_access_control
from shared.transport.keys import checked_id
from shared.transport.router import DEFAULT_LISTEN, Router, run_router

logger = logging.getLogger("visc.router")

ROUTER_TEMPLATE: Final = Path(__file__).resolve().parents[2] / "deploy" / "zenoh" / "router.json5"
DEFAULT_ENDPOINT: Final = "tls/router.fleet.example.com:7447"
DEFAULT_TLS_DIR: Final = Path("/etc/visc/zenoh/tls")
DEFAULT_USERS_PATH: Final = Path("/etc/visc/zenoh/users.txt")
MAX_LIST_BYTES: Final = 4 * MiB  # users and vehicles files: ~100 bytes a line, 40,000 lines
SECRET_MODE: Final = 0o600
# The router template's access_control section: from its opening line to the first line that
# closes a top-level member (two spaces of indent), as deploy/zenoh/router.json5 lays it out.
_ACL_SECTION: Final = re.compile(r"^  access_control: \{\n.*?^  \},\n", re.M | re.S)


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
    sub = parser.add_subparsers(dest="router_command", metavar="SUBCOMMAND")
    _register_credentials(sub)


def _register_credentials(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg,unused-ignore]
    cred = sub.add_parser(
        "credentials",
        help="write the router's users file, ACL and config, and every identity's client config",
        description=(__doc__ or "").split("\n\n", 1)[1],
    )
    cred.add_argument("--out", type=Path, required=True, metavar="DIR", help="output folder")
    cred.add_argument("--vehicle", action="append", default=[], metavar="ID", help="repeatable")
    cred.add_argument(
        "--vehicles-file", type=Path, metavar="FILE", help="vehicle ids, one a line (# comments)"
    )
    cred.add_argument("--ingest-user", action="append", metavar="USER", help="default: ingest")
    cred.add_argument("--trainer-user", action="append", metavar="USER", help="default: trainer")
    cred.add_argument(
        "--endpoint",
        action="append",
        metavar="ENDPOINT",
        help=f"router endpoint the clients connect to (repeatable; default {DEFAULT_ENDPOINT})",
    )
    cred.add_argument(
        "--tls-dir",
        type=Path,
        default=DEFAULT_TLS_DIR,
        help="where router.crt, router.key and ca.crt are on the router, and ca.crt on clients",
    )
    cred.add_argument(
        "--users-path", type=Path, default=DEFAULT_USERS_PATH, help="users.txt path on the router"
    )
    cred.add_argument(
        "--router-template", type=Path, default=ROUTER_TEMPLATE, help="router JSON5 to fill in"
    )
    cred.add_argument("--rotate", action="store_true", help="new passwords for every identity")
    cred.add_argument("--json", action="store_true", help="print what was written as JSON")
    cred.set_defaults(func=credentials_command)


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


def read_bounded(path: Path, what: str) -> str:
    """A small text file (users, vehicle ids), refused past :data:`MAX_LIST_BYTES`."""
    try:
        with path.open("rb") as f:
            data = f.read(MAX_LIST_BYTES + 1)
    except FileNotFoundError as err:
        raise NotFoundError(f"{what} {path} does not exist") from err
    except OSError as err:
        raise InvalidInputError(f"cannot read {what} {path}: {err.strerror}") from err
    if len(data) > MAX_LIST_BYTES:
        raise InvalidInputError(f"{what} {path} is over {MAX_LIST_BYTES} bytes")
    try:
        return data.decode()
    except UnicodeDecodeError as err:
        raise InvalidInputError(f"{what} {path} is not UTF-8") from err


def read_vehicle_ids(path: Path) -> list[str]:
    """The ids in a vehicles file: one a line, blank lines and ``#`` comments skipped."""
    lines = (
        line.split("#", 1)[0].strip() for line in read_bounded(path, "vehicles file").splitlines()
    )
    return [checked_id(line, "vehicle id") for line in lines if line]


def read_users(path: Path) -> dict[str, str]:
    """``user -> password`` from a Zenoh users file; empty when it does not exist."""
    if not path.exists():
        return {}
    users: dict[str, str] = {}
    for number, line in enumerate(read_bounded(path, "users file").splitlines(), 1):
        user, sep, password = line.partition(":")
        if not line.strip():
            continue
        if not sep or not password:
            raise InvalidInputError(f"users file {path}, line {number}: expected user:password")
        users[checked_id(user, "user name")] = password
    return users


def passwords(
    identities: Iterable[str], known: dict[str, str], *, rotate: bool = False
) -> dict[str, str]:
    """A password per identity: the known one unless ``rotate``, else a new random one."""
    return {
        who: known[who] if who in known and not rotate else secrets.token_urlsafe(32)
        for who in identities
    }


def client_config(user: str, password: str, endpoints: Sequence[str], ca: Path) -> dict[str, Any]:
    """The Zenoh client config of one identity (what deploy/zenoh/client.json5 annotates)."""
    return {
        "mode": "client",
        "connect": {"endpoints": list(endpoints)},
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {"tls": {"root_ca_certificate": str(ca)}},
            "auth": {"usrpwd": {"user": user, "password": password}},
        },
    }


def router_json5(template: str, access_control: dict[str, Any], paths: dict[str, Path]) -> str:
    """The router template with ``access_control`` and file ``paths`` (by key) put in.

    ``paths`` maps template keys (``dictionary_file``, ``listen_certificate``, ...) to the
    paths the router will find the files at. The result is parsed by Zenoh and must hold the
    generated section, so a template laid out differently fails here, not at the router.
    """
    block = json.dumps(access_control, indent=2).replace("\n", "\n  ")
    text, found = _ACL_SECTION.subn(lambda _m: f"  access_control: {block},\n", template, count=1)
    if not found:
        raise InvalidInputError(
            "router template has no access_control section laid out as deploy/zenoh/router.json5"
        )
    for key, path in paths.items():
        line = re.compile(rf'^([ \t]*{re.escape(key)}: )"[^"\n]*"', re.M)
        text, found = line.subn(rf"\g<1>{_quoted_for_sub(path)}", text, count=1)
        if not found:
            raise InvalidInputError(f"router template has no {key} line to fill in")
    try:
        parsed = access_control_of(zenoh.Config.from_json5(text))
    except zenoh.ZError as err:
        raise InvalidInputError(f"the filled-in router config does not parse: {err}") from err
    if parsed != access_control:
        raise InvalidInputError("the filled-in router config does not hold the generated ACL")
    return text


def _quoted_for_sub(path: Path) -> str:
    """``path`` as a JSON string, escaped for use in a regex replacement."""
    return json.dumps(str(path)).replace("\\", "\\\\")


def credentials_command(args: argparse.Namespace) -> int:
    """Write users.txt, access_control.json, router.json5 and clients/*.json5 under ``--out``."""
    vehicles = [checked_id(v, "vehicle id") for v in args.vehicle]
    if args.vehicles_file is not None:
        vehicles += read_vehicle_ids(args.vehicles_file)
    ingest_users = args.ingest_user or ["ingest"]
    trainer_users = args.trainer_user or ["trainer"]
    identities = list(dict.fromkeys([*vehicles, *ingest_users, *trainer_users]))
    if len(identities) != len(vehicles) + len(ingest_users) + len(trainer_users):
        raise fail("an identity is named twice (vehicle ids and service users must differ)")
    acl = fleet_access_control(vehicles, ingest_users=ingest_users, trainer_users=trainer_users)
    out: Path = args.out
    users = passwords(identities, read_users(out / "users.txt"), rotate=args.rotate)
    tls: Path = args.tls_dir
    paths = {
        "dictionary_file": args.users_path,
        "listen_certificate": tls / "router.crt",
        "listen_private_key": tls / "router.key",
        "root_ca_certificate": tls / "ca.crt",
    }
    router = router_json5(read_bounded(args.router_template, "router template"), acl, paths)
    endpoints = args.endpoint or [DEFAULT_ENDPOINT]
    (out / "clients").mkdir(parents=True, exist_ok=True, mode=0o700)
    written = [
        write_text_atomic(
            out / "users.txt", "".join(f"{u}:{p}\n" for u, p in users.items()), mode=SECRET_MODE
        ),
        write_text_atomic(
            out / "access_control.json", json.dumps(acl, indent=2) + "\n", mode=SECRET_MODE
        ),
        write_text_atomic(out / "router.json5", router, mode=SECRET_MODE),
    ]
    for who, password in users.items():
        config = json.dumps(client_config(who, password, endpoints, tls / "ca.crt"), indent=2)
        header = f"// Zenoh client config of {who!r}, from `visc router credentials` (mode 0600)\n"
        written.append(
            write_text_atomic(
                out / "clients" / f"{who}.json5", header + config + "\n", mode=SECRET_MODE
            )
        )
    removed = [p for p in sorted((out / "clients").glob("*.json5")) if p.stem not in users]
    for path in removed:  # a retired identity's config: its password is no longer valid
        path.unlink()
    summary = {
        "vehicles": vehicles,
        "identities": identities,
        "files": [str(p) for p in written],
        "removed": [str(p) for p in removed],
    }
    print(json.dumps(summary, indent=2) if args.json else "\n".join(summary["files"]))
    return 0
