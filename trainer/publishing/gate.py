"""The quality gate: a candidate may be promoted only if it is not worse than the latest model.

The gate compares one metric of the candidate with the same metric of the latest promoted
version of the same name. ``max_regression`` is relative: 0.05 lets the candidate be up to 5 %
worse (an EPE of at most 1.05 times the latest's); a negative value asks for an improvement
(-0.01: an EPE of at most 0.99 times the latest's). With no promoted version yet, the candidate
passes. The comparison is only meaningful when both were scored on the same held-out data; the
manifest's ``training.eval_data`` says which data that was.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final

from shared.catalog.records import ModelRecord
from trainer.publishing.errors import CandidateMetricsError

#: Metrics where larger is better (every other metric: smaller is better).
HIGHER_IS_BETTER: Final = frozenset({"acc_s", "acc_r", "miou"})


@dataclass(frozen=True)
class GateRule:
    """Which metric decides, and how much worse than the latest promoted model is allowed."""

    metric: str = "epe_m"
    max_regression: float = 0.0

    @property
    def higher_is_better(self) -> bool:
        return self.metric in HIGHER_IS_BETTER


@dataclass(frozen=True)
class GateDecision:
    """The gate's verdict and the figures it rests on."""

    passed: bool
    reason: str
    metric: str
    candidate: float
    baseline: float | None = None
    baseline_version: str | None = None


def metric_value(metrics: Mapping[str, Any], metric: str, what: str) -> float:
    """One finite metric from ``metrics``, or CandidateMetricsError."""
    value = metrics.get(metric)
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise CandidateMetricsError(
            f"{what} has no finite metric {metric!r} (has {sorted(metrics)})"
        )
    return float(value)


def decide(rule: GateRule, metrics: Mapping[str, Any], latest: ModelRecord | None) -> GateDecision:
    """Judge candidate ``metrics`` against the ``latest`` promoted model (None: the first)."""
    candidate = metric_value(metrics, rule.metric, "the candidate")
    if latest is None:
        return GateDecision(True, "first promoted version", rule.metric, candidate)
    baseline = metric_value(latest.metrics, rule.metric, f"promoted model {latest.version}")
    if rule.higher_is_better:
        limit = baseline * (1.0 - rule.max_regression)
        passed = candidate >= limit
    else:
        limit = baseline * (1.0 + rule.max_regression)
        passed = candidate <= limit
    if rule.max_regression < 0:
        relation = "meets" if passed else "short of"
        allowed = f"the required improvement {-rule.max_regression:g}"
    else:
        relation = "within" if passed else "beyond"
        allowed = f"the allowed regression {rule.max_regression:g}"
    reason = (
        f"{rule.metric} {candidate:.6g} against {baseline:.6g} of {latest.version}: {relation} "
        f"{allowed} (limit {limit:.6g})"
    )
    return GateDecision(passed, reason, rule.metric, candidate, baseline, latest.version)
