"""Idle TCP connections to a router, as a flood before authentication looks on the wire.

Each connection is a plain socket that connects and then says nothing, so the router holds it in
Zenoh's handshake until ``accept_timeout`` ends it. :meth:`Flood.refill` replaces the ones the
router closed, so a test can have the full count open at the moment it matters.
"""

from __future__ import annotations

import contextlib
import resource
import select
import socket
import ssl
from typing import Self

from tests.system_parts import part_missing

CONNECT_TIMEOUT_S = 5.0

#: A vehicle session that must be admitted while the whole flood is held: it gives up opening
#: after 3 s, before the router's accept_timeout (5 s) could close any of the idle links and so
#: make room. Pass it as ``open_session(..., overrides=ADMITTED_WITHIN_MS)``.
ADMITTED_WITHIN_MS = {"transport/unicast/open_timeout": 3000}


def port_of(endpoint: str) -> int:
    """The port of a ``tcp/host:port`` endpoint."""
    return int(endpoint.rsplit(":", 1)[1].split("#", 1)[0])


def ensure_open_files(wanted: int) -> None:
    """Raise this process's soft descriptor limit to ``wanted``, or skip (fail under CI)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if soft == resource.RLIM_INFINITY or soft >= wanted:
        return
    if hard != resource.RLIM_INFINITY and hard < wanted:
        part_missing(f"the flood needs {wanted} open files; the hard limit is {hard}")
    resource.setrlimit(resource.RLIMIT_NOFILE, (wanted, hard))


class Flood:
    """``count`` idle connections to ``127.0.0.1:port``; ``with`` closes them all.

    ``tls``: finish a TLS handshake on each first (checked against that context, as
    ``localhost``), so each one waits in Zenoh's own handshake rather than in TLS's.
    """

    def __init__(self, port: int, count: int, tls: ssl.SSLContext | None = None) -> None:
        self.port = port
        self.count = count
        self.tls = tls
        self.sockets: list[socket.socket] = []

    def __enter__(self) -> Self:
        try:
            for _ in range(self.count):
                self.sockets.append(self._connect())
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, *_exc: object) -> None:
        self.close()

    def _connect(self) -> socket.socket:
        sock = socket.create_connection(("127.0.0.1", self.port), timeout=CONNECT_TIMEOUT_S)
        if self.tls is None:
            return sock
        try:
            return self.tls.wrap_socket(sock, server_hostname="localhost")
        except BaseException:
            sock.close()
            raise

    def closed_by_peer(self) -> list[int]:
        """Indexes of the connections the router has closed (readable with nothing to read)."""
        poller = select.poll()  # select() cannot watch descriptors above 1023
        by_fd = {sock.fileno(): i for i, sock in enumerate(self.sockets)}
        for fd in by_fd:
            poller.register(fd, select.POLLIN | select.POLLHUP | select.POLLERR)
        closed = []
        for fd, _events in poller.poll(0):
            sock = self.sockets[by_fd[fd]]
            try:
                sock.setblocking(False)
                ended = _peek(sock) == b""
            except (BlockingIOError, ssl.SSLWantReadError):
                ended = False
            except OSError:
                ended = True
            finally:
                sock.settimeout(CONNECT_TIMEOUT_S)
            if ended:
                closed.append(by_fd[fd])
        return closed

    def refill(self) -> int:
        """Reopen every connection the router closed; return how many were reopened."""
        closed = self.closed_by_peer()
        for i in closed:
            self.sockets[i].close()
            self.sockets[i] = self._connect()
        return len(closed)

    def close(self) -> None:
        for sock in self.sockets:
            with contextlib.suppress(OSError):
                sock.close()
        self.sockets.clear()


def _peek(sock: socket.socket) -> bytes:
    if isinstance(sock, ssl.SSLSocket):
        return sock.recv(1)  # a TLS socket cannot peek; the router sends nothing before auth
    return sock.recv(1, socket.MSG_PEEK)
