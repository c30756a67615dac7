"""IMU handling: gtsam preintegration over arbitrary intervals, stationarity, dead reckoning.

Samples are treated as a piecewise-linear signal: an interval ``[t0, t1]`` is cut at the sample
times inside it, the signal is interpolated at the cuts, and each piece is integrated with the
mean of its two ends (trapezoid), which is markedly more accurate than holding each sample.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from odometry.vio.errors import VioInputError
from odometry.vio.params import ImuNoise
from shared.logs import ImuSeries


def preintegration_params(noise: ImuNoise) -> gtsam.PreintegrationCombinedParams:
    """gtsam parameters for a z-up world with gravity ``noise.gravity``."""
    p = gtsam.PreintegrationCombinedParams.MakeSharedU(noise.gravity)
    eye = np.eye(3)
    p.setAccelerometerCovariance(eye * noise.accel_noise_density**2)
    p.setGyroscopeCovariance(eye * noise.gyro_noise_density**2)
    p.setIntegrationCovariance(eye * noise.integration_sigma**2)
    p.setBiasAccCovariance(eye * noise.accel_bias_random_walk**2)
    p.setBiasOmegaCovariance(eye * noise.gyro_bias_random_walk**2)
    return p


@dataclass(frozen=True)
class ImuGap:
    """A stretch between two consecutive samples longer than expected."""

    start_ns: int
    end_ns: int


class ImuStream:
    """A validated, time-sorted IMU series with interval queries.

    Raises:
        VioInputError: fewer than two samples, non-finite values or times that go backwards.
    """

    def __init__(self, imu: ImuSeries, source: str = "imu") -> None:
        if len(imu) < 2:
            raise VioInputError(f"{source}: {len(imu)} IMU samples; at least 2 are needed")
        keep = imu.finite_mask()
        t = imu.t_ns[keep]
        if len(t) < 2:
            raise VioInputError(f"{source}: no finite IMU samples")
        if np.any(np.diff(t) < 0):
            raise VioInputError(f"{source}: IMU timestamps go backwards")
        t, first = np.unique(t, return_index=True)  # drop exact duplicates
        self.source = source
        self.t_ns = t
        self.accel = imu.accel[keep][first]
        self.gyro = imu.gyro[keep][first]
        dt = np.diff(self.t_ns)
        self.period_ns = int(np.median(dt))
        self._since_start = (self.t_ns - self.t_ns[0]).astype(np.float64)  # for interpolation

    @property
    def start_ns(self) -> int:
        """First sample time."""
        return int(self.t_ns[0])

    @property
    def end_ns(self) -> int:
        """Last sample time."""
        return int(self.t_ns[-1])

    def gaps(self, factor: float = 3.0) -> list[ImuGap]:
        """Intervals between samples longer than ``factor`` times the median period."""
        dt = np.diff(self.t_ns)
        idx = np.flatnonzero(dt > factor * self.period_ns)
        return [ImuGap(int(self.t_ns[i]), int(self.t_ns[i + 1])) for i in idx]

    def pieces(self, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Piecewise integration steps over ``[t0, t1]``: dt (P,) s, accel (P, 3), gyro (P, 3)."""
        if t0_ns < self.start_ns or t1_ns > self.end_ns:
            raise VioInputError(
                f"{self.source}: interval [{t0_ns}, {t1_ns}] ns is outside the IMU's "
                f"[{self.start_ns}, {self.end_ns}] ns"
            )
        lo = np.searchsorted(self.t_ns, t0_ns, side="right")
        hi = np.searchsorted(self.t_ns, t1_ns, side="left")
        cuts = np.concatenate([[t0_ns], self.t_ns[lo:hi], [t1_ns]]).astype(np.int64)
        rel = (cuts - self.t_ns[0]).astype(np.float64)
        # the samples that bracket the cuts are enough: np.interp gives the same bytes
        near = slice(lo - 1, hi + 1)
        base, accel, gyro = self._since_start[near], self.accel[near], self.gyro[near]
        acc = np.stack([np.interp(rel, base, accel[:, i]) for i in range(3)], -1)
        gyr = np.stack([np.interp(rel, base, gyro[:, i]) for i in range(3)], -1)
        dt = np.diff(cuts) * 1e-9
        keep = dt > 0
        acc_mid = 0.5 * (acc[1:] + acc[:-1])
        gyr_mid = 0.5 * (gyr[1:] + gyr[:-1])
        return dt[keep], acc_mid[keep], gyr_mid[keep]

    def preintegrate(
        self,
        params: gtsam.PreintegrationCombinedParams,
        t0_ns: int,
        t1_ns: int,
        bias: gtsam.imuBias.ConstantBias,
    ) -> gtsam.PreintegratedCombinedMeasurements:
        """Preintegrated measurements over ``[t0, t1]`` about ``bias``."""
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
        dt, acc, gyr = self.pieces(t0_ns, t1_ns)
        for k in range(len(dt)):
            pim.integrateMeasurement(acc[k], gyr[k], dt[k])
        return pim

    def window(self, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Raw accel (N, 3) and gyro (N, 3) samples with times in ``[t0, t1]``."""
        lo = np.searchsorted(self.t_ns, t0_ns, side="left")
        hi = np.searchsorted(self.t_ns, t1_ns, side="right")
        return self.accel[lo:hi], self.gyro[lo:hi]

    def is_still(
        self,
        t0_ns: int,
        t1_ns: int,
        gyro_std: float,
        accel_std: float,
        gyro_mean: float = 0.02,
        gravity: float = 9.81,
    ) -> bool:
        """Whether the IMU looks stationary over ``[t0, t1]``: low spread of both sensors, no
        steady rotation (a constant yaw rate has no spread) and ``|f| ≈ g``. A vehicle cruising
        straight at constant speed passes this too; callers add visual or velocity evidence."""
        acc, gyr = self.window(t0_ns, t1_ns)
        if len(acc) < 3:
            return False
        spread_g = float(np.linalg.norm(gyr.std(axis=0)))
        spread_a = float(np.linalg.norm(acc.std(axis=0)))
        turning = float(np.linalg.norm(gyr.mean(axis=0))) >= gyro_mean
        off_g = abs(float(np.linalg.norm(acc.mean(axis=0))) - gravity) > 0.1 * gravity
        return spread_g < gyro_std and spread_a < accel_std and not turning and not off_g


def gravity_aligned_rotation(accel_mean: np.ndarray) -> np.ndarray:
    """R_world_body with zero yaw whose z axis is opposite the measured gravity reaction."""
    up_body = accel_mean / np.linalg.norm(accel_mean)  # at rest, f = -g = +up
    z = np.array([0.0, 0.0, 1.0])
    # rotation taking up_body onto world z (Rodrigues), then remove its yaw
    axis = np.cross(up_body, z)
    s, c = np.linalg.norm(axis), float(up_body @ z)
    if s < 1e-12:
        R = np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    else:
        k = axis / s
        K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
        R = np.eye(3) + s * K + (1 - c) * (K @ K)
    yaw = np.arctan2(R[1, 0], R[0, 0])
    cz, sz = np.cos(-yaw), np.sin(-yaw)
    return np.array([[cz, -sz, 0.0], [sz, cz, 0.0], [0.0, 0.0, 1.0]]) @ R


def dead_reckon(
    stream: ImuStream,
    params: gtsam.PreintegrationCombinedParams,
    t_ns: np.ndarray,
    T_world_body0: np.ndarray,
    velocity0: np.ndarray,
    bias: gtsam.imuBias.ConstantBias,
) -> np.ndarray:
    """IMU-only poses (N, 4, 4) at times ``t_ns`` (sorted, first = the initial state's time)."""
    t_ns = np.asarray(t_ns, np.int64)
    state = gtsam.NavState(gtsam.Pose3(T_world_body0), np.asarray(velocity0, float))
    out = np.empty((len(t_ns), 4, 4))
    out[0] = T_world_body0
    for i in range(1, len(t_ns)):
        pim = stream.preintegrate(params, int(t_ns[i - 1]), int(t_ns[i]), bias)
        state = pim.predict(state, bias)
        out[i] = state.pose().matrix()
    return out
