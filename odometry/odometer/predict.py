"""Running a trained odometer on a log: translations and covariances in the world frame."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from odometry.odometer.calibration import VarianceCalibration
from odometry.odometer.checkpoint import load_checkpoint
from odometry.odometer.inputs import build_segments
from odometry.odometer.model import InertialOdometer, OdometerConfig
from shared.logs import ImuSeries


@dataclass(frozen=True)
class OdometerOutput:
    """Per segment between consecutive keyframes ``t_ns[i] → t_ns[i + 1]``.

    Attributes:
        t_ns: (S + 1,) boundaries.
        translation: (S, 3) world-frame translation of the body, m.
        covariance: (S, 3, 3) its covariance, m².
        usable: (S,) False where the window reached before the IMU's start.
    """

    t_ns: np.ndarray
    translation: np.ndarray
    covariance: np.ndarray
    usable: np.ndarray


class Odometer:
    """A loaded odometer; its covariances carry the checkpoint's calibration (factor 1 if none)."""

    def __init__(
        self,
        model: InertialOdometer,
        meta: dict[str, Any] | None = None,
        calibration: VarianceCalibration | None = None,
    ) -> None:
        self.model = model.eval()
        self.meta = meta or {}
        self.calibration = calibration or VarianceCalibration.from_meta(self.meta)

    @property
    def config(self) -> OdometerConfig:
        """The model's architecture and input layout."""
        return self.model.config

    def predict(self, imu: ImuSeries, key_t_ns: np.ndarray, key_T: np.ndarray) -> OdometerOutput:
        """Translations between consecutive keyframes, using their orientations for the input."""
        seg = build_segments(imu, key_t_ns, key_T, self.model.config)
        with torch.no_grad():
            parts = [
                self.model(torch.from_numpy(seg.imu[i : i + 512])) for i in range(0, len(seg), 512)
            ]
        t_hat = torch.cat([p[0] for p in parts]).numpy().astype(np.float64)
        c = torch.cat([p[1] for p in parts]).numpy().astype(np.float64)
        R = seg.heading
        translation = np.einsum("sij,sj->si", R, t_hat)
        var = np.exp(2.0 * c) * np.asarray(self.calibration.variance_scale)
        covariance = np.einsum("sij,sj,skj->sik", R, var, R)
        return OdometerOutput(seg.t_ns, translation, covariance, seg.valid)


def load_odometer(path: Path) -> Odometer:
    """Load a checkpoint directory written by ``visc train odometer``.

    Raises:
        OdometerCheckpointError: not a complete odometer checkpoint.
    """
    model, meta = load_checkpoint(Path(path))
    return Odometer(model, meta)
