"""Frame pairs as the network trains on them: label-shard pairs as samples, samples as batches.

One implementation for the trainer and the vehicles (federated VISC local training):
:func:`shard_samples` / :func:`sample_from_label` read a label shard's pairs
(:mod:`shared.labels`) into :class:`PairSample` s with :class:`PairTargets`, and
:func:`collate` pads samples into a :class:`Batch` whose targets are the objective's
:class:`~radarflow.losses.SupervisionTargets`; :func:`batch_loss` is the objective on a batch;
:func:`with_dyn_labels` keeps L_dyn's targets of one origin only (``visc train flow
--dyn-labels``).
"""

from radarflow.data.batch import BUCKETS, Batch, batch_loss, bucket, collate
from radarflow.data.errors import BatchError
from radarflow.data.sample import (
    DYN_LABELS,
    DynLabels,
    PairSample,
    PairTargets,
    sample_from_label,
    shard_samples,
    with_dyn_labels,
)

__all__ = [
    "BUCKETS",
    "DYN_LABELS",
    "Batch",
    "BatchError",
    "DynLabels",
    "PairSample",
    "PairTargets",
    "batch_loss",
    "bucket",
    "collate",
    "sample_from_label",
    "shard_samples",
    "with_dyn_labels",
]
