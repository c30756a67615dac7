"""One HTTP endpoint per service: ``/healthz``, ``/readyz`` and ``/metrics``; 404 elsewhere.

``GET /healthz`` answers 200 ``ok`` while the process serves HTTP at all (liveness).
``GET /readyz`` runs the service's readiness checks: 200 with ``{"ready": true, ...}`` when all
pass, else 503 with each failed check's short reason (``{"ready": false, "failed": {...}}``).
``GET /metrics`` is the Prometheus text of the service's own registry. ``HEAD`` answers as
``GET`` without a body; other methods get 501 (http.server's answer).

A check is a callable that returns when its part works and raises when it does not (its message,
cut to :data:`MAX_REASON_CHARS`, is the reason). :func:`catalog_check` and :func:`store_check`
are the checks every service shares.
"""

from __future__ import annotations

import argparse
import json
import threading
from collections.abc import Callable, Mapping
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import TYPE_CHECKING, Any, Final

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, generate_latest

from shared.errors import UnavailableError

if TYPE_CHECKING:
    from shared.catalog import Catalog
    from shared.store import ObjectStore

Check = Callable[[], None]
"""Returns when the part it checks works; raises (any exception) when it does not."""

MAX_REASON_CHARS: Final = 200
REQUEST_TIMEOUT_S: Final = 10.0
"""A client that sends no complete request line and headers in this long is dropped."""


class HealthServer:
    """Serves a registry's metrics and a set of readiness checks on one port."""

    def __init__(
        self, registry: CollectorRegistry, checks: Mapping[str, Check] | None = None
    ) -> None:
        self.registry = registry
        self.checks: dict[str, Check] = dict(checks or {})
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    def add_check(self, name: str, check: Check) -> None:
        """Add (or replace) the readiness check ``name``, e.g. once a session is open."""
        self.checks = {**self.checks, name: check}  # a new dict: readiness may be iterating

    def readiness(self) -> tuple[bool, dict[str, Any]]:
        """Run every check; whether all passed, and the JSON document ``/readyz`` answers."""
        failed: dict[str, str] = {}
        checks = self.checks
        for name, check in checks.items():
            try:
                check()
            except Exception as err:  # any failure of a part means "not ready", with its reason
                reason = str(err).strip().splitlines()[0] if str(err).strip() else ""
                failed[name] = (reason or type(err).__name__)[:MAX_REASON_CHARS]
        doc: dict[str, Any] = {"ready": not failed, "checks": sorted(checks)}
        if failed:
            doc["failed"] = failed
        return not failed, doc

    def serve(self, port: int, host: str = "127.0.0.1") -> int:
        """Listen on ``host:port`` (0 = a free port) in a daemon thread; the port bound.

        Raises:
            UnavailableError: the address cannot be bound (exit code 5).
        """
        handler = type("BoundHandler", (_Handler,), {"endpoint": self})
        try:
            server = ThreadingHTTPServer((host, port), handler)
        except OSError as err:  # in use, or an address this host does not have
            raise UnavailableError(
                f"cannot serve health and metrics on {host}:{port}: {err.strerror or err}"
            ) from err
        server.daemon_threads = True
        self._server = server
        self._thread = threading.Thread(
            target=server.serve_forever, name=f"health-{server.server_port}", daemon=True
        )
        self._thread.start()
        return int(server.server_port)

    def close(self) -> None:
        """Stop listening (requests in progress finish in their own threads)."""
        server, self._server = self._server, None
        if server is not None:
            server.shutdown()
            server.server_close()
        if self._thread is not None:
            self._thread.join()
            self._thread = None

    def __enter__(self) -> HealthServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Handler(BaseHTTPRequestHandler):
    endpoint: HealthServer
    timeout = REQUEST_TIMEOUT_S
    server_version = "visc-health"

    def do_GET(self) -> None:
        self._answer(body=True)

    def do_HEAD(self) -> None:
        self._answer(body=False)

    def _answer(self, body: bool) -> None:
        path = self.path.partition("?")[0]
        if path == "/healthz":
            status, kind, data = 200, "text/plain; charset=utf-8", b"ok\n"
        elif path == "/readyz":
            ready, doc = self.endpoint.readiness()
            status, kind = (200 if ready else 503), "application/json"
            data = json.dumps(doc, sort_keys=True).encode() + b"\n"
        elif path == "/metrics":
            status, kind, data = 200, CONTENT_TYPE_LATEST, generate_latest(self.endpoint.registry)
        else:
            status, kind, data = 404, "text/plain; charset=utf-8", b"not found\n"
        self.send_response(status)
        self.send_header("Content-Type", kind)
        self.send_header("Content-Length", str(len(data)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        if body:
            self.wfile.write(data)

    def log_message(self, format: str, *args: Any) -> None:
        """Quiet: probes every few seconds would flood the service's event log."""


def catalog_check(catalog: Catalog) -> Check:
    """Check that ``catalog`` answers a read (and, for SQLite, that its file is still there)."""

    def check() -> None:
        catalog.ping()

    return check


def store_check(store: ObjectStore) -> Check:
    """Check that ``store`` is usable (its root is writable, or its bucket answers)."""
    return store.check


def session_check(session: Any) -> Check:
    """Check that a Zenoh ``session`` is still open."""

    def check() -> None:
        if session.is_closed():
            raise ConnectionError("the Zenoh session is closed")

    return check


def port_number(text: str) -> int:
    """An argparse ``type``: a TCP port, 0 (any free port) to 65535."""
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a port number: {text!r}") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"a port is 0 to 65535, not {port}")
    return port
