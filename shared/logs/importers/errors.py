"""Errors of the log importers: a source that cannot be converted into the log contract."""

from __future__ import annotations

from shared.errors import InvalidInputError, NotFoundError


class ImportSourceError(InvalidInputError):
    """A source (bag, folder, calibration file) that cannot be imported as it is: no IMU topic,
    two candidates for one role, an unknown encoding, no Doppler field, a file past its bound.
    The message names the source and what was found there."""


class ImportNotFoundError(NotFoundError):
    """The source to import does not exist."""
