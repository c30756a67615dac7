"""Two-stage fusion of the VIO with the learned inertial odometer (paper §III-B.2).

(a) :func:`fuse_inertial`: network translations + IMU kinematic factors → learned-inertial
positions (linear MAP, gtsam). (b) :func:`fuse_positions`: a Kalman filter (and RTS smoother)
propagating with VIO increments and updating with those positions (their error independent per
frame, or a random walk as for dead-reckoned positions). For a causal VIO, :func:`fuse_bridged`:
its steps bridged by the IMU from its velocity (:func:`bridged_steps`), the network's where they
agree, anchored to its positions.
"""

from odometry.fusion.bridge import bridged_steps, fuse_bridged
from odometry.fusion.errors import FusionInputError
from odometry.fusion.loose import FusedTrack, fuse_positions, match_covariances
from odometry.fusion.tight import InertialTrack, fuse_inertial, kinematic_terms

__all__ = [
    "FusedTrack",
    "FusionInputError",
    "InertialTrack",
    "bridged_steps",
    "fuse_bridged",
    "fuse_inertial",
    "fuse_positions",
    "kinematic_terms",
    "match_covariances",
]
