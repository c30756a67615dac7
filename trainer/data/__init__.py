"""Training data: logs under a data folder, frame pairs with the targets of a supervision mode,
a log-level split and padded batches (samples and batches are :mod:`radarflow.data`'s, re-exported
here).

Layout of a data folder: ``<vehicle>/<log>.mcap`` with ``<log>.labels.npz`` (label shard),
``<log>.gt.npz`` (simulator truth, oracle and evaluation only) and ``<log>.depth.npz`` (depth
sensor) beside it.
"""

from radarflow.data import (
    BUCKETS,
    Batch,
    PairSample,
    PairTargets,
    bucket,
    collate,
    sample_from_label,
)
from trainer.data.dataset import PairDataset, split_by_log
from trainer.data.depth import depth_shard
from trainer.data.errors import DataError, DataNotFoundError
from trainer.data.logs import LogFiles, RadarLog, find_logs, read_radar
from trainer.data.oracle import load_checked_truth, oracle_shard
from trainer.data.supervision import SUPERVISIONS, Supervision, log_samples

__all__ = [
    "BUCKETS",
    "SUPERVISIONS",
    "Batch",
    "DataError",
    "DataNotFoundError",
    "LogFiles",
    "PairDataset",
    "PairSample",
    "PairTargets",
    "RadarLog",
    "Supervision",
    "bucket",
    "collate",
    "depth_shard",
    "find_logs",
    "load_checked_truth",
    "log_samples",
    "oracle_shard",
    "read_radar",
    "sample_from_label",
    "split_by_log",
]
