"""Errors of the two-stage fusion."""

from __future__ import annotations

from shared.errors import InvalidInputError


class FusionInputError(InvalidInputError):
    """Inputs of mismatched lengths or times, or too short to fuse."""
