"""The synthetic drives' sensor noise shared by the back-end tests."""

from __future__ import annotations

from typing import Any

NOISE: dict[str, Any] = {
    "pixel_sigma": 0.7,
    "accel_noise": 1.7e-3,
    "gyro_noise": 2.4e-4,
    "accel_bias": (0.03, -0.02, 0.04),
    "gyro_bias": (2e-3, -1e-3, 1.5e-3),
    "max_features": 100,
}
#: The same sensor noise without the biases (drives whose tests set the biases themselves).
UNBIASED: dict[str, Any] = {k: NOISE[k] for k in ("pixel_sigma", "accel_noise", "gyro_noise")}
