"""The learned inertial odometer: a 2×64 LSTM from gravity-aligned IMU windows to translations.

Self-supervised: trained on the VIO's own translations (:func:`train`, ``visc train odometer``),
run with :func:`load_odometer` and :meth:`Odometer.predict`.
"""

from odometry.odometer.calibration import VarianceCalibration, calibrate, fit_variance_scale
from odometry.odometer.checkpoint import load_checkpoint, load_optimizer_state, save_checkpoint
from odometry.odometer.errors import (
    OdometerCheckpointError,
    OdometerCheckpointInvalidError,
    OdometerError,
)
from odometry.odometer.inputs import Segments, build_segments, yaw_rotation
from odometry.odometer.losses import gaussian_nll, mse_loss
from odometry.odometer.model import InertialOdometer, OdometerConfig
from odometry.odometer.predict import Odometer, OdometerOutput, load_odometer
from odometry.odometer.train import EpochReport, OdometerTrainConfig, OdometerTrainResult, train

__all__ = [
    "EpochReport",
    "InertialOdometer",
    "Odometer",
    "OdometerCheckpointError",
    "OdometerCheckpointInvalidError",
    "OdometerConfig",
    "OdometerError",
    "OdometerOutput",
    "OdometerTrainConfig",
    "OdometerTrainResult",
    "Segments",
    "VarianceCalibration",
    "build_segments",
    "calibrate",
    "fit_variance_scale",
    "gaussian_nll",
    "load_checkpoint",
    "load_odometer",
    "load_optimizer_state",
    "mse_loss",
    "save_checkpoint",
    "train",
    "yaw_rotation",
]
