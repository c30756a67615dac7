"""Errors of supervision extraction."""

from __future__ import annotations

from shared.errors import InvalidInputError


class SupervisionError(InvalidInputError):
    """A log or trajectory that cannot be turned into labels (the path is in the message)."""


class NoRadarError(SupervisionError):
    """The log has fewer than two radar frames, so there is no pair to label."""
