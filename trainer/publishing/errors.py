"""Errors of model publishing; each is also the ``shared.errors`` class of its exit code."""

from __future__ import annotations

from shared.errors import GateError, InvalidInputError, RefusedError, VISCError


class PublishError(VISCError):
    """Base class of the publishing errors."""


class ModelGateError(PublishError, GateError):
    """The candidate did not pass the quality gate: it is recorded as rejected, not promoted."""


class CandidateMetricsError(PublishError, InvalidInputError):
    """Candidate metrics that cannot be read or lack the gate's metric."""


class PublishConflictError(PublishError, RefusedError):
    """A version name already holds another model's objects in the store."""


class ReleaseInputError(PublishError, InvalidInputError):
    """A release request that makes no sense (e.g. an expiry under one second)."""
