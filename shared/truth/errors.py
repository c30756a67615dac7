"""Errors of the ground-truth side files, each under the right :mod:`shared.errors` class."""

from __future__ import annotations

from shared.errors import InvalidInputError, NotFoundError


class TruthError(InvalidInputError):
    """A ground-truth side file that is malformed or of an unknown schema (exit code 3)."""


class TruthNotFoundError(NotFoundError):
    """A ground-truth side file that does not exist (exit code 4)."""
