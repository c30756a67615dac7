"""The root of every error the project raises on purpose, and the CLI's exit codes.

Library code raises a subclass of :class:`VISCError` with the offending path, URL or id in the
message and the cause chained; the ``visc`` command turns it into one line on stderr and the
exit code of its class. Exit codes (documented in README.md):

====  ==============================================================
0     success
1     unexpected internal error (a bug: the traceback is printed)
2     bad command line or configuration
3     bad input data (invalid id, malformed log, wrong hash, NaNs)
4     a thing that should exist does not (object, log, model, job)
5     a backend is unreachable or busy (database, object store, Zenoh; an ingest staging quota)
6     refused: authentication, authorisation, replay
7     a quality gate failed (model not promoted, validation failed)
====  ==============================================================
"""

from __future__ import annotations


class VISCError(Exception):
    """Base class of the project's errors."""

    exit_code: int = 1


class ConfigError(VISCError):
    """Invalid settings or command line."""

    exit_code = 2


class InvalidInputError(VISCError):
    """Input data that cannot be accepted as it is."""

    exit_code = 3


class NotFoundError(VISCError):
    """A named thing does not exist."""

    exit_code = 4


class UnavailableError(VISCError):
    """A backend service cannot be reached."""

    exit_code = 5


class RefusedError(VISCError):
    """A request was understood and refused."""

    exit_code = 6


class GateError(VISCError):
    """A quality or validation gate failed."""

    exit_code = 7
