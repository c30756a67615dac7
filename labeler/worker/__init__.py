"""The labelling worker (``visc label --worker``): catalog jobs → label shards in the store.

:class:`LabelWorker` with :meth:`~LabelWorker.step` (one job, returns a :class:`StepOutcome`),
:func:`run_worker` (the loop, waiting :func:`idle_backoff` on an empty queue),
:func:`default_labeler` (odometry trajectory + supervision), :class:`LabelerMetrics` (its
Prometheus registry).
"""

from labeler.worker.metrics import LabelerMetrics
from labeler.worker.worker import (
    Labeler,
    LabelWorker,
    Status,
    StepOutcome,
    default_labeler,
    idle_backoff,
    run_worker,
)

__all__ = [
    "LabelWorker",
    "Labeler",
    "LabelerMetrics",
    "Status",
    "StepOutcome",
    "default_labeler",
    "idle_backoff",
    "run_worker",
]
