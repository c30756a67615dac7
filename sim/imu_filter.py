"""The IMU's anti-alias filter: a digital low-pass at the sensor's internal rate, then decimation.

A MEMS IMU does not sample at its output rate: its ADC runs at kHz, a digital low-pass runs at
that internal rate, and the output register keeps every ``internal / rate``-th sample (the Bosch
BMI088 the simulator's noise figures follow: accelerometer 1600 Hz internally with a 3 dB
bandwidth of about 0.4 of the output rate in its "normal" filter mode, gyroscope 2000 Hz with
the GYRO_BANDWIDTH register's pairs: 32 Hz at 100 Hz, 64 Hz at 200 Hz, 47 Hz at 400 Hz). A
vibration line of frequency ``f`` then reaches the output as ``|H(f)| sin(phase + arg H(f))``
and folds to its alias only with that gain. The data sheet gives the 3 dB frequencies, not the
filter's order; :class:`LowPass` is a second-order Butterworth (bilinear transform, prewarped)
at the internal rate, the mildest common choice (a higher order would attenuate more).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sim.config import AntiAliasConfig

FloatArray = np.ndarray

#: GYRO_BANDWIDTH pairs of the BMI088 (output rate -> 3 dB bandwidth, Hz)
GYRO_BANDWIDTH_HZ: dict[int, float] = {100: 32.0, 200: 64.0, 400: 47.0}
#: the accelerometer's normal-mode 3 dB bandwidth as a share of its output rate
ACCEL_BANDWIDTH_SHARE = 0.4


@dataclass(frozen=True)
class LowPass:
    """A second-order Butterworth low-pass run at ``internal_hz`` with 3 dB at ``cutoff_hz``."""

    cutoff_hz: float
    internal_hz: float

    def coefficients(self) -> tuple[FloatArray, FloatArray]:
        """``(b, a)`` of ``H(z) = (b0 + b1 z⁻¹ + b2 z⁻²) / (1 + a1 z⁻¹ + a2 z⁻²)``."""
        k = np.tan(np.pi * self.cutoff_hz / self.internal_hz)
        q = np.sqrt(2.0)
        norm = 1.0 + q * k + k * k
        b = np.array([k * k, 2 * k * k, k * k]) / norm
        a = np.array([1.0, 2 * (k * k - 1) / norm, (1 - q * k + k * k) / norm])
        return b, a

    def response(self, f: FloatArray) -> FloatArray:
        """Complex gain at frequencies ``f`` (Hz, below half the internal rate)."""
        b, a = self.coefficients()
        z = np.exp(-2j * np.pi * np.asarray(f, np.float64) / self.internal_hz)
        return (b[0] + b[1] * z + b[2] * z * z) / (a[0] + a[1] * z + a[2] * z * z)

    def run(self, x: FloatArray) -> FloatArray:
        """The filter applied to ``x`` (N,) sampled at the internal rate, from rest."""
        b, a = self.coefficients()
        y = np.zeros(len(x))
        x1 = x2 = y1 = y2 = 0.0
        for i, xi in enumerate(np.asarray(x, np.float64)):
            yi = b[0] * xi + b[1] * x1 + b[2] * x2 - a[1] * y1 - a[2] * y2
            x2, x1, y2, y1 = x1, xi, y1, yi
            y[i] = yi
        return y


def imu_filters(config: AntiAliasConfig, rate_hz: int) -> tuple[LowPass, LowPass]:
    """(accelerometer, gyroscope) low-passes of an IMU with output rate ``rate_hz``."""
    accel_hz = config.accel_cutoff_hz or ACCEL_BANDWIDTH_SHARE * rate_hz
    gyro_hz = config.gyro_cutoff_hz or GYRO_BANDWIDTH_HZ.get(rate_hz, 0.32 * rate_hz)
    return LowPass(accel_hz, config.accel_internal_hz), LowPass(gyro_hz, config.gyro_internal_hz)
