"""Errors of the fleet trainer (``visc train fleet``)."""

from __future__ import annotations

from shared.errors import ConfigError, InvalidInputError, VISCError


class FleetError(VISCError):
    """Base class of the fleet trainer's errors."""


class FleetSettingsError(FleetError, ConfigError):
    """Fleet settings out of range, or a cache that cannot hold one round's data."""


class CacheIntegrityError(FleetError, InvalidInputError):
    """A stored object is not the sha256 the catalog (or the store) holds for it."""
