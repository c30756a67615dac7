"""The odometry pipeline on a log: radar evidence, front end, VIO, baselines, TUM output."""

from odometry.pipeline.errors import OdometryInputError
from odometry.pipeline.features import track_images
from odometry.pipeline.radar_inputs import RadarEvidence, radar_evidence
from odometry.pipeline.run import (
    ODOMETRY_SCHEMA_VERSION,
    OdometryResult,
    imu_baseline,
    run_odometry,
)
from odometry.pipeline.tum import read_tum, write_tum

__all__ = [
    "ODOMETRY_SCHEMA_VERSION",
    "OdometryInputError",
    "OdometryResult",
    "RadarEvidence",
    "imu_baseline",
    "radar_evidence",
    "read_tum",
    "run_odometry",
    "track_images",
    "write_tum",
]
