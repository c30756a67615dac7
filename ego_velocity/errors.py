"""Errors of the radar helpers."""

from __future__ import annotations

from shared.errors import InvalidInputError


class RadarInputError(InvalidInputError):
    """Radar points that cannot be used (wrong shape, no finite points)."""
