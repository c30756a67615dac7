"""``label_drive``: a drive log file → its label shard, odometry included (one function for the
labeler's worker and the vehicle's own labelling).

The stages are reading the log, the odometry pipeline's trajectory (fused with a learned
odometer when given, else VIO) and supervision extraction (:func:`~supervision.label_log`).
``between(stage)`` is called before each of the last two, so a caller can give up between
stages (by raising) without the library knowing why.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from shared.labels import LabelShard
from shared.logs import read_log
from supervision.config import SupervisionConfig
from supervision.extract import label_log
from supervision.trajectory import odometry_trajectory

#: The stages ``between`` is called before, in order.
STAGES = ("odometry", "supervision")


def label_drive(
    path: Path | str,
    config: SupervisionConfig | None = None,
    *,
    odometer: object = None,
    log_id: str | None = None,
    vehicle_id: str | None = None,
    between: Callable[[str], None] | None = None,
) -> LabelShard:
    """Label the drive log at ``path`` with the odometry pipeline's trajectory.

    Args:
        path: the drive log (.mcap).
        config: extraction settings (defaults when None).
        odometer: a learned inertial odometer fused into the trajectory (None: VIO alone).
        log_id: the shard's log id (default: the file name without ``.mcap``).
        vehicle_id: the shard's vehicle id (default: the log's folder name).
        between: called with each stage name of :data:`STAGES` before it starts.

    Raises:
        LogError: the log cannot be read.
        NoRadarError: fewer than two radar frames.
        OdometryInputError, VioError: no trajectory can be made from the log.
        SupervisionError: no radar extrinsic, or no pair inside the trajectory.
    """
    drive = read_log(path)
    trajectory = None
    if len(drive.radar) >= 2:  # fewer: label_log says NoRadarError, before any odometry
        if between is not None:
            between(STAGES[0])
        trajectory = odometry_trajectory(drive, odometer)
    if between is not None:
        between(STAGES[1])
    return label_log(path, trajectory, config, log=drive, log_id=log_id, vehicle_id=vehicle_id)
