"""What the labeler reads from a log besides the radar: extrinsics, camera, decoded images."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, replace

import cv2
import numpy as np

from shared.geometry import se3_inv
from shared.logs import BODY_FRAME, DriveLog, ImageFrame, LogError, RadarFrame
from shared.logs.pixels import MAX_IMAGE_PIXELS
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
    An image decoded before, by the KLT front end of a log from :meth:`handing`, is not decoded
    again: what the extraction needs of it (its texture mask, bit-packed, its textured share and
    its copy shrunk for the optical flow, about 57 KB of a 640 × 480 image's 307 KB) was taken
    from that decode, and each is handed out once (asked again later, the image is decoded).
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
        self._shapes: dict[int, tuple[int, int]] = {}  # (H, W) of the images handed over
        self._packed: dict[int, np.ndarray] = {}  # handed-over texture masks, bit-packed
        self._small: dict[int, tuple[int, np.ndarray]] = {}  # handed-over (factor, shrunk)
        self.decoded = 0  # decodes so far (a dropped image asked again is decoded again)

    def handing(self, log: DriveLog, factor_of: Callable[[tuple[int, int]], int]) -> DriveLog:
        """``log`` (this one's log, or its images re-stamped) whose images' grayscale decodes
        also hand this cache what it will need of them (:meth:`take`; ``factor_of``: the flow's
        shrink factor for an image shape), for a front end that decodes them first."""

        def take(k: int, gray: np.ndarray) -> None:
            self.take(k, gray, factor_of((int(gray.shape[0]), int(gray.shape[1]))))

        images: list[ImageFrame] = [_Handing(im.t_ns, im.format, im.data, im.frame_id, k, take)
                                    for k, im in enumerate(log.images)]  # fmt: skip
        return replace(log, images=images)

    def take(self, k: int, gray: np.ndarray, factor: int) -> None:
        """Keep image ``k``'s texture mask (bit-packed), textured share and copy shrunk by
        ``factor`` from a decode made elsewhere (``factor`` 1: nothing, the flow needs the
        image itself)."""
        if factor == 1 or gray.ndim != 2 or k in self._shapes:
            return
        mask = texture_mask(gray, self._gradient_min, self._window)
        self._shapes[k] = (int(gray.shape[0]), int(gray.shape[1]))
        self._packed[k] = np.packbits(mask)
        self._shares.setdefault(k, float(mask.mean()))
        self._small[k] = (factor, shrink(gray, factor))

    def shape(self, k: int) -> tuple[int, ...] | None:
        """(H, W) of image ``k`` (None: undecodable), without decoding one handed over."""
        if k in self._shapes:
            return self._shapes[k]
        gray = self.gray(k)
        return None if gray is None else gray.shape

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
            packed = self._packed.pop(k, None)
            mask: np.ndarray | None = None
            if packed is not None:
                h, w = self._shapes[k]
                mask = np.unpackbits(packed, count=h * w).reshape(h, w).view(bool)
            elif (gray := self.gray(k)) is not None:
                mask = texture_mask(gray, self._gradient_min, self._window)
            _remember(self._texture, k, mask, self._keep)
        self._texture.move_to_end(k)
        return self._texture[k]

    def textured_share(self, k: int) -> float | None:
        """The share of image ``k``'s pixels that :meth:`texture` marks (None: no image)."""
        if k not in self._shares:
            mask = self.texture(k)
            if mask is None:
                return None
            self._shares[k] = float(mask.mean())
        return self._shares[k]

    def shrunk(self, k: int, factor: int) -> np.ndarray | None:
        """Image ``k`` shrunk by ``factor`` (:func:`supervision.optical.shrink`; the one factor
        a log's images are asked at)."""
        if factor == 1:
            return self.gray(k)
        if k not in self._shrunk:
            kept = self._small.pop(k, None)
            if kept is not None and kept[0] == factor:
                small: np.ndarray | None = kept[1]
            else:
                gray = self.gray(k)
                small = None if gray is None else shrink(gray, factor)
            _remember(self._shrunk, k, small, self._keep)
        self._shrunk.move_to_end(k)
        return self._shrunk[k]


@dataclass(frozen=True, eq=False)
class _Handing(ImageFrame):
    """An image whose grayscale decodes are also handed on (``hand(index, gray)``)."""

    index: int = -1
    hand: Callable[[int, np.ndarray], None] | None = None

    def decode(self, grayscale: bool = False, max_pixels: int = MAX_IMAGE_PIXELS) -> np.ndarray:
        image = super().decode(grayscale, max_pixels)
        if grayscale and self.hand is not None:
            self.hand(self.index, image)
        return image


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
    gx = cv2.Sobel(smooth, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(smooth, cv2.CV_32F, 0, 1, ksize=3)
    strong = (cv2.magnitude(gx, gy) > gradient_min).astype(np.uint8)
    kernel = np.ones((window_px, window_px), np.uint8)
    return cv2.dilate(strong, kernel).astype(bool)
