"""Feature tracking front end: KLT with forward–backward, epipolar and dynamic-mask rejection."""

from odometry.frontend.errors import FrontendInputError
from odometry.frontend.tracker import KltTracker, TrackerParams, TrackStats

__all__ = ["FrontendInputError", "KltTracker", "TrackStats", "TrackerParams"]
