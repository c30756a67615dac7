"""The learned inertial odometer (paper §III-B.1): two LSTM layers of 64 units and one FC layer.

Input: a window of gravity-aligned IMU samples (linear acceleration without gravity, m/s², and
angular rate, rad/s, both in a heading-normalised frame), ending at the end of the segment.
Output: the segment's 3D translation (m) in that frame and three log-std coefficients ``c``
(covariance ``diag(exp(2c))``, as in TLIO). The model knows nothing about training.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import torch
from torch import nn

INPUT_CHANNELS = 6  # ax, ay, az, gx, gy, gz


@dataclass(frozen=True)
class OdometerConfig:
    """Architecture and input layout; stored in every checkpoint."""

    hidden: int = 64
    layers: int = 2
    rate_hz: float = 100.0  # IMU resampled to this rate
    history_s: float = 1.0  # window length, ending at the segment end
    log_std_min: float = -7.0
    log_std_max: float = 3.0
    #: inputs are divided by these (ax, ay, az, gx, gy, gz) before the LSTM; training sets them
    #: to the data's spread (x and y alike, so a yaw rotation keeps its meaning). Unscaled, the
    #: vertical vibration and the rates are two orders below the horizontal acceleration and
    #: the LSTM barely learns from them.
    input_scale: tuple[float, ...] = (1.0,) * INPUT_CHANNELS

    @property
    def steps(self) -> int:
        """Samples per window."""
        return round(self.history_s * self.rate_hz)

    def to_dict(self) -> dict[str, Any]:
        """Plain fields (JSON-ready)."""
        out = asdict(self)
        out["input_scale"] = [float(v) for v in self.input_scale]
        return out


class InertialOdometer(nn.Module):
    """LSTM(6 → 64) × 2 → Linear(64 → 6)."""

    def __init__(self, config: OdometerConfig | None = None) -> None:
        super().__init__()
        self.config = config or OdometerConfig()
        c = self.config
        self.lstm = nn.LSTM(INPUT_CHANNELS, c.hidden, num_layers=c.layers, batch_first=True)
        self.head = nn.Linear(c.hidden, 6)
        scale = torch.tensor(c.input_scale, dtype=torch.float32)
        self.register_buffer("scale", scale, persistent=False)  # in the config, not the weights

    def forward(self, imu: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``imu`` (B, T, 6) → translation (B, 3) and log-std ``c`` (B, 3)."""
        scale: torch.Tensor = self.scale  # type: ignore[assignment]
        out, _ = self.lstm(imu / scale)  # (B, T, H)
        y = self.head(out[:, -1])  # (B, 6): the state after the last sample
        c = y[:, 3:].clamp(self.config.log_std_min, self.config.log_std_max)
        return y[:, :3], c
