"""Two-stage fusion of the VIO with the learned inertial odometer (paper §III-B.2).

(a) :func:`fuse_inertial`: network translations + IMU kinematic factors → learned-inertial
positions (linear MAP, gtsam). (b) :func:`fuse_positions`: a Kalman filter (and RTS smoother)
propagating with VIO increments and updating with those positions (their error independent per
frame, or a random walk as for dead-reckoned positions).
"""

from odometry.fusion.errors import FusionInputError
from odometry.fusion.loose import FusedTrack, fuse_positions, match_covariances
from odometry.fusion.tight import InertialTrack, fuse_inertial

__all__ = [
    "FusedTrack",
    "FusionInputError",
    "InertialTrack",
    "fuse_inertial",
    "fuse_positions",
    "match_covariances",
]
