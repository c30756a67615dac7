"""The radar model package's error types."""

from __future__ import annotations

from shared.errors import ConfigError, InvalidInputError


class ModelConfigError(ConfigError):
    """A model configuration (or a checkpoint manifest's copy of one) that cannot be used."""


class ModelInputError(InvalidInputError):
    """Point clouds or masks of the wrong shape or type for the model."""
