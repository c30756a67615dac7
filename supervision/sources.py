"""What the labeler reads from a log besides the radar: extrinsics, camera, decoded images."""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import cv2
import numpy as np

from shared.geometry import se3_inv
from shared.logs import BODY_FRAME, DriveLog, LogError, RadarFrame
from shared.logs.transforms import resolve
from supervision.errors import SupervisionError
from supervision.optical import shrink


@dataclass(frozen=True, eq=False)
class Camera:
    """What projecting into the images needs."""

    K: np.ndarray
    T_body_camera: np.ndarray
    width: int
    height: int
    t_ns: np.ndarray  # (C,) image stamps


@dataclass(frozen=True, eq=False)
class Rig:
    """The log's extrinsics, and its camera when it has one."""

    T_body_radar: np.ndarray
    camera: Camera | None

    @property
    def T_cam_radar(self) -> np.ndarray:  # noqa: N802 (the DESIGN's T_a_b notation)
        """(4, 4) radar → camera optical frame (identity without a camera)."""
        if self.camera is None:
            return np.eye(4)
        return se3_inv(self.camera.T_body_camera) @ self.T_body_radar


def rig_of(log: DriveLog) -> Rig:
    """Extrinsics and camera of ``log``; a log without any image is camera-less, not an error."""
    radar_frame = log.radar[0].frame_id
    T_body_radar = resolve(log.static_transforms, BODY_FRAME, radar_frame)
    if T_body_radar is None:
        raise SupervisionError(f"{log.path}: no transform {BODY_FRAME}->{radar_frame} in tf_static")
    if not log.images:
        return Rig(T_body_radar, None)
    try:
        cal = log.calibration
    except LogError:
        return Rig(T_body_radar, None)
    t = np.array([im.t_ns for im in log.images], np.int64)
    cam = Camera(cal.camera.K, cal.T_body_camera, cal.camera.width, cal.camera.height, t)
    return Rig(T_body_radar, cam)


def clean_points(frame: RadarFrame) -> np.ndarray:
    """(N, 5) float32 points with finite x, y, z, v_r (a missing rcs becomes 0)."""
    pts = np.array(frame.points, np.float32)
    keep = np.isfinite(pts[:, :4]).all(axis=1)
    pts = pts[keep]
    pts[~np.isfinite(pts[:, 4]), 4] = 0.0
    return pts


class Images:
    """Decoded grayscale images, their texture masks and their copies shrunk for the optical
    flow by index (undecodable → None), the ``keep`` most recently used kept.

    Consecutive radar pairs share an image, so each is decoded (masked, shrunk) once however
    many pairs use it, while a long log's decoded images do not all stay in memory at once.
    """

    def __init__(
        self, log: DriveLog, gradient_min: float = 4.0, window_px: int = 15, keep: int = 4
    ) -> None:
        self._log = log
        self._gradient_min, self._window = gradient_min, window_px
        self._keep = keep
        self._cache: OrderedDict[int, np.ndarray | None] = OrderedDict()
        self._texture: OrderedDict[int, np.ndarray | None] = OrderedDict()
        self._shrunk: OrderedDict[int, np.ndarray | None] = OrderedDict()
        self._shares: dict[int, float] = {}  # textured share of each image (a float each)
        self.decoded = 0  # decodes so far (a dropped image asked again is decoded again)

    def gray(self, k: int) -> np.ndarray | None:
        if k not in self._cache:
            try:
                image: np.ndarray | None = self._log.images[k].decode(grayscale=True)
            except LogError:
                image = None
            self.decoded += 1
            _remember(self._cache, k, image, self._keep)
        self._cache.move_to_end(k)
        return self._cache[k]

    def texture(self, k: int) -> np.ndarray | None:
        """(H, W) bool: pixels with some image gradient within ``window_px`` (None: no image)."""
        if k not in self._texture:
            gray = self.gray(k)
            mask = None if gray is None else texture_mask(gray, self._gradient_min, self._window)
            _remember(self._texture, k, mask, self._keep)
        self._texture.move_to_end(k)
        return self._texture[k]

    def textured_share(self, k: int) -> float | None:
        """The share of image ``k``'s pixels that :meth:`texture` marks (None: no image)."""
        if k not in self._shares:
            mask = self.texture(k)
            if mask is None:
                return None
            # the mask's mean, counted by OpenCV (the same float, without a float64 pass)
            self._shares[k] = cv2.countNonZero(mask.view(np.uint8)) / mask.size
        return self._shares[k]

    def shrunk(self, k: int, factor: int) -> np.ndarray | None:
        """Image ``k`` shrunk by ``factor`` (:func:`supervision.optical.shrink`; the one factor
        a log's images are asked at)."""
        if factor == 1:
            return self.gray(k)
        if k not in self._shrunk:
            gray = self.gray(k)
            _remember(self._shrunk, k, None if gray is None else shrink(gray, factor), self._keep)
        self._shrunk.move_to_end(k)
        return self._shrunk[k]


def _remember(
    cache: OrderedDict[int, np.ndarray | None], k: int, value: np.ndarray | None, keep: int
) -> None:
    """Put ``value`` at ``k`` in ``cache``, dropping the least recently used past ``keep``."""
    cache[k] = value
    while len(cache) > keep:
        cache.popitem(last=False)


def texture_mask(gray: np.ndarray, gradient_min: float, window_px: int) -> np.ndarray:
    """Where optical flow can be trusted at all: near pixels whose smoothed gradient is above
    ``gradient_min`` (3×3 Sobel units). A smoke-blinded or overexposed stretch is flat, and flat
    image gives zero flow where the scene moved, which would look like a moving object."""
    smooth = cv2.GaussianBlur(gray, (5, 5), 0)
    # 16-bit integer gradients as float: the integers OpenCV's float Sobel of an 8-bit image
    # gives too, at a fraction of its cost
    gx = cv2.Sobel(smooth, cv2.CV_16S, 1, 0, ksize=3).astype(np.float32)
    gy = cv2.Sobel(smooth, cv2.CV_16S, 0, 1, ksize=3).astype(np.float32)
    strong = (cv2.magnitude(gx, gy) > gradient_min).astype(np.uint8)
    kernel = np.ones((window_px, window_px), np.uint8)
    return cv2.dilate(strong, kernel).astype(bool)
