"""What the composite losses return."""

from __future__ import annotations

from dataclasses import dataclass

from torch import Tensor


@dataclass(frozen=True)
class LossResult:
    """A total loss (scalar, differentiable) and its named terms (scalars, for logging)."""

    total: Tensor
    terms: dict[str, Tensor]
