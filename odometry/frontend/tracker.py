"""KLT feature tracking (OpenCV) with outlier rejection, giving the back end's feature frames.

Per frame: pyramidal Lucas–Kanade from the previous frame, a backward track that must land
within ``fb_threshold_px`` of where it started (forward–backward check), a fundamental-matrix
RANSAC on the survivors (features that do not move with the static scene fail it), and removal
of features inside a caller's *dynamic mask* (image regions of moving objects, e.g. from radar
Doppler). New corners (Shi–Tomasi) top the count back up to ``max_features``, kept
``min_distance_px`` apart and out of the mask; they are searched on a half-size copy of the
image (the corner search over the whole image was the front end's largest cost), tracking stays
on the full image. A frame identical to the previous one (a frozen
camera) yields no features, so the back end treats it as blind instead of as a standstill.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from odometry.frontend.errors import FrontendInputError
from odometry.vio.records import FeatureFrame
from shared.geometry import undistort_points
from shared.logs import CameraInfo


class TrackerParams(BaseModel):
    """Tuning of the tracker."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    max_features: int = Field(150, ge=8, description="features kept per frame")
    min_distance_px: float = Field(20.0, gt=0, description="minimum spacing of features")
    quality: float = Field(0.01, gt=0, lt=1, description="Shi–Tomasi quality level")
    window_px: int = Field(
        15, ge=5, description="LK window side (15: as accurate as 21 on development drives)"
    )
    pyramid_levels: int = Field(3, ge=0)
    fb_threshold_px: float = Field(1.0, gt=0, description="forward–backward error allowed")
    backward_levels: int | None = Field(
        None,
        ge=0,
        description=(
            "pyramid levels of the backward track, started at each feature's previous position "
            "(the answer a consistent track gives back) instead of searched for from its new "
            "one; None: the forward track's levels and no start (the default). 0 costs about a "
            "third of the backward track and changes trajectories: opt-in, not the labeler's"
        ),
    )
    ransac_threshold_px: float = Field(1.0, gt=0, description="epipolar distance allowed")
    redetect_below: float = Field(
        0.85, gt=0, le=1, description="detect new corners when fewer than this share remain"
    )
    border_px: int = Field(8, ge=0, description="no features this close to the image edge")
    detect_downscale: int = Field(
        2,
        ge=1,
        le=4,
        description=(
            "find new corners on the tracked image shrunk by this factor (area average); "
            "2: a tenth of the corner search's time, trajectories as accurate"
        ),
    )
    downscale: int = Field(
        1,
        ge=1,
        le=4,
        description=(
            "track on the image shrunk by this factor (area average); window_px and "
            "pyramid_levels are of the shrunk image, every other length of the camera's "
            "(2 lost accuracy on development drives: static label EPE +8 %, ATE +30 %)"
        ),
    )


@dataclass(frozen=True)
class TrackStats:
    """What one call of :meth:`KltTracker.track` did (for logs and tests)."""

    tracked: int
    fb_rejected: int
    ransac_rejected: int
    mask_rejected: int
    detected: int
    frozen: bool


class KltTracker:
    """Tracks features through a sequence of grayscale images of one camera."""

    def __init__(self, camera: CameraInfo, params: TrackerParams | None = None) -> None:
        self.params = params or TrackerParams()
        self.K = np.asarray(camera.K, float)
        self.D = np.asarray(camera.D, float)
        self.size = (int(camera.width), int(camera.height))
        self._prev: np.ndarray | None = None
        self._pts = np.zeros((0, 2), np.float32)  # pixel positions in the previous image
        self._ids = np.zeros(0, np.int64)
        self._next_id = 0
        self.last = TrackStats(0, 0, 0, 0, 0, False)

    def track(
        self, t_ns: int, image: np.ndarray, dynamic: np.ndarray | None = None
    ) -> FeatureFrame:
        """Track into ``image`` (H, W) uint8; ``dynamic`` (H, W) bool marks moving objects.

        Raises:
            FrontendInputError: the image is not a grayscale image of the camera's size.
        """
        if image.ndim != 2 or image.dtype != np.uint8:
            raise FrontendInputError(f"image at t_ns={t_ns}: need (H, W) uint8, got {image.shape}")
        h, w = image.shape
        if (w, h) != self.size and self.size != (0, 0):
            cam_w, cam_h = self.size
            raise FrontendInputError(
                f"image at t_ns={t_ns}: size {w}x{h} is not the camera's {cam_w}x{cam_h}"
            )
        image, dynamic = self._shrunk(image, dynamic)
        h, w = image.shape
        if self._prev is not None and np.array_equal(image, self._prev):
            self.last = TrackStats(0, 0, 0, 0, 0, True)
            return FeatureFrame.empty(t_ns)  # a frozen camera says nothing about motion
        p = self.params
        fb = ransac = masked = 0
        pts, ids = self._pts, self._ids
        if self._prev is not None and len(pts):
            pts, ids, fb = self._flow(self._prev, image, pts, ids)
            pts, ids, ransac = self._epipolar(pts, ids)
        if dynamic is not None and len(pts):
            inside = dynamic[
                pts[:, 1].astype(int).clip(0, h - 1), pts[:, 0].astype(int).clip(0, w - 1)
            ]
            masked = int(inside.sum())
            pts, ids = pts[~inside], ids[~inside]
        detected = 0
        if len(pts) < p.redetect_below * p.max_features:
            new = self._detect(image, pts, dynamic)
            detected = len(new)
            pts = np.vstack([pts, new]).astype(np.float32)
            ids = np.concatenate([ids, np.arange(self._next_id, self._next_id + detected)])
            self._next_id += detected
        self._prev, self._pts, self._ids = image, pts, ids
        self.last = TrackStats(len(pts) - detected, fb, ransac, masked, detected, False)
        return FeatureFrame(t_ns, ids.copy(), self.normalise(self._camera_pixels(pts)))

    def _shrunk(
        self, image: np.ndarray, dynamic: np.ndarray | None
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The image (and mask) the tracker works on: shrunk by ``downscale``."""
        s = self.params.downscale
        if s == 1:
            return image, dynamic
        h, w = image.shape
        small = cv2.resize(image, (w // s, h // s), interpolation=cv2.INTER_AREA)
        if dynamic is not None:  # a pixel is masked where any camera pixel under it is
            full = dynamic[: h // s * s, : w // s * s].astype(np.uint8) * 255
            dynamic = cv2.resize(full, (w // s, h // s), interpolation=cv2.INTER_AREA) > 0
        return small, dynamic

    def _camera_pixels(self, pts: np.ndarray) -> np.ndarray:
        """Positions on the shrunk image → the camera's pixels (pixel centres map to centres)."""
        s = self.params.downscale
        return pts if s == 1 else (pts + 0.5) * s - 0.5

    def normalise(self, pixels: np.ndarray) -> np.ndarray:
        """(N, 2) pixels → undistorted normalised coordinates.

        With a non-zero ``D`` (plumb_bob) the inverse of the distortion is iterated to
        convergence (:func:`shared.geometry.undistort_points`).
        """
        return undistort_points(pixels.reshape(-1, 2), self.K, self.D)

    def _flow(
        self, prev: np.ndarray, image: np.ndarray, pts: np.ndarray, ids: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, int]:
        p = self.params
        lk: dict[str, Any] = {
            "winSize": (p.window_px, p.window_px),
            "maxLevel": p.pyramid_levels,
            "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
        }
        fwd, st1, _ = cv2.calcOpticalFlowPyrLK(prev, image, pts, None, **lk)
        if p.backward_levels is None:
            back, st2, _ = cv2.calcOpticalFlowPyrLK(image, prev, fwd, None, **lk)
        else:  # a consistent track leads back to where it started: begin there, few levels
            lk |= {"maxLevel": p.backward_levels, "flags": cv2.OPTFLOW_USE_INITIAL_FLOW}
            back, st2, _ = cv2.calcOpticalFlowPyrLK(image, prev, fwd, pts.copy(), **lk)
        h, w = image.shape
        b = p.border_px / p.downscale
        ok = (st1.ravel() == 1) & (st2.ravel() == 1)
        ok &= np.linalg.norm(back - pts, axis=1) * p.downscale < p.fb_threshold_px
        ok &= (fwd[:, 0] >= b) & (fwd[:, 0] < w - b) & (fwd[:, 1] >= b) & (fwd[:, 1] < h - b)
        lost = int((st1.ravel() == 1).sum() - ok.sum())
        self._prev_kept = pts[ok]
        return fwd[ok], ids[ok], max(lost, 0)

    def _epipolar(self, pts: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
        """Fundamental-matrix RANSAC between the previous and current positions."""
        prev = self._prev_kept
        if len(pts) < 12:
            return pts, ids, 0
        a = self._undistorted_pixels(prev)
        b = self._undistorted_pixels(pts)
        if np.median(np.linalg.norm(a - b, axis=1)) < 0.5:
            return pts, ids, 0  # no parallax to speak of: F is undetermined, keep everything
        _, inl = cv2.findFundamentalMat(a, b, cv2.FM_RANSAC, self.params.ransac_threshold_px, 0.999)
        if inl is None:
            return pts, ids, 0
        keep = inl.ravel().astype(bool)
        return pts[keep], ids[keep], int((~keep).sum())

    def _undistorted_pixels(self, pixels: np.ndarray) -> np.ndarray:
        xy = self.normalise(self._camera_pixels(pixels))
        return xy * np.diag(self.K)[:2] + self.K[:2, 2]

    def _detect(self, image: np.ndarray, pts: np.ndarray, dynamic: np.ndarray | None) -> np.ndarray:
        p = self.params
        s = p.detect_downscale  # corners found on a shrunk copy, placed back on this image
        h, w = image.shape[0] // s, image.shape[1] // s
        if s > 1:
            image = cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA)
            if dynamic is not None:
                dynamic = dynamic[s // 2 :: s, s // 2 :: s][:h, :w]
        mask = np.zeros(image.shape, np.uint8)
        scale = p.downscale * s  # camera pixels per pixel of the image searched
        b = round(p.border_px / scale)
        mask[b : h - b, b : w - b] = 255
        if dynamic is not None:
            mask[dynamic] = 0
        spacing = p.min_distance_px / scale
        radius = round(spacing)
        for x, y in (pts if s == 1 else (pts + 0.5) / s - 0.5).astype(int):
            cv2.circle(mask, (int(x), int(y)), radius, 0, -1)
        want = p.max_features - len(pts)
        if want <= 0:
            return np.zeros((0, 2), np.float32)
        corners = cv2.goodFeaturesToTrack(image, want, p.quality, spacing, mask=mask, blockSize=7)
        if corners is None:
            return np.zeros((0, 2), np.float32)
        found = corners.reshape(-1, 2)
        return (found if s == 1 else (found + 0.5) * s - 0.5).astype(np.float32)
