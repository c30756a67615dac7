"""Dense optical flow between two camera frames and the projection of radar points into them.

DIS computes its flow at its finest pyramid level (``finest_scale`` 2: a quarter of the image's
width) and then resizes it to the full image, bilinearly. The labeler reads the flow only at the
projected radar points, so here DIS runs on the images shrunk to that level (the same level
images it builds itself: one area-average resize) and the full-resolution field is evaluated at
the sampled pixels only (:func:`resized_at`, the same arithmetic as ``cv2.resize``): the values
are those of DIS on the full images, bit for bit, without the full-size upsampling.

At its finest level DIS smooths over patches of a quarter-size image: a far car a few dozen
pixels wide moves with the static background around it (on the arterial-car training drives the
sampled flow held 0.56-0.83x of movers' true image motion, median per drive). So, where
``refine_win_px`` is set, the sampled flows both ways are refined by Lucas-Kanade on the
full-size images from DIS's values, at the sampled pixels only (:func:`lucas_kanade`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache
from typing import Any

import cv2
import numpy as np

from shared.geometry import transform_points

MIN_DEPTH_M = 0.5
LK_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 10, 0.03)  # iterations, px

#: (N,) row and column indices → (N, C) float32 values of a field at those pixels.
PixelValues = Callable[[np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True, eq=False)
class DenseFlow:
    """Flow image 1 → 2 and 2 → 1 in pixels of the image; the forward–backward check is made
    per sample.

    ``forward`` and ``backward`` are (h, w, 2) fields: the image's own resolution when
    ``image_size`` is None, else the image (``image_size`` = (W, H)) shrunk by ``W // w``,
    resized bilinearly where sampled (as ``cv2.resize`` to (W, H) would, times that factor).
    """

    forward: np.ndarray
    backward: np.ndarray
    fb_max_px: float
    texture1: np.ndarray | None = None  # (H, W) bool: where image 1 has texture (None: all)
    texture2: np.ndarray | None = None
    image_size: tuple[int, int] | None = None
    images: tuple[np.ndarray, np.ndarray] | None = None  # full-size grays 1, 2 (refinement)
    refine_win_px: int | None = None  # Lucas-Kanade window at the samples (None: DIS's flow)

    def sample(
        self, uv: np.ndarray, refine: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """Flow (N, 2) at pixels ``uv`` (nearest pixel) and whether it is valid (N,).

        Valid: inside image 1, the flow lands inside image 2, the backward flow there
        (bilinear) brings it back within ``fb_max_px``, and both ends are textured. With
        ``images`` and ``refine_win_px``, the samples ``refine`` (N,) marks (None: all) take
        Lucas-Kanade's flows both ways from DIS's values. Checking only the sampled pixels, not
        the whole image, is what makes this cheap.
        """
        w, h = self._size()
        ij = np.round(uv).astype(np.int64)
        inside = (ij[:, 0] >= 0) & (ij[:, 0] < w) & (ij[:, 1] >= 0) & (ij[:, 1] < h)
        out = np.full((len(uv), 2), np.nan)
        ok = np.zeros(len(uv), bool)
        x, y = ij[inside, 0], ij[inside, 1]
        fwd = self._values(self.forward)(y, x).astype(np.float64)
        images, win = self.images, self.refine_win_px
        r = np.zeros(len(x), bool)
        if images is not None and win is not None:
            r = np.ones(len(x), bool) if refine is None else np.asarray(refine, bool)[inside]
            fwd[r] = lucas_kanade(images[0], images[1], x[r], y[r], fwd[r], win)
        out[inside] = fwd
        x2, y2 = x + fwd[:, 0], y + fwd[:, 1]
        lands = (x2 >= 0) & (x2 < w) & (y2 >= 0) & (y2 < h)
        back = _bilinear(self._values(self.backward), w, h, x2[lands], y2[lands])
        if images is not None and win is not None and r.any():
            rl = r[lands]
            xb, yb = x2[lands][rl], y2[lands][rl]
            back[rl] = lucas_kanade(images[1], images[0], xb, yb, back[rl], win)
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

    def _size(self) -> tuple[int, int]:
        if self.image_size is not None:
            return self.image_size
        return self.forward.shape[1], self.forward.shape[0]

    def _values(self, field: np.ndarray) -> PixelValues:
        if self.image_size is None:
            return lambda y, x: field[y, x]
        w, h = self.image_size
        factor = np.float32(w // field.shape[1])
        return lambda y, x: resized_at(field, w, h, x, y) * factor


def lucas_kanade(
    gray1: np.ndarray,
    gray2: np.ndarray,
    x: np.ndarray,
    y: np.ndarray,
    start: np.ndarray,
    win_px: int,
) -> np.ndarray:
    """(N, 2) the flow image 1 -> 2 at pixels (``x``, ``y``) refined by Lucas-Kanade on the
    full-size images from ``start`` (N, 2), one level, a ``win_px`` square window; a point
    Lucas-Kanade loses keeps its ``start``."""
    if not len(x):
        return start
    p0 = np.column_stack([x, y]).astype(np.float32)
    p1 = (p0 + start).astype(np.float32)
    got, status, _ = cv2.calcOpticalFlowPyrLK(
        gray1, gray2, p0.reshape(-1, 1, 2), p1.reshape(-1, 1, 2), winSize=(win_px, win_px),
        maxLevel=0, criteria=LK_CRITERIA, flags=cv2.OPTFLOW_USE_INITIAL_FLOW,
    )  # fmt: skip
    flow = got.reshape(-1, 2).astype(np.float64) - p0
    ok = status.reshape(-1).astype(bool) & np.isfinite(flow).all(axis=1)
    return np.where(ok[:, None], flow, start)


def bilinear(image: np.ndarray, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """(N, C) values of an (H, W, C) image at float pixels (edges clamped, as cv2.remap)."""
    h, w = image.shape[:2]
    return _bilinear(lambda yi, xi: image[yi, xi], w, h, x, y)


def _bilinear(at: PixelValues, w: int, h: int, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """:func:`bilinear` of the (h, w) field whose pixels ``at`` gives."""
    x0 = np.clip(np.floor(x).astype(np.int64), 0, w - 1)
    y0 = np.clip(np.floor(y).astype(np.int64), 0, h - 1)
    x1, y1 = np.minimum(x0 + 1, w - 1), np.minimum(y0 + 1, h - 1)
    ax, ay = (x - x0)[:, None], (y - y0)[:, None]
    corners = at(np.concatenate([y0, y0, y1, y1]), np.concatenate([x0, x1, x0, x1]))
    v00, v01, v10, v11 = np.split(corners, 4)  # one lookup: each costs a few array operations
    top = v00 * (1 - ax) + v01 * ax
    bottom = v10 * (1 - ax) + v11 * ax
    return np.asarray(top * (1 - ay) + bottom * ay, np.float64)


def resized_at(
    field: np.ndarray, width: int, height: int, x: np.ndarray, y: np.ndarray
) -> np.ndarray:
    """(N, C) float32: ``cv2.resize(field, (width, height), interpolation=cv2.INTER_LINEAR)`` at
    the integer pixels (``y``, ``x``), without resizing the rest.

    The arithmetic is OpenCV's for float images: source coordinate ``(d + 0.5) / scale - 0.5``
    in float32, a horizontal pass (taps clamped to the edge, the weight of a tap before the
    first column or past the last moved onto it) then a vertical one (taps clamped, weights
    kept), each product and sum rounded to float32.
    """
    x0, x1, a0, a1 = _taps(width, field.shape[1], x, clamp_weights=True)
    y0, y1, b0, b1 = _taps(height, field.shape[0], y, clamp_weights=False)
    f32 = np.float32

    def row(yi: np.ndarray) -> np.ndarray:
        return (field[yi, x0] * a0).astype(f32) + (field[yi, x1] * a1).astype(f32)

    return (row(y0) * b0).astype(f32) + (row(y1) * b1).astype(f32)


def _taps(
    n_dst: int, n_src: int, d: np.ndarray, clamp_weights: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Source taps (N,), (N,) and their float32 weights (N, 1), (N, 1) of destination ``d``."""
    f = ((d + 0.5) * (1.0 / (n_dst / n_src)) - 0.5).astype(np.float32)
    s = np.floor(f).astype(np.int64)
    f = (f - s).astype(np.float32)
    if clamp_weights:
        edge = (s < 0) | (s >= n_src - 1)
        f[edge] = 0
        s = np.where(s < 0, 0, np.minimum(s, n_src - 1))
    s0, s1 = np.clip(s, 0, n_src - 1), np.clip(s + 1, 0, n_src - 1)
    return s0, s1, (np.float32(1) - f)[:, None], f[:, None]


PRESETS = {"ultrafast": 0, "fast": 1, "medium": 2}  # cv2.DISOPTICAL_FLOW_PRESET_*


def _dis(preset: str, finest_scale: int | None) -> Any:  # cv2.DISOpticalFlow
    dis = cv2.DISOpticalFlow_create(PRESETS[preset])  # type: ignore[attr-defined]
    if finest_scale is not None:
        dis.setFinestScale(finest_scale)
    return dis


def finest_factor(shape: tuple[int, ...], preset: str, finest_scale: int | None) -> int:
    """By how much DIS shrinks an image of ``shape`` (H, W) for its finest level: ``2 **
    finest_scale`` where the shrunk image gives DIS the same pyramid (sides divisible by it,
    enough levels above it), else 1 (then DIS runs on the full image)."""
    return _finest_factor(int(shape[0]), int(shape[1]), preset, finest_scale)


@lru_cache(maxsize=16)
def _finest_factor(h: int, w: int, preset: str, finest_scale: int | None) -> int:
    dis = _dis(preset, finest_scale)
    scale = int(dis.getFinestScale())
    factor = 2**scale
    if scale == 0 or h % factor or w % factor:
        return 1
    patch = int(dis.getPatchSize())  # DIS's coarsest level: widest motion a quarter of the image
    coarsest = min(
        int(math.log(max(w, h) / (4.0 * patch)) / math.log(2.0) + 0.5),
        int(math.log(min(w, h) / patch) / math.log(2.0)),
    )
    return factor if coarsest >= scale else 1


def shrink(gray: np.ndarray, factor: int) -> np.ndarray:
    """The image DIS computes its finest level on (area average; ``factor`` 1: itself)."""
    if factor == 1:
        return gray
    h, w = gray.shape[:2]
    return cv2.resize(gray, (w // factor, h // factor), interpolation=cv2.INTER_AREA)


def dense_flow(
    gray1: np.ndarray,
    gray2: np.ndarray,
    fb_max_px: float,
    preset: str = "medium",
    finest_scale: int | None = None,
    image_size: tuple[int, int] | None = None,
) -> DenseFlow:
    """DIS optical flow both ways (``finest_scale``: the preset's finest pyramid level if None).

    ``image_size`` (W, H): ``gray1`` and ``gray2`` are images of that size already shrunk by
    :func:`shrink` with their :func:`finest_factor` (the caller keeps them for the next pair);
    None: they are the full images (shrunk here when DIS allows).
    """
    if image_size is None:
        factor = finest_factor(gray1.shape, preset, finest_scale)
        if factor == 1:
            dis = _dis(preset, finest_scale)
            fwd = dis.calc(gray1, gray2, None)  # (H, W, 2) float32
            return DenseFlow(fwd, dis.calc(gray2, gray1, None), fb_max_px)
        h, w = gray1.shape[:2]
        gray1, gray2, image_size = shrink(gray1, factor), shrink(gray2, factor), (w, h)
    dis = _dis(preset, 0)
    fwd = dis.calc(gray1, gray2, None)  # (h, w, 2) float32, the finest level's
    return DenseFlow(fwd, dis.calc(gray2, gray1, None), fb_max_px, image_size=image_size)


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
