"""The flow losses' error types."""

from __future__ import annotations

from shared.errors import ConfigError, InvalidInputError


class LossInputError(InvalidInputError):
    """Tensors of the wrong shape or type for a loss."""


class LossConfigError(ConfigError):
    """A loss configuration that cannot be used."""
