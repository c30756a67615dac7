"""Errors of the learned inertial odometer."""

from __future__ import annotations

from shared.errors import InvalidInputError, NotFoundError


class OdometerError(InvalidInputError):
    """Inputs the odometer cannot use, or a training set too small to learn from."""


class OdometerCheckpointError(NotFoundError):
    """A checkpoint directory that is missing, incomplete or of another schema."""


class OdometerCheckpointInvalidError(OdometerCheckpointError, InvalidInputError):
    """A checkpoint that is there but malformed, torn, altered or of another kind or schema."""

    exit_code = InvalidInputError.exit_code
