"""Errors of the odometry pipeline."""

from __future__ import annotations

from shared.errors import InvalidInputError


class OdometryInputError(InvalidInputError):
    """A log the odometry cannot run on: no IMU, no calibration, unusable images."""
