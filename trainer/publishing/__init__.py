"""Publishing trained models: gate, sign, store write-once, register, and serve over Zenoh.

:func:`publish` takes a run folder to a promoted (or rejected) model version,
:class:`ModelServer` answers the edge's manifest and blob queries, :func:`rollback` withdraws
the latest version; each change of the latest is a new signed release record
(:func:`issue_release`) whose sequence the edge checks for freshness. ``visc model``
(:mod:`trainer.commands.model`) drives them.
"""

from trainer.publishing.errors import (
    CandidateMetricsError,
    ModelGateError,
    PublishConflictError,
    PublishError,
    ReleaseInputError,
)
from trainer.publishing.gate import HIGHER_IS_BETTER, GateDecision, GateRule, MetricGuard, decide
from trainer.publishing.metrics import evaluate_run, read_metrics
from trainer.publishing.publisher import (
    PublishResult,
    RollbackResult,
    default_version,
    json_safe,
    publish,
    rollback,
    training_summary,
)
from trainer.publishing.release import ensure_release, issue_release
from trainer.publishing.server import DEFAULT_BLOB_SIZE, ModelServer, ServeStep

__all__ = [
    "DEFAULT_BLOB_SIZE",
    "HIGHER_IS_BETTER",
    "CandidateMetricsError",
    "GateDecision",
    "GateRule",
    "MetricGuard",
    "ModelGateError",
    "ModelServer",
    "PublishConflictError",
    "PublishError",
    "PublishResult",
    "ReleaseInputError",
    "RollbackResult",
    "ServeStep",
    "decide",
    "default_version",
    "ensure_release",
    "evaluate_run",
    "issue_release",
    "json_safe",
    "publish",
    "read_metrics",
    "rollback",
    "training_summary",
]
