"""Errors of the log I/O package.

Every message names the file (and, where it applies, the topic and log time) so a failure seen in
the fleet can be traced to its bytes; the underlying cause is chained.
"""

from __future__ import annotations

from shared.errors import InvalidInputError, NotFoundError


class LogError(InvalidInputError):
    """A log that cannot be written or read as it is: bad magic, malformed record, bad values."""


class LogNotFoundError(NotFoundError):
    """The log file to read does not exist."""


class DecompressionLimitError(LogError):
    """A log that would take more to read than the bounds allow: a chunk that claims or inflates
    to more than :class:`~shared.logs.limits.DecompressionLimits` accept (a decompression bomb),
    chunks past the log's total, or a record too large to read into memory."""
