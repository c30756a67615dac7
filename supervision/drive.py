"""``label_drive``: a drive log file → its label shard, odometry included (one function for the
labeler's worker and the vehicle's own labelling).

The stages are reading the log, the odometry pipeline's trajectory (fused with a learned
odometer when given, else VIO) and supervision extraction (:func:`~supervision.label_log`).
``between(stage)`` is called before each of the last two, so a caller can give up between
stages (by raising) without the library knowing why. :func:`label_segment` is the same on one
segment of a drive: its odometry may start from the previous segment's end state, and it
returns its own (issue 16).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from shared.labels import LabelShard
from shared.logs import read_log
from supervision.config import SupervisionConfig
from supervision.extract import label_log
from supervision.trajectory import odometry_run

if TYPE_CHECKING:
    from odometry.settings import OdometrySettings
    from odometry.vio import StatePrior

#: The stages ``between`` is called before, in order.
STAGES = ("odometry", "supervision")


@dataclass(frozen=True, eq=False)
class DriveLabels:
    """A segment's label shard, its odometry's end state (what the drive's next segment starts
    from; None when no odometry ran) and whether its own odometry started from a prior."""

    shard: LabelShard
    end_state: StatePrior | None
    prior_used: bool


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
    labels = label_segment(
        path, config, odometer=odometer, log_id=log_id, vehicle_id=vehicle_id, between=between
    )
    return labels.shard


def label_segment(
    path: Path | str,
    config: SupervisionConfig | None = None,
    *,
    odometer: object = None,
    log_id: str | None = None,
    vehicle_id: str | None = None,
    between: Callable[[str], None] | None = None,
    prior: StatePrior | None = None,
    settings: OdometrySettings | None = None,
) -> DriveLabels:
    """:func:`label_drive` on one segment of a drive: its odometry starts from ``prior`` (the
    previous segment's end state) where that ends just before this segment (else it
    initialises as always), and the result carries this segment's own end state.
    ``settings``: the odometry's (None: the defaults, as :func:`label_drive`)."""
    from odometry.settings import OdometrySettings
    from odometry.timing import compensate_time_offsets
    from odometry.vio import end_state

    settings = settings or OdometrySettings()
    drive = read_log(path)
    trajectory = result = None
    if len(drive.radar) >= 2:  # fewer: label_log says NoRadarError, before any odometry
        drive, _ = compensate_time_offsets(drive, settings)  # off unless time_offsets.enabled
        if between is not None:
            between(STAGES[0])
        trajectory, result = odometry_run(drive, odometer, prior, settings)
    if between is not None:
        between(STAGES[1])
    shard = label_log(path, trajectory, config, log=drive, log_id=log_id, vehicle_id=vehicle_id)
    if result is None:
        return DriveLabels(shard, None, False)
    used = bool(result.vio.stats.get("prior_used", 0.0))
    return DriveLabels(shard, end_state(result.vio, drive.imu, settings.vio.imu), used)
