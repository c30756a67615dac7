"""Bring your own logs: ROS 1 bags, rosbag2 folders and EuRoC/ASL folders into the log contract.

:func:`import_log` converts a source into a drive log (ROS 2 MCAP, the topics and frames of
:mod:`shared.logs.topics`, static extrinsics in ``/tf_static``) and returns an
:class:`ImportReport` of what it wrote, dropped and could not find. Pure library code (no
service, no store), so the application and the edge may both use it. See docs/log-import.md.
"""

from shared.logs.importers.calibration import SourceCalibration, read_calibration
from shared.logs.importers.errors import ImportNotFoundError, ImportSourceError
from shared.logs.importers.importer import detect_format, import_log
from shared.logs.importers.options import (
    FORMATS,
    FRAME_ROLES,
    ROLES,
    ImportLimits,
    ImportOptions,
    parse_pairs,
)
from shared.logs.importers.report import GroundTruth, ImportReport

__all__ = [
    "FORMATS",
    "FRAME_ROLES",
    "ROLES",
    "GroundTruth",
    "ImportLimits",
    "ImportNotFoundError",
    "ImportOptions",
    "ImportReport",
    "ImportSourceError",
    "SourceCalibration",
    "detect_format",
    "import_log",
    "parse_pairs",
    "read_calibration",
]
