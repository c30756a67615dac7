"""The log an import writes: the contract's topics and frames, a time window, strictly
increasing stamps per stream, and the static transforms written once at the start."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from shared.logs.records import CameraInfo, ImuSample
from shared.logs.topics import BODY_FRAME, CAMERA_FRAME, RADAR_FRAME
from shared.logs.transforms import StaticTransform
from shared.logs.writer import LogWriter

_NS = 1_000_000_000


class TimeWindow:
    """``[first + start, first + start + duration)`` where ``first`` is the first stamp seen."""

    def __init__(self, start_s: float, duration_s: float | None) -> None:
        self._start_ns = round(start_s * _NS)
        self._duration_ns = None if duration_s is None else round(duration_s * _NS)
        self.first_ns: int | None = None

    def begin(self, t_ns: int) -> None:
        """Anchor the window on a source's first stamp (the earliest of its streams)."""
        self.first_ns = t_ns if self.first_ns is None else min(self.first_ns, t_ns)

    def holds(self, t_ns: int) -> bool:
        if self.first_ns is None:
            self.first_ns = t_ns
        lo = self.first_ns + self._start_ns
        return t_ns >= lo and (self._duration_ns is None or t_ns < lo + self._duration_ns)


class ImportedLog:
    """A LogWriter fed by an importer; counts what it drops and writes calibration first.

    The static transforms (body→camera, body→radar, where known) and the one CameraInfo are
    written at the first message's stamp, before it.
    """

    def __init__(
        self,
        path: Path,
        window: TimeWindow,
        metadata: dict[str, str],
        T_body_camera: np.ndarray | None = None,
        T_body_radar: np.ndarray | None = None,
        camera: CameraInfo | None = None,
    ) -> None:
        self.writer = LogWriter(path, metadata=metadata)
        self.window = window
        self.dropped: Counter[str] = Counter()
        self._last: dict[str, int] = {}
        self._calibration = (T_body_camera, T_body_radar, camera)
        self._started = False
        self.start_ns = 0
        self.end_ns = 0

    def _admit(self, role: str, t_ns: int) -> bool:
        if t_ns <= 0:
            self.dropped[f"{role}:no_stamp"] += 1
            return False
        if not self.window.holds(t_ns):
            return False
        if t_ns <= self._last.get(role, -1):
            self.dropped[f"{role}:out_of_order"] += 1
            return False
        if not self._started:
            self._start(t_ns)
        self._last[role] = t_ns
        self.end_ns = max(self.end_ns, t_ns)
        return True

    def _start(self, t_ns: int) -> None:
        self._started = True
        self.start_ns = t_ns
        T_camera, T_radar, camera = self._calibration
        transforms = [
            StaticTransform(BODY_FRAME, child, T)
            for child, T in ((CAMERA_FRAME, T_camera), (RADAR_FRAME, T_radar))
            if T is not None
        ]
        if transforms:
            self.writer.write_tf_static(t_ns, transforms)
        if camera is not None:
            self.writer.write_camera_info(t_ns, camera)

    def write_imu(self, sample: ImuSample) -> None:
        if self._admit("imu", sample.t_ns):
            self.writer.write_imu(sample.t_ns, sample.accel, sample.gyro, sample.orientation)

    def write_image(self, t_ns: int, data: bytes, format: str) -> None:
        if self._admit("image", t_ns):
            self.writer.write_image(t_ns, data, format)

    def write_radar(self, t_ns: int, points: np.ndarray) -> None:
        if self._admit("radar", t_ns):
            finite = np.isfinite(points).all(axis=1)
            if not finite.all():
                self.dropped["radar:non_finite_points"] += int((~finite).sum())
            self.writer.write_radar(t_ns, points[finite])

    def close(self) -> None:
        self.writer.close()
