"""Errors of the realism comparison, each under the right :mod:`shared.errors` class."""

from __future__ import annotations

from shared.errors import InvalidInputError, NotFoundError


class RealismInputError(InvalidInputError):
    """A radar frame file that cannot be read, or is over the size limits (exit code 3)."""


class RealismNotFoundError(NotFoundError):
    """A folder without radar frames of the expected kind (exit code 4)."""
