"""Errors of the feature-tracking front end."""

from __future__ import annotations

from shared.errors import InvalidInputError


class FrontendInputError(InvalidInputError):
    """Images the tracker cannot use (wrong size or type, undecodable)."""
