"""The sample and batch module's error types."""

from __future__ import annotations

from shared.errors import InvalidInputError


class BatchError(InvalidInputError):
    """Samples that cannot be made into a batch (e.g. none at all)."""
