"""The quality gate: a candidate may be promoted only if it is not worse than the latest model.

The gate compares one metric of the candidate with the same metric of the latest promoted
version of the same name. ``max_regression`` is relative: 0.05 lets the candidate be up to 5 %
worse (an EPE of at most 1.05 times the latest's); a negative value asks for an improvement
(-0.01: an EPE of at most 0.99 times the latest's). With no promoted version yet, the candidate
passes. The comparison is only meaningful when both were scored on the same held-out data; the
manifest's ``training.eval_data`` says which data that was.

A rule may also carry **guards** (:class:`MetricGuard`): other metrics that must not get worse
than the latest's by more than an absolute margin (``acc_r`` may fall by at most 0.01, say). The
candidate passes only if the main metric and every guard pass, and the reason names each metric
that failed. A guard is judged only when the latest promoted model recorded that metric (a
model scored before the metric existed, or by a ``--metrics`` file without it, has nothing to
compare with: the reason says "not compared"); a candidate without it is an error, like a
candidate without the main metric. Federated rounds use guards (``ROUND_GATE`` in
:mod:`trainer.federated.rounds`); every publishing path goes through :func:`decide`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Final, TypeGuard

from shared.catalog.records import ModelRecord
from trainer.publishing.errors import CandidateMetricsError

#: Metrics where larger is better (every other metric: smaller is better).
HIGHER_IS_BETTER: Final = frozenset({"acc_s", "acc_r", "miou"})


@dataclass(frozen=True)
class MetricGuard:
    """A metric that may get worse than the latest's by at most ``max_worsening`` (absolute)."""

    metric: str
    max_worsening: float = 0.0

    def __post_init__(self) -> None:
        value = self.max_worsening
        if isinstance(value, bool) or not isinstance(value, int | float) or not value >= 0:
            raise CandidateMetricsError(
                f"gate guard {self.metric!r}: the allowed worsening {value!r} must be >= 0"
            )

    def judge(self, candidate: float, baseline: float) -> tuple[bool, str]:
        """Whether ``candidate`` is within the margin of ``baseline``, and the sentence why."""
        higher = self.metric in HIGHER_IS_BETTER
        worse = baseline - candidate if higher else candidate - baseline
        passed = worse <= self.max_worsening
        moved = ("fell" if higher else "rose") if worse > 0 else "did not get worse"
        return passed, (
            f"{self.metric} {candidate:.6g} against {baseline:.6g}: {moved}"
            + (f" by {worse:.6g}" if worse > 0 else "")
            + ("" if passed else f", more than the allowed {self.max_worsening:g}")
        )


@dataclass(frozen=True)
class GateRule:
    """Which metric decides, how much worse than the latest promoted model is allowed, and the
    other metrics guarded by an absolute margin (none by default)."""

    metric: str = "epe_m"
    max_regression: float = 0.0
    guards: tuple[MetricGuard, ...] = ()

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
    if not _finite(value):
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
    failed = [] if passed else [rule.metric]
    notes = []
    for guard in rule.guards:
        if not _finite(latest.metrics.get(guard.metric)):
            notes.append(f"{guard.metric} not compared ({latest.version} did not record it)")
            continue
        value = metric_value(metrics, guard.metric, "the candidate")
        ok, sentence = guard.judge(value, float(latest.metrics[guard.metric]))
        notes.append(sentence)
        if not ok:
            failed.append(guard.metric)
    if notes:
        reason = "; ".join([reason, *notes])
    if failed:
        reason = f"failed on {', '.join(failed)}: {reason}"
    return GateDecision(not failed, reason, rule.metric, candidate, baseline, latest.version)


def _finite(value: Any) -> TypeGuard[int | float]:
    return not isinstance(value, bool) and isinstance(value, int | float) and math.isfinite(value)
