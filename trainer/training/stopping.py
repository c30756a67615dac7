"""When a training run stops: a fixed budget, or early stopping on the validation loss.

The early-stopping state is a pure function of the run's validation history, so a resumed run
decides exactly as an unbroken one would (nothing extra goes into the checkpoint).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass


@dataclass(frozen=True)
class EarlyStopping:
    """Stop once validation has not improved for ``patience`` validations in a row.

    Attributes:
        patience: validations in a row without a significant improvement that end the run.
        min_delta: an improvement counts when the loss falls below ``(1 - min_delta)`` times the
            best counted loss so far (relative, so it does not depend on the loss's units).
        min_steps: never stop before this many optimiser steps.
        max_steps: the cap: stop here even if validation still improves.
    """

    patience: int
    min_delta: float
    min_steps: int
    max_steps: int

    def stale(self, history: Sequence[tuple[int, float]]) -> tuple[int, int, float]:
        """``(validations since the last counted improvement, its step, its loss)``."""
        best_step, best, since = 0, math.inf, 0
        for step, loss in history:
            if loss < best * (1.0 - self.min_delta) or math.isinf(best):
                best_step, best, since = step, loss, 0
            else:
                since += 1
        return since, best_step, best

    def out_of_patience(self, history: Sequence[tuple[int, float]], step: int) -> bool:
        """Whether patience (not the cap) ends the run after ``step``."""
        return step >= self.min_steps and bool(history) and self.stale(history)[0] >= self.patience

    def reason(self, history: Sequence[tuple[int, float]], step: int) -> str | None:
        """Why the run stops after ``step`` given ``history`` ``[(step, loss)]``, or None."""
        since, best_step, best = self.stale(history)
        if step >= self.min_steps and history and since >= self.patience:
            return (
                f"validation loss has not improved by {self.min_delta:.1%} for {since} "
                f"validations (the last counted improvement: {best:.4f} at step {best_step})"
            )
        if step >= self.max_steps:
            still = "still improving" if since == 0 else f"{since} validation(s) without gain"
            return f"reached the cap of {self.max_steps} steps ({still})"
        return None
