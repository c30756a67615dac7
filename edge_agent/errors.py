"""Errors of the edge agent, each under the right :mod:`shared.errors` class."""

from __future__ import annotations

from shared.errors import ConfigError, InvalidInputError, NotFoundError, VISCError


class EdgeError(VISCError):
    """Base of the edge agent's errors."""


class SpoolError(EdgeError):
    """The spool's files cannot be read or written as expected."""


class SpoolStateError(SpoolError, InvalidInputError):
    """A state sidecar is not valid (its path is in the message)."""


class LogUnreadableError(SpoolError):
    """A spooled log's own bytes cannot be read back as they were spooled."""


class LogMissingError(SpoolError, NotFoundError):
    """A log named by the operator is not in the spool."""


class SpoolMissingError(SpoolError, NotFoundError):
    """The spool folder a reader names does not exist (``visc edge status``)."""


class StatusFormatError(EdgeError, InvalidInputError):
    """Bytes that are not a vehicle status of this schema version (``visc edge status --json``)."""


class SourceError(EdgeError, InvalidInputError):
    """A sensor source cannot be read (e.g. a replay file that is not an MCAP log)."""


class EdgeConfigError(EdgeError, ConfigError):
    """The edge settings cannot work (e.g. no private key to sign with)."""


class ModelLoadError(EdgeError, InvalidInputError):
    """A verified model that cannot be loaded, or fails its smoke inference."""


class LocalTrainingError(EdgeError, InvalidInputError):
    """Local training cannot give a usable update (e.g. the loss went non-finite)."""


class TooFewLocalPairsError(LocalTrainingError):
    """The spool holds fewer radar frame pairs than a federated round asks for."""


class StoppedError(EdgeError):
    """Work given up half-way because the agent is shutting down (e.g. local training)."""
