"""The sensor records a drive log holds: small immutable types with numpy fields.

Arrays are normalised on construction (dtype, contiguity, shape checked) and compared by value,
NaN equal to NaN, so two records are ``==`` when they hold the same numbers.
"""

from __future__ import annotations

import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from shared.logs.errors import LogError
from shared.logs.pixels import MAX_IMAGE_PIXELS, image_size
from shared.logs.topics import BODY_FRAME, CAMERA_FRAME, GNSS_FRAME, RADAR_FRAME

NS_PER_S = 1_000_000_000
RADAR_COLUMNS = ("x", "y", "z", "v_r", "rcs")


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)):
            return False
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    return bool(a == b)


class _Record:
    """Value equality over the dataclass fields, arrays included."""

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_same(getattr(self, f.name), getattr(other, f.name)) for f in fields(self))  # type: ignore[arg-type]

    __hash__ = None  # type: ignore[assignment]

    def _set(self, name: str, value: Any) -> None:
        object.__setattr__(self, name, value)

    def _array(self, name: str, dtype: str, shape: tuple[int | None, ...]) -> np.ndarray:
        value = getattr(self, name)
        try:
            arr = np.ascontiguousarray(value, dtype=dtype)
        except (TypeError, ValueError) as err:
            raise LogError(f"{type(self).__name__}.{name}: {err}") from err
        fits = arr.ndim == len(shape) and all(
            s is None or s == n for s, n in zip(shape, arr.shape, strict=True)
        )
        if not fits:
            want = "x".join("N" if s is None else str(s) for s in shape)
            raise LogError(f"{type(self).__name__}.{name}: shape {arr.shape} is not {want}")
        self._set(name, arr)
        return arr

    def _timestamp(self, name: str = "t_ns") -> None:
        value = getattr(self, name)
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise LogError(f"{type(self).__name__}.{name}: {value!r} is not integer nanoseconds")
        self._set(name, int(value))


@dataclass(frozen=True, eq=False)
class ImuSample(_Record):
    """One IMU reading: specific force (m/s²) and angular rate (rad/s) in the IMU frame."""

    t_ns: int
    accel: np.ndarray  # (3,)
    gyro: np.ndarray  # (3,)
    orientation: np.ndarray | None = None  # (4,) x, y, z, w
    frame_id: str = BODY_FRAME

    def __post_init__(self) -> None:
        self._timestamp()
        self._array("accel", "f8", (3,))
        self._array("gyro", "f8", (3,))
        if self.orientation is not None:
            self._array("orientation", "f8", (4,))


@dataclass(frozen=True, eq=False)
class ImuSeries(_Record):
    """N IMU readings, in log order."""

    t_ns: np.ndarray  # (N,) int64
    accel: np.ndarray  # (N, 3) m/s², specific force
    gyro: np.ndarray  # (N, 3) rad/s
    orientation: np.ndarray | None = None  # (N, 4) x, y, z, w; NaN rows where a sample has none
    frame_id: str = BODY_FRAME

    def __post_init__(self) -> None:
        raw_t = np.asarray(self.t_ns)
        if raw_t.size and raw_t.dtype.kind not in "iu":
            raise LogError(f"ImuSeries.t_ns: dtype {raw_t.dtype} is not integer nanoseconds")
        n = len(self._array("t_ns", "i8", (None,)))
        self._array("accel", "f8", (n, 3))
        self._array("gyro", "f8", (n, 3))
        if self.orientation is not None:
            self._array("orientation", "f8", (n, 4))

    @classmethod
    def empty(cls, frame_id: str = BODY_FRAME) -> ImuSeries:
        """A series of no samples."""
        return cls(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3)), frame_id=frame_id)

    @classmethod
    def from_samples(cls, samples: Iterable[ImuSample]) -> ImuSeries:
        """Stack samples; orientation is None unless some sample has one (NaN rows elsewhere)."""
        items = list(samples)
        if not items:
            return cls.empty()
        orientation = None
        if any(s.orientation is not None for s in items):
            nan = np.full(4, np.nan)
            orientation = np.stack([nan if s.orientation is None else s.orientation for s in items])
        return cls(
            np.array([s.t_ns for s in items], np.int64),
            np.stack([s.accel for s in items]),
            np.stack([s.gyro for s in items]),
            orientation,
            items[0].frame_id,
        )

    def __len__(self) -> int:
        return len(self.t_ns)

    def __iter__(self) -> Iterator[ImuSample]:
        for i in range(len(self)):
            yield self[i]

    def __getitem__(self, i: int) -> ImuSample:
        q = None if self.orientation is None else self.orientation[i]
        if q is not None and np.isnan(q).all():
            q = None
        return ImuSample(int(self.t_ns[i]), self.accel[i], self.gyro[i], q, self.frame_id)

    @property
    def t_s(self) -> np.ndarray:
        """(N,) float64 seconds."""
        return self.t_ns / NS_PER_S

    def as_matrix(self) -> np.ndarray:
        """(N, 7) float64 rows ``[t_s, ax, ay, az, gx, gy, gz]``."""
        return np.column_stack([self.t_s, self.accel, self.gyro])

    def finite_mask(self) -> np.ndarray:
        """(N,) True where accel and gyro are all finite."""
        return np.isfinite(self.accel).all(axis=1) & np.isfinite(self.gyro).all(axis=1)


@dataclass(frozen=True, eq=False)
class RadarFrame(_Record):
    """One 4D radar scan: columns x, y, z (m), v_r (m/s, + = receding), rcs (dBsm).

    ``missing_fields`` names the columns the source cloud did not have; they are NaN.
    """

    t_ns: int
    points: np.ndarray  # (N, 5) float32
    frame_id: str = RADAR_FRAME
    missing_fields: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        self._timestamp()
        self._array("points", "f4", (None, 5))
        self._set("missing_fields", tuple(self.missing_fields))
        unknown = set(self.missing_fields) - set(RADAR_COLUMNS)
        if unknown:
            raise LogError(f"RadarFrame.missing_fields: {sorted(unknown)} are not radar columns")

    def __len__(self) -> int:
        return len(self.points)

    @property
    def xyz(self) -> np.ndarray:
        """(N, 3) positions in the radar frame."""
        return self.points[:, :3]

    @property
    def v_r(self) -> np.ndarray:
        """(N,) radial velocities."""
        return self.points[:, 3]

    @property
    def rcs(self) -> np.ndarray:
        """(N,) radar cross sections."""
        return self.points[:, 4]

    def finite_mask(self) -> np.ndarray:
        """(N,) True where every column the source had is finite."""
        present = [i for i, c in enumerate(RADAR_COLUMNS) if c not in self.missing_fields]
        return np.isfinite(self.points[:, present]).all(axis=1)


@dataclass(frozen=True, eq=False)
class ImageFrame(_Record):
    """One compressed camera image; the bytes are kept and decoded on demand."""

    t_ns: int
    format: str
    data: bytes
    frame_id: str = CAMERA_FRAME

    def __post_init__(self) -> None:
        self._timestamp()
        if not isinstance(self.data, bytes):
            self._set("data", bytes(self.data))

    def decode(self, grayscale: bool = False, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
        """The image as an (H, W, 3) BGR or (H, W) uint8 array; LogError when undecodable.

        Only JPEG and PNG are decoded, and only once their header says the picture has at most
        ``max_pixels`` pixels (nothing is allocated for a larger claim).
        """
        import cv2  # only the consumers of pixels pay for importing OpenCV

        try:
            width, height = image_size(self.data)
        except (ValueError, struct.error) as err:
            raise LogError(f"image at t_ns={self.t_ns} ({self.format}): {err}") from err
        if width * height > max_pixels:
            raise LogError(
                f"image at t_ns={self.t_ns} ({self.format}, {len(self.data)} bytes) claims "
                f"{width} x {height} pixels, over the bound of {max_pixels}"
            )
        flag = cv2.IMREAD_GRAYSCALE if grayscale else cv2.IMREAD_COLOR
        try:
            image = cv2.imdecode(np.frombuffer(self.data, np.uint8), flag)
        except cv2.error as err:
            raise LogError(f"image at t_ns={self.t_ns} ({self.format}): {err}") from err
        if image is None:
            raise LogError(
                f"image at t_ns={self.t_ns} ({self.format}, {len(self.data)} bytes) is undecodable"
            )
        return image


@dataclass(frozen=True, eq=False)
class CameraInfo(_Record):
    """Camera intrinsics; ``R`` defaults to identity and ``P`` to ``[K | 0]``."""

    t_ns: int
    width: int
    height: int
    K: np.ndarray  # (3, 3)
    D: np.ndarray  # (k,)
    distortion_model: str = "plumb_bob"
    frame_id: str = CAMERA_FRAME
    R: np.ndarray | None = None  # (3, 3) rectification
    P: np.ndarray | None = None  # (3, 4) projection
    binning_x: int = 0
    binning_y: int = 0

    def __post_init__(self) -> None:
        self._timestamp()
        for name in ("width", "height", "binning_x", "binning_y"):
            value = getattr(self, name)
            if not isinstance(value, int | np.integer) or not 0 <= value < 2**32:
                raise LogError(f"CameraInfo.{name}: {value!r} is not a uint32")
            self._set(name, int(value))
        K = self._array("K", "f8", (3, 3))
        self._array("D", "f8", (None,))
        if self.R is None:
            self._set("R", np.eye(3))
        self._array("R", "f8", (3, 3))
        if self.P is None:
            self._set("P", np.column_stack([K, np.zeros(3)]))
        self._array("P", "f8", (3, 4))


@dataclass(frozen=True, eq=False)
class GnssFix(_Record):
    """One satellite fix (WGS-84 degrees, metres); ``status`` -1 means no fix."""

    t_ns: int
    latitude: float
    longitude: float
    altitude: float
    covariance: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))  # (3, 3) m², ENU
    covariance_type: int = 0
    status: int = 0
    service: int = 1
    frame_id: str = GNSS_FRAME

    def __post_init__(self) -> None:
        self._timestamp()
        for name in ("latitude", "longitude", "altitude"):
            self._set(name, float(getattr(self, name)))
        self._array("covariance", "f8", (3, 3))
        limits = (("covariance_type", 0, 255), ("status", -128, 127), ("service", 0, 65535))
        for name, low, high in limits:
            value = int(getattr(self, name))
            if not low <= value <= high:
                raise LogError(f"GnssFix.{name}: {value} is out of range")
            self._set(name, value)
