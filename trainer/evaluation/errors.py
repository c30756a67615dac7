"""The evaluation package's error types."""

from __future__ import annotations

from shared.errors import InvalidInputError


class FigureError(InvalidInputError):
    """A figure that cannot be drawn or written (the path is in the message)."""
