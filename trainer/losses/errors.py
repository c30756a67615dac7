"""The losses package's error types (defined in :mod:`shared.flowloss`, which L_self moved to)."""

from __future__ import annotations

from shared.flowloss.errors import LossConfigError, LossInputError

__all__ = ["LossConfigError", "LossInputError"]
