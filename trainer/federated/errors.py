"""Errors of the trainer's federated rounds."""

from __future__ import annotations

from shared.errors import ConfigError, InvalidInputError, NotFoundError, RefusedError, VISCError


class RoundRunError(VISCError):
    """Base class of the round runner's errors."""


class NoBaseModelError(RoundRunError, NotFoundError):
    """No promoted model to start a round on (publish one first)."""


class AggregationError(RoundRunError, InvalidInputError):
    """Nothing to aggregate, or updates that do not fit together."""


class RoundRulesError(RoundRunError, ConfigError):
    """Round rules out of range (a bad command line or configuration)."""


class RoundInProgressError(RoundRunError, RefusedError):
    """Another round of the same model is still running (one round per model at a time)."""
