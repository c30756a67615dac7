"""Supervision extraction (paper §III-C): a log and its trajectory → the label shard.

:func:`label_log` makes a :class:`~shared.labels.LabelShard` (:func:`label_drive`: from a log
file alone, the odometry included, as the labeler's worker and the vehicles run it);
:class:`Trajectory`, :func:`read_trajectory` and :func:`odometry_trajectory` say where the poses
come from; :class:`SupervisionConfig` holds the settings; :class:`Segmenter` is the pluggable image
segmenter (:class:`OracleSegmenter` for ablations only); :func:`evaluate_shard` scores a shard
against the simulator's truth; :func:`shard_quality` gives the catalog's quality figures.
"""

from supervision.config import LABELER_VERSION, SupervisionConfig
from supervision.drive import label_drive
from supervision.errors import NoRadarError, SupervisionError
from supervision.extract import label_log
from supervision.quality import shard_quality
from supervision.segmenter import OracleSegmenter, Segmenter
from supervision.trajectory import Trajectory, odometry_trajectory, read_trajectory
from supervision.truth import evaluate_shard

__all__ = [
    "LABELER_VERSION",
    "NoRadarError",
    "OracleSegmenter",
    "Segmenter",
    "SupervisionConfig",
    "SupervisionError",
    "Trajectory",
    "evaluate_shard",
    "label_drive",
    "label_log",
    "odometry_trajectory",
    "read_trajectory",
    "shard_quality",
]
