"""Sensor time offsets found from the data (issue 16): the camera-IMU offset (VINS' ``td``) from
the camera's rotation against the gyro, the radar-IMU offset from changes of the radar's
Doppler ego-velocity against the IMU's integrated with a Doppler-free VIO's attitude and biases
(:mod:`odometry.timing.inertial`), and the log re-stamped by both before the labeler's odometry
and extraction (:func:`compensate_time_offsets`).

Every name is imported on first use, so that :mod:`odometry.settings` can hold
:class:`TimeOffsetSettings` without loading the pipeline (which imports the settings).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shared.lazy import lazy_exports

if TYPE_CHECKING:
    from odometry.timing.camera import estimate_camera_offset, frame_rotations
    from odometry.timing.compensate import (
        apply_time_offsets,
        compensate_time_offsets,
        estimate_time_offsets,
    )
    from odometry.timing.errors import TimeOffsetInputError
    from odometry.timing.radar import estimate_radar_offset
    from odometry.timing.records import OffsetEstimate, TimeOffsets
    from odometry.timing.settings import TimeOffsetSettings

_LAZY = {
    "estimate_camera_offset": "camera",
    "frame_rotations": "camera",
    "apply_time_offsets": "compensate",
    "compensate_time_offsets": "compensate",
    "estimate_time_offsets": "compensate",
    "TimeOffsetInputError": "errors",
    "estimate_radar_offset": "radar",
    "OffsetEstimate": "records",
    "TimeOffsets": "records",
    "TimeOffsetSettings": "settings",
}
__getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())
__all__ = [
    "OffsetEstimate",
    "TimeOffsetInputError",
    "TimeOffsetSettings",
    "TimeOffsets",
    "apply_time_offsets",
    "compensate_time_offsets",
    "estimate_camera_offset",
    "estimate_radar_offset",
    "estimate_time_offsets",
    "frame_rotations",
]
