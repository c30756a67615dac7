"""The learned inertial odometer: a 2×64 LSTM from gravity-aligned IMU windows to translations.

Self-supervised: trained on the VIO's own translations (:func:`train`, ``visc train odometer``),
run with :func:`load_odometer` and :meth:`Odometer.predict`.
"""

from labeler.odometer.calibration import VarianceCalibration, calibrate, fit_variance_scale
from labeler.odometer.checkpoint import load_checkpoint, load_optimizer_state, save_checkpoint
from labeler.odometer.errors import (
    OdometerCheckpointError,
    OdometerCheckpointInvalidError,
    OdometerError,
)
from labeler.odometer.inputs import Segments, build_segments, yaw_rotation
from labeler.odometer.losses import gaussian_nll, mse_loss
from labeler.odometer.model import InertialOdometer, OdometerConfig
from labeler.odometer.predict import Odometer, OdometerOutput, load_odometer
from labeler.odometer.train import EpochReport, OdometerTrainConfig, OdometerTrainResult, train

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
