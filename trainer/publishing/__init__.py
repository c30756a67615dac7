"""Publishing trained models: gate, sign, store write-once, register, and serve over Zenoh.

:func:`publish` takes a run folder to a promoted (or rejected) model version,
:class:`ModelServer` answers the edge's manifest and blob queries, :func:`rollback` withdraws
the latest version. ``visc model`` (:mod:`trainer.commands.model`) drives them.
"""

from trainer.publishing.errors import (
    MetricsError,
    ModelGateError,
    PublishConflictError,
    PublishError,
)
from trainer.publishing.gate import HIGHER_IS_BETTER, GateDecision, GateRule, decide
from trainer.publishing.metrics import evaluate_run, read_metrics
from trainer.publishing.publisher import (
    PublishResult,
    default_version,
    json_safe,
    publish,
    rollback,
    training_summary,
)
from trainer.publishing.server import DEFAULT_BLOB_SIZE, ModelServer, ServeStep

__all__ = [
    "DEFAULT_BLOB_SIZE",
    "HIGHER_IS_BETTER",
    "GateDecision",
    "GateRule",
    "MetricsError",
    "ModelGateError",
    "ModelServer",
    "PublishConflictError",
    "PublishError",
    "PublishResult",
    "ServeStep",
    "decide",
    "default_version",
    "evaluate_run",
    "json_safe",
    "publish",
    "read_metrics",
    "rollback",
    "training_summary",
]
