"""Errors of the catalog and job queue.

Every class subclasses :class:`CatalogError`, so a caller can catch the whole family, and one
``shared.errors`` class, which gives the ``visc`` exit code (see :mod:`shared.errors`).
"""

from __future__ import annotations

from shared.errors import (
    ConfigError,
    InvalidInputError,
    NotFoundError,
    RefusedError,
    UnavailableError,
    VISCError,
)


class CatalogError(VISCError):
    """Base class of the catalog's errors."""


class CatalogConfigError(CatalogError, ConfigError):
    """A catalog URL that names no supported backend, or is malformed."""


class CatalogUnavailableError(CatalogError, UnavailableError):
    """The database cannot be reached, or stayed locked or busy past its timeout."""


class SchemaVersionError(CatalogError, ConfigError):
    """The database's schema is newer than this code knows: upgrade the code, never the data."""


class CatalogInputError(CatalogError, InvalidInputError):
    """A value the catalog cannot store (bad key, state name, JSON field, lease length)."""


class CatalogNotFoundError(CatalogError, NotFoundError):
    """A vehicle, log, job, model or round that the call names does not exist."""


class VehicleExistsError(CatalogError, RefusedError):
    """A vehicle id is already registered with a different public key."""


class LogConflictError(CatalogError, RefusedError):
    """A log id is already registered with different content (another sha256)."""


class ModelConflictError(CatalogError, RefusedError):
    """A model version is already registered with a different artifact (another sha256)."""


class UpdateConflictError(CatalogError, RefusedError):
    """A vehicle already sent a different update (another sha256) to a federated round."""


class RoundConflictError(CatalogError, RefusedError):
    """A round id is already open for another model or base version."""


class RoundBusyError(RoundConflictError):
    """Another round of the same model is open (one open round per model at a time)."""


class IllegalTransitionError(CatalogError, RefusedError):
    """A state change that the record's state machine does not allow."""


class LeaseLostError(CatalogError, RefusedError):
    """The worker no longer holds the job: another worker claimed it, or it is not running."""


class LogQuarantinedError(CatalogError, RefusedError):
    """A quarantined log cannot be labelled."""
