"""Dense optical flow between two camera frames and the projection of radar points into them."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from shared.geometry import transform_points

MIN_DEPTH_M = 0.5


@dataclass(frozen=True, eq=False)
class DenseFlow:
    """Flow image 1 → 2 and 2 → 1 (H, W, 2) px; the forward–backward check is made per sample."""

    forward: np.ndarray
    backward: np.ndarray
    fb_max_px: float
    texture1: np.ndarray | None = None  # (H, W) bool: where image 1 has texture (None: all)
    texture2: np.ndarray | None = None

    def sample(self, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flow (N, 2) at pixels ``uv`` (nearest pixel) and whether it is valid (N,).

        Valid: inside image 1, the flow lands inside image 2, the backward flow there
        (bilinear) brings it back within ``fb_max_px``, and both ends are textured. Checking
        only the sampled pixels, not the whole image, is what makes this cheap.
        """
        h, w = self.forward.shape[:2]
        ij = np.round(uv).astype(np.int64)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        out = np.full((len(uv), 2), np.nan)
        ok = np.zeros(len(uv), bool)
        x, y = ij[inside, 0], ij[inside, 1]
        fwd = self.forward[y, x].astype(np.float64)
        out[inside] = fwd
        x2, y2 = x + fwd[:, 0], y + fwd[:, 1]
        lands = (x2 >= 0) & (x2 < w) & (y2 >= 0) & (y2 < h)
        back = bilinear(self.backward, x2[lands], y2[lands])
        closes = np.zeros(len(x), bool)
        closes[lands] = np.linalg.norm(fwd[lands] + back, axis=1) < self.fb_max_px
        if self.texture1 is not None:
            closes &= self.texture1[y, x]
        if self.texture2 is not None:
            xi = np.clip(np.round(x2), 0, w - 1).astype(np.int64)
            yi = np.clip(np.round(y2), 0, h - 1).astype(np.int64)
            closes &= self.texture2[yi, xi]
        ok[np.flatnonzero(inside)] = closes
        return out, ok


def bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(N, C) values of an (H, W, C) image at float pixels (edges clamped, as cv2.remap)."""
    h, w = image.shape[:2]
    x0 = np.clip(np.floor(x).astype(np.int64), 0, w - 1)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, h - 1)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    ax, ay = (x - x0)[:, None], (y - y0)[:, None]
    top = image[y0, x0] * (1 - ax) + image[y0, x1] * ax
    bottom = image[y1, x0] * (1 - ax) + image[y1, x1] * ax
    return np.asarray(top * (1 - ay) + bottom * ay, np.float64)


PRESETS = {"ultrafast": 0, "fast": 1, "medium": 2}  # cv2.DISOPTICAL_FLOW_PRESET_*


def dense_flow(
    gray1: np.ndarray,
    gray2: np.ndarray,
    fb_max_px: float,
    preset: str = "medium",
    finest_scale: int | None = None,
) -> DenseFlow:
    """DIS optical flow both ways (``finest_scale``: the preset's finest pyramid level if None)."""
    dis = cv2.DISOpticalFlow_create(PRESETS[preset])  # type: ignore[attr-defined]
    if finest_scale is not None:
        dis.setFinestScale(finest_scale)
    fwd = dis.calc(gray1, gray2, None)  # (H, W, 2) float32
    bwd = dis.calc(gray2, gray1, None)
    return DenseFlow(fwd, bwd, fb_max_px)


def project(K: np.ndarray, T_cam_x: np.ndarray, xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of points ``xyz`` (frame x) and their depth (N,) in the camera."""
    cam = transform_points(T_cam_x, xyz.astype(np.float64))  # (N, 3)
    z = cam[:, 2]
    uv = (cam @ K.T)[:, :2] / np.maximum(z, 1e-6)[:, None]
    return uv, z


def in_image(uv: np.ndarray, z: np.ndarray, width: int, height: int) -> np.ndarray:
    """(N,) points in front of the camera and inside the image."""
    return (
        (z > MIN_DEPTH_M)
        & (uv[:, 0] >= 0)
        & (uv[:, 0] < width)
        & (uv[:, 1] >= 0)
        & (uv[:, 1] < height)
    )
