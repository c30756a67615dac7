"""Calibrating the odometer's uncertainty on drives it did not train on.

The log-std head is fitted on the training drives, where the network's error is small; on other
drives the error is larger and the predicted covariance ``Γ`` is overconfident. The fix here is
one variance inflation factor per heading-frame axis, ``k_a = mean(e_a² / σ_a²)`` over the
segments of *calibration* drives (neither training nor evaluation drives), where ``e`` is the
network's translation minus the VIO's and ``σ²`` the predicted variance. With ``Γ_a ← k_a Γ_a``
the normalised innovation squared has its expected value (1 per axis, 3 in all) on those drives.

The reference is the VIO, not ground truth (self-supervised, like training); its own error
(millimetres per segment) is neglected against the network's (centimetres), which makes ``k``
slightly too large, i.e. errs on the side of caution.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from odometry.odometer.errors import OdometerError
from odometry.odometer.inputs import Segments
from odometry.odometer.model import InertialOdometer

CALIBRATION_SCHEMA = 1
MIN_SEGMENTS = 30


@dataclass(frozen=True)
class VarianceCalibration:
    """Variance inflation of the odometer's covariance, per heading-frame axis (x, y, z).

    Attributes:
        variance_scale: (3,) multipliers of the predicted variances.
        segments: calibration segments the fit used.
        nis_before: mean normalised innovation squared (3 dof) before scaling.
        nis_after: the same after scaling (3 by construction on the calibration drives).
        logs: the calibration drives.
    """

    variance_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    segments: int = 0
    nis_before: float = float("nan")
    nis_after: float = float("nan")
    logs: tuple[str, ...] = ()
    schema_version: int = CALIBRATION_SCHEMA

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (stored in ``checkpoint.json`` under ``calibration``)."""
        return {
            "schema_version": self.schema_version,
            "variance_scale": [float(v) for v in self.variance_scale],
            "segments": self.segments,
            "nis_before": self.nis_before,
            "nis_after": self.nis_after,
            "logs": list(self.logs),
        }

    @classmethod
    def from_meta(cls, meta: dict[str, Any]) -> VarianceCalibration:
        """The calibration stored in a checkpoint's metadata; none (factor 1) for old ones."""
        doc = meta.get("calibration")
        if not doc:
            return cls()
        if doc.get("schema_version") != CALIBRATION_SCHEMA or len(doc["variance_scale"]) != 3:
            raise OdometerError(f"checkpoint calibration: unknown layout {doc!r}")
        s = [float(v) for v in doc["variance_scale"]]
        return cls(
            (s[0], s[1], s[2]),
            int(doc.get("segments", 0)),
            float(doc.get("nis_before", float("nan"))),
            float(doc.get("nis_after", float("nan"))),
            tuple(doc.get("logs", ())),
        )


def fit_variance_scale(residual: np.ndarray, variance: np.ndarray) -> np.ndarray:
    """(3,) ``k_a = mean(e_a² / σ_a²)``: the per-axis factor that makes the NIS unbiased.

    Args:
        residual: (N, 3) prediction minus reference.
        variance: (N, 3) predicted variances.

    Raises:
        OdometerError: fewer than ``MIN_SEGMENTS`` rows or non-positive variances.
    """
    residual, variance = np.asarray(residual, float), np.asarray(variance, float)
    if residual.shape != variance.shape or residual.ndim != 2 or residual.shape[1] != 3:
        raise OdometerError(f"calibration: residual {residual.shape} vs variance {variance.shape}")
    if len(residual) < MIN_SEGMENTS:
        raise OdometerError(f"calibration: {len(residual)} segments; need at least {MIN_SEGMENTS}")
    if not (variance > 0).all():
        raise OdometerError("calibration: predicted variances must be positive")
    return np.asarray((residual**2 / variance).mean(axis=0))


def predict_segments(model: InertialOdometer, seg: Segments) -> tuple[np.ndarray, np.ndarray]:
    """Heading-frame translations (S, 3) and variances (S, 3) of the raw network."""
    model.eval()
    with torch.no_grad():
        parts = [model(torch.from_numpy(seg.imu[i : i + 512])) for i in range(0, len(seg), 512)]
    t_hat = torch.cat([p[0] for p in parts]).numpy().astype(np.float64)
    c = torch.cat([p[1] for p in parts]).numpy().astype(np.float64)
    return t_hat, np.exp(2.0 * c)


def calibrate(
    model: InertialOdometer, sets: Sequence[Segments], logs: Sequence[str] = ()
) -> VarianceCalibration:
    """Fit the variance inflation on calibration segments (targets: their VIO translations).

    Raises:
        OdometerError: too few usable segments.
    """
    residuals, variances = [], []
    for seg in sets:
        ok = seg.valid & np.isfinite(seg.target).all(axis=1)
        if not ok.any():
            continue
        t_hat, var = predict_segments(model, seg)
        residuals.append(t_hat[ok] - seg.target[ok])
        variances.append(var[ok])
    if not residuals:
        raise OdometerError("calibration: no usable segments in the calibration drives")
    e, v = np.concatenate(residuals), np.concatenate(variances)
    scale = fit_variance_scale(e, v)
    nis = e**2 / v
    return VarianceCalibration(
        (float(scale[0]), float(scale[1]), float(scale[2])),
        len(e),
        float(nis.sum(axis=1).mean()),
        float((nis / scale).sum(axis=1).mean()),
        tuple(logs),
    )
