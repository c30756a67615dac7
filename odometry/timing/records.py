"""What the offset estimators return: one estimate per sensor and the pair the labeler applies."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

TIME_OFFSETS_SCHEMA_VERSION = 1


@dataclass(frozen=True)
class OffsetEstimate:
    """One sensor's time offset against the IMU: ``stamp − IMU time of the same instant``.

    Attributes:
        offset_ns: the estimate (positive: the sensor's stamps are late).
        std_ns: its standard error from the cost's curvature (inf when undetermined).
        observable: True when the data tell the offset: enough samples, a minimum inside the
            bound and ``std_ns`` within the caller's limit.
        samples: residual blocks used (frame pairs, radar scans) after outlier rejection.
        excitation: RMS of what carries the information (change of angular rate between frame
            pairs, rad/s; change of acceleration between scan pairs, m/s²).
        reason: why it is not observable ("" when it is).
    """

    offset_ns: int
    std_ns: float
    observable: bool
    samples: int
    excitation: float
    reason: str = ""

    def applied_ns(self) -> int:
        """The offset to compensate: the estimate when observable, else 0."""
        return self.offset_ns if self.observable else 0

    def to_json(self) -> dict[str, Any]:
        """Milliseconds, rounded, for command output and shard metadata."""
        return {
            "offset_ms": round(self.offset_ns / 1e6, 3),
            "std_ms": round(self.std_ns / 1e6, 3) if self.std_ns < float("inf") else None,
            "observable": self.observable,
            "samples": self.samples,
            "excitation": round(self.excitation, 5),
            "reason": self.reason,
        }


@dataclass(frozen=True)
class TimeOffsets:
    """Both sensors' offsets against the IMU; the radar-camera offset is their difference."""

    camera: OffsetEstimate
    radar: OffsetEstimate
    schema_version: int = TIME_OFFSETS_SCHEMA_VERSION

    @property
    def radar_camera_ns(self) -> int:
        """Radar stamp minus camera stamp of the same instant, as applied."""
        return self.radar.applied_ns() - self.camera.applied_ns()

    def to_json(self) -> dict[str, Any]:
        """The record as JSON-ready values (ms)."""
        return {
            "schema_version": self.schema_version,
            "camera_imu": self.camera.to_json(),
            "radar_imu": self.radar.to_json(),
            "applied_camera_ms": round(self.camera.applied_ns() / 1e6, 3),
            "applied_radar_ms": round(self.radar.applied_ns() / 1e6, 3),
            "radar_camera_ms": round(self.radar_camera_ns / 1e6, 3),
        }


def unobservable(reason: str, samples: int = 0, excitation: float = 0.0) -> OffsetEstimate:
    """An estimate the data cannot give."""
    return OffsetEstimate(0, float("inf"), False, samples, excitation, reason)
