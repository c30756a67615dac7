"""The real-radar package's error types."""

from __future__ import annotations

from shared.errors import InvalidInputError, NotFoundError


class RealPairError(InvalidInputError):
    """A real-radar pair file that cannot be used (its path is in the message)."""


class RealPairNotFoundError(NotFoundError):
    """No pair file where pair files were asked for."""
