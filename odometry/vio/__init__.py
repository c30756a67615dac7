"""Visual-inertial odometry back end (gtsam), usable on any front end's tracks.

In: IMU samples (:class:`shared.logs.ImuSeries`), per-frame feature observations
(:class:`FeatureFrame`: track ids and normalised image coordinates), the camera–IMU extrinsic
``T_body_camera`` and, optionally, body-velocity measurements (:class:`VelocityMeasurement`,
e.g. radar Doppler ego-velocity). Out: :class:`VioTrajectory`, body poses with marginal
covariances at the keyframes, biases, and the intervals where the camera was blind.
See ``docs/odometry/vio.md`` for the whole contract.
"""

from odometry.vio.divergence import MAX_SPEED_MS, check_divergence
from odometry.vio.errors import DivergedError, InitializationError, VioError, VioInputError
from odometry.vio.imu import ImuStream, dead_reckon, preintegration_params
from odometry.vio.params import ImuNoise, VioParams
from odometry.vio.prior import PriorSigmas, StatePrior, end_state
from odometry.vio.records import (
    VIO_SCHEMA_VERSION,
    DegradedInterval,
    FeatureFrame,
    LaggedStates,
    VelocityMeasurement,
    VioTrajectory,
)
from odometry.vio.smoother import estimate_trajectory, select_keyframes

__all__ = [
    "MAX_SPEED_MS",
    "VIO_SCHEMA_VERSION",
    "DegradedInterval",
    "DivergedError",
    "FeatureFrame",
    "ImuNoise",
    "ImuStream",
    "InitializationError",
    "LaggedStates",
    "PriorSigmas",
    "StatePrior",
    "VelocityMeasurement",
    "VioError",
    "VioInputError",
    "VioParams",
    "VioTrajectory",
    "check_divergence",
    "dead_reckon",
    "end_state",
    "estimate_trajectory",
    "preintegration_params",
    "select_keyframes",
]
