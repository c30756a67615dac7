"""The IMU's actual noise level, measured from the log itself.

A road vehicle's IMU feels its wheels and the road: zero-mean vibration at several hertz whose
amplitude grows with speed, on top of the sensor's own white noise. Preintegration with the
datasheet densities then treats every IMU factor as ten times more certain than it is, and the
IMU outweighs the camera (a no-Doppler VIO on a vibrating car drifts to IMU-only accuracy).

The labeler has the whole log, so it measures the noise instead of assuming it: per axis, the
residual of each sample after a local quadratic fit (a Savitzky–Golay smoother over
``fit_window_s``) keeps what smooth motion cannot explain; its variance, corrected for the part
of white noise the fit absorbs, averaged over ``window_s`` around each instant, is the per-sample
variance ``σ²`` of an equivalent white noise, i.e. a density ``σ / √rate``. The datasheet density
is a floor: the estimate only ever inflates the noise model. Vibration is band-limited, not
white, so its integrated effect is smaller than white noise of the same per-sample variance —
the equivalent-white density is a conservative (safe) weight for the IMU factors.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

from odometry.vio.imu import ImuStream, preintegration_params
from odometry.vio.params import ImuNoise

_QUANTUM = 0.05  # densities are rounded to this step in log space, so parameter sets are shared


def quadratic_residual(signal: np.ndarray, half_width: int) -> tuple[np.ndarray, float]:
    """Residual of each sample after a centred least-squares quadratic over ``2h + 1`` samples.

    Args:
        signal: (N, C) samples, evenly spaced.
        half_width: ``h`` ≥ 2.

    Returns:
        The (N, C) residual (the first and last ``h`` samples use the nearest full window's fit)
        and the fraction ``1 − w₀`` of a white noise's variance that survives in it (``w₀`` the
        smoother's centre weight).
    """
    h = int(half_width)
    n = len(signal)
    x = np.arange(-h, h + 1, dtype=float)
    basis = np.stack([np.ones_like(x), x, x**2], 1)
    smoother = basis @ np.linalg.pinv(basis)  # (2h+1, 2h+1): fitted value at each offset
    keep = 1.0 - smoother[h, h]
    out = np.zeros_like(signal, dtype=float)
    if n < 2 * h + 1:
        return out, keep
    centre = np.stack(
        [
            np.convolve(signal[:, c], smoother[h, ::-1], mode="valid")
            for c in range(signal.shape[1])
        ],
        1,
    )
    out[h : n - h] = signal[h : n - h] - centre
    out[:h] = signal[:h] - (smoother[:h] @ signal[: 2 * h + 1])
    out[n - h :] = signal[n - h :] - (smoother[h + 1 :] @ signal[n - 2 * h - 1 :])
    return out, keep


def local_noise_std(
    signal: np.ndarray,
    rate_hz: float,
    fit_window_s: float,
    window_s: float,
    interval_s: float = 0.0,
) -> np.ndarray:
    """Per sample and axis, the standard deviation (N, C) of an equivalent white noise.

    The high-frequency residual (after a local quadratic over ``fit_window_s``) is summed over
    ``interval_s`` (0: each sample alone); the variance of that sum, averaged over ``window_s``
    (centred), is divided by what a unit white noise would give through the same two filters.
    With ``interval_s`` the spacing of the IMU factors, the result is the white noise whose
    preintegrated velocity over one interval varies as the measured one does: band-limited
    vibration well above ``1 / interval_s`` largely cancels within an interval and counts
    little, slower shaking counts in full.
    """
    h = max(2, round(0.5 * fit_window_s * rate_hz))
    residual, _ = quadratic_residual(np.asarray(signal, float), h)
    x = np.arange(-h, h + 1, dtype=float)
    basis = np.stack([np.ones_like(x), x, x**2], 1)
    high_pass = -(basis @ np.linalg.pinv(basis))[h]
    high_pass[h] += 1.0
    box = np.ones(max(1, round(interval_s * rate_hz)))
    gain = float(np.sum(np.convolve(box, high_pass) ** 2))  # unit white noise through both
    summed = np.stack(
        [np.convolve(residual[:, c], box, mode="same") for c in range(residual.shape[1])], 1
    )
    width = max(1, round(window_s * rate_hz))
    kernel = np.ones(width) / width
    power = np.stack(
        [np.convolve(summed[:, c] ** 2, kernel, mode="same") for c in range(summed.shape[1])],
        1,
    )
    # near the ends the centred window is cut: renormalise by the part inside the signal
    cover = np.convolve(np.ones(len(summed)), kernel, mode="same")[:, None]
    return np.sqrt(power / np.maximum(cover, 1e-12) / gain)


@dataclass
class ImuNoiseProfile:
    """Per-sample equivalent-white densities of the accelerometer and gyro, measured on a log.

    ``accel_density`` and ``gyro_density`` (N, 3) are at ``t_ns`` (the IMU's sample times) and
    never below ``noise``'s datasheet densities.
    """

    noise: ImuNoise
    t_ns: np.ndarray
    accel_density: np.ndarray
    gyro_density: np.ndarray
    _cache: dict[tuple[int, ...], gtsam.PreintegrationCombinedParams] = field(
        default_factory=dict, repr=False
    )

    @classmethod
    def measure(
        cls,
        stream: ImuStream,
        noise: ImuNoise,
        fit_window_s: float,
        window_s: float,
        interval_s: float = 0.0,
    ) -> ImuNoiseProfile:
        """The profile of ``stream`` (see :func:`local_noise_std`)."""
        rate = 1e9 / stream.period_ns
        root = np.sqrt(stream.period_ns * 1e-9)
        acc = local_noise_std(stream.accel, rate, fit_window_s, window_s, interval_s) * root
        gyr = local_noise_std(stream.gyro, rate, fit_window_s, window_s, interval_s) * root
        return cls(
            noise,
            stream.t_ns,
            np.maximum(acc, noise.accel_noise_density),
            np.maximum(gyr, noise.gyro_noise_density),
        )

    def densities(self, t0_ns: int, t1_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """RMS accelerometer and gyro densities (3,) over the samples in ``[t0, t1]``."""
        lo = int(np.searchsorted(self.t_ns, t0_ns, side="left"))
        hi = max(lo + 1, int(np.searchsorted(self.t_ns, t1_ns, side="right")))
        lo = min(lo, len(self.t_ns) - 1)
        acc = np.sqrt(np.mean(self.accel_density[lo:hi] ** 2, 0))
        gyr = np.sqrt(np.mean(self.gyro_density[lo:hi] ** 2, 0))
        return acc, gyr

    def inflation(self) -> tuple[float, float]:
        """Median over the log of the accelerometer's and gyro's density over the datasheet's."""
        acc = float(np.median(np.linalg.norm(self.accel_density, axis=1)))
        gyr = float(np.median(np.linalg.norm(self.gyro_density, axis=1)))
        n = self.noise
        return acc / (np.sqrt(3) * n.accel_noise_density), gyr / (np.sqrt(3) * n.gyro_noise_density)

    def params(self, t0_ns: int, t1_ns: int) -> gtsam.PreintegrationCombinedParams:
        """Preintegration parameters for ``[t0, t1]`` with the densities measured there."""
        acc, gyr = self.densities(t0_ns, t1_ns)
        floor = np.array([self.noise.accel_noise_density] * 3 + [self.noise.gyro_noise_density] * 3)
        ratio = np.concatenate([acc, gyr]) / floor
        key = tuple(round(float(np.log(max(r, 1.0))) / _QUANTUM) for r in ratio)
        found = self._cache.get(key)
        if found is None:
            found = preintegration_params(self.noise)
            q = floor * np.exp(np.array(key) * _QUANTUM)  # key 0: exactly the datasheet value
            found.setAccelerometerCovariance(np.diag(q[:3] ** 2))
            found.setGyroscopeCovariance(np.diag(q[3:] ** 2))
            self._cache[key] = found
        return found
