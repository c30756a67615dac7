"""Errors of the Zenoh transport: unreachable network, no reply, malformed keys, remote errors.

A :class:`RemoteError` is what a queryable replied with ``reply_err``; its subclass follows the
remote's error code, so ``visc`` exits with the same code the server would have
(``refused`` → 6, ``invalid`` → 3, ...), and only ``unavailable`` is worth retrying.
"""

from __future__ import annotations

from typing import Final

from shared.errors import (
    ConfigError,
    GateError,
    InvalidInputError,
    NotFoundError,
    RefusedError,
    UnavailableError,
    VISCError,
)


class TransportError(UnavailableError):
    """The Zenoh network failed to carry a message."""


class TransportUnavailableError(TransportError):
    """A session could not be opened, or a client could not reach any router."""


class RequestTimeoutError(TransportError):
    """A request got no reply: nothing answered before the timeout, or nothing matched its key."""


class TransportConfigError(ConfigError):
    """A Zenoh configuration value or file that Zenoh refuses."""


class KeySpaceError(InvalidInputError):
    """A key that is not in the VISC key space."""


class RemoteError(VISCError):
    """An error a queryable replied with.

    Attributes:
        code: the remote's error code (see :data:`ERROR_CODES`).
        message: the remote's message.
        key: the key the request was sent to.
        retryable: the remote's word on whether the same request may succeed later (the
            ingest says so in every error reply); None when it did not say.
    """

    def __init__(self, code: str, message: str, key: str, retryable: bool | None = None) -> None:
        super().__init__(f"{key}: remote error [{code}] {message}")
        self.code = code
        self.message = message
        self.key = key
        self.retryable = retryable


class RemoteInvalidError(RemoteError, InvalidInputError):
    """The remote refused the request's content as invalid."""


class RemoteNotFoundError(RemoteError, NotFoundError):
    """The remote does not have what was asked for."""


class RemoteUnavailableError(RemoteError, UnavailableError):
    """The remote is up but a backend it needs is not; worth retrying."""


class RemoteRefusedError(RemoteError, RefusedError):
    """The remote refused the request (authentication, authorisation, replay)."""


class RemoteGateError(RemoteError, GateError):
    """A quality or validation gate failed on the remote."""


#: Error codes on the wire, and the local error class each one becomes.
ERROR_CODES: Final[dict[str, type[RemoteError]]] = {
    "invalid": RemoteInvalidError,
    "not_found": RemoteNotFoundError,
    "unavailable": RemoteUnavailableError,
    "refused": RemoteRefusedError,
    "gate": RemoteGateError,
    "config": RemoteError,
    "internal": RemoteError,
    "error": RemoteError,
}


def remote_error(code: str, message: str, key: str, retryable: bool | None = None) -> RemoteError:
    """The :class:`RemoteError` subclass for ``code`` (unknown codes give the base class)."""
    return ERROR_CODES.get(code, RemoteError)(code, message, key, retryable)


def error_code(err: BaseException) -> str:
    """The wire code for an exception raised by a request handler."""
    if isinstance(err, RemoteError):
        return err.code  # a handler that forwards another service's error keeps its code
    for cls, code in (
        (InvalidInputError, "invalid"),
        (NotFoundError, "not_found"),
        (UnavailableError, "unavailable"),
        (RefusedError, "refused"),
        (GateError, "gate"),
        (ConfigError, "config"),
        (VISCError, "error"),
    ):
        if isinstance(err, cls):
            return code
    return "internal"
