"""The camera: one rendered frame becomes a JPEG, a dynamic mask and the targets it shows.

The radiometry happens in the fragment shader (see ``shaders/camera_frag.glsl``): Lambert shading
of the texture, smoke as Koschmieder's law ``I = J t + A (1 - t)``, ``t = exp(-beta d)`` with the
extinction ``beta`` modulated +-45 % by drifting wisps, and an exposure gain for low light.
Here Gaussian sensor noise of ``read_noise / sqrt(light)`` DN is added (low light needs more
gain, so more noise), the frame is JPEG-encoded, and the per-pixel instance ids give the dynamic
mask and the list of visible targets.

Opt-in lens and shutter traits (all off by default, so a default frame is unchanged):

- **Rolling shutter** (``readout_s`` > 0): the rows are read top to bottom over ``readout_s``,
  centred on the capture time (the stamp and the truth's ``camera_pose`` are the middle row's).
  The frame is rendered ``shutter_bands`` times, each band of rows at its own read time (the
  camera and the actors where they were then), and the bands are stacked.
- **Motion blur** (``exposure_s`` > 0): each row integrates light over ``exposure_s`` centred
  on its read time, as the mean of ``blur_samples`` renders spread over the exposure.
- **Lens distortion** (``distortion``: plumb_bob ``k1, k2, p1, p2, k3``): a pinhole frame of a
  wider field (focal length scaled by :func:`render_scale`, the same principal point) is
  rendered and resampled so that a point at undistorted normalised coordinates ``x`` lands at
  pixel ``K distort(x, D)``, as OpenCV's model says; ``camera_info`` carries ``D``. The dynamic
  mask and the visible targets are the distorted frame's; the depth sensor samples the pinhole
  render (its ``depth_K`` says so).

With a rolling shutter or blur, each band's ids (mask, targets) and depth buffer are those of
its middle exposure sample.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from shared.geometry import undistort_points
from sim.config import CameraConfig, SmokeConfig
from sim.renderer import CameraImage, Renderer

MIN_TARGET_PIXELS = 50  # a target counts as visible in a frame from this many pixels


@dataclass(frozen=True)
class CameraFrame:
    """What one camera capture produces."""

    jpeg: bytes
    dynamic_mask: NDArray[np.bool_]  # (H, W) pixels of actors moving at capture time
    visible_targets: NDArray[np.int32]  # instance ids of targets with >= MIN_TARGET_PIXELS
    image: CameraImage


def encode_jpeg(rgb: NDArray[np.uint8], quality: int) -> bytes:
    """Baseline JPEG of an RGB image."""
    ok, buf = cv2.imencode(
        ".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, quality]
    )
    if not ok:  # pragma: no cover - OpenCV encodes any uint8 RGB image
        raise RuntimeError("JPEG encoding failed")
    return buf.tobytes()


NOISE_BANK = 4  # pre-drawn noise frames, each used at a random offset


@lru_cache(maxsize=2)
def _noise_bank(
    height: int, width: int, sigma: float
) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """Positive and negative parts of rounded N(0, sigma) noise, 64 px larger than a frame."""
    rng = np.random.default_rng(4321)
    n = np.round(rng.normal(0.0, sigma, (NOISE_BANK, height + 64, width + 64, 3)))
    return np.clip(n, 0, 255).astype(np.uint8), np.clip(-n, 0, 255).astype(np.uint8)


def add_noise(rgb: NDArray[np.uint8], sigma: float, seed: int) -> NDArray[np.uint8]:
    """``rgb`` plus Gaussian noise (saturating), a different draw for every ``seed``."""
    if sigma <= 0:
        return rgb
    h, w = rgb.shape[:2]
    pos, neg = _noise_bank(h, w, round(sigma, 3))
    k, dy, dx = seed % NOISE_BANK, (seed // NOISE_BANK) % 64, (seed // (NOISE_BANK * 64)) % 64
    window = np.s_[k, dy : dy + h, dx : dx + w]
    return np.asarray(cv2.subtract(cv2.add(rgb, pos[window]), neg[window]))


#: Camera pose and actor poses ``dt`` seconds after the capture time (rolling shutter, blur).
ViewAt = Callable[[float], tuple[NDArray[np.float64], dict[int, NDArray[np.float64]]]]


def distorted(config: CameraConfig) -> bool:
    """Whether the lens has distortion."""
    return any(config.distortion)


def render_scale(config: CameraConfig) -> float:
    """Focal-length scale of the pinhole render that covers the distorted frame (1: none)."""
    if not distorted(config):
        return 1.0
    w, h = config.width, config.height
    u = np.concatenate([np.arange(w), np.arange(w), np.zeros(h), np.full(h, w - 1.0)])
    v = np.concatenate([np.zeros(w), np.full(w, h - 1.0), np.arange(h), np.arange(h)])
    xy = _undistort(np.stack([u, v], -1), config)
    K = config.intrinsics()
    reach = np.max(np.abs(xy) * np.diag(K)[:2] / K[:2, 2])  # 1: the border exactly
    return float(min(1.0, 0.98 / reach))


def render_camera(config: CameraConfig) -> CameraConfig:
    """The pinhole camera actually rendered (wider when the lens distorts)."""
    scale = render_scale(config)
    if scale == 1.0:
        return config
    return config.model_copy(update={"fx": config.fx * scale, "fy": config.fy * scale})


def _undistort(pixels: NDArray[np.float64], config: CameraConfig) -> NDArray[np.float64]:
    """(N, 2) distorted pixels to undistorted normalised coordinates (OpenCV's iteration)."""
    return undistort_points(pixels, config.intrinsics(), config.distortion)


@lru_cache(maxsize=4)
def _distortion_maps(config: CameraConfig) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """For every distorted pixel, where to sample the pinhole render (x map, y map)."""
    w, h = config.width, config.height
    uu, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    xy = _undistort(np.stack([uu.ravel(), vv.ravel()], -1), config)
    Kr = render_camera(config).intrinsics()
    px = xy @ Kr[:2, :2].T + Kr[:2, 2]
    return (
        px[:, 0].reshape(h, w).astype(np.float32),
        px[:, 1].reshape(h, w).astype(np.float32),
    )


def distort(image: CameraImage, config: CameraConfig) -> CameraImage:
    """The distorted frame seen through ``config``'s lens from a pinhole render of
    :func:`render_camera` (colour bilinear, ids nearest; the depth buffer stays pinhole)."""
    mx, my = _distortion_maps(config)
    rgb = cv2.remap(image.rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    h, w = image.ids.shape
    iy = np.clip(np.rint(my), 0, h - 1).astype(np.intp)
    ix = np.clip(np.rint(mx), 0, w - 1).astype(np.intp)
    return replace(image, rgb=np.asarray(rgb), ids=image.ids[iy, ix])


def read_offsets(config: CameraConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Read time of each row band and the sample offsets of the exposure (s, from capture)."""
    bands = config.shutter_bands if config.readout_s > 0 else 1
    band_t = ((np.arange(bands) + 0.5) / bands - 0.5) * config.readout_s
    samples = config.blur_samples if config.exposure_s > 0 else 1
    sample_t = ((np.arange(samples) + 0.5) / samples - 0.5) * config.exposure_s
    return band_t, sample_t


def _render(
    renderer: Renderer,
    config: CameraConfig,
    smoke: SmokeConfig,
    view: tuple[NDArray[np.float64], dict[int, NDArray[np.float64]]],
    t: float,
    with_depth: bool,
    rows: tuple[int, int] | None = None,
) -> CameraImage:
    camera = render_camera(config)
    return renderer.camera(
        view[0],
        camera.intrinsics(),
        config.near_m,
        config.far_m,
        view[1],
        beta=smoke.extinction,
        airlight=smoke.airlight,
        gain=config.light,
        drift=(0.011 * t, 0.007 * t),  # wisps drift with a light breeze
        with_depth=with_depth,
        rows=rows,
    )


def _exposed(
    renderer: Renderer,
    config: CameraConfig,
    smoke: SmokeConfig,
    view_at: ViewAt,
    t: float,
    with_depth: bool,
) -> CameraImage:
    """A rolling-shutter and/or blurred frame: each band of rows drawn at its read time (only
    those rows), the mean of renders over its exposure; a band's ids and depth are those of
    its middle exposure sample."""
    band_t, sample_t = read_offsets(config)
    h, w = config.height, config.width
    edges = np.round(np.linspace(0, h, len(band_t) + 1)).astype(int)
    rgb = np.zeros((h, w, 3), np.float32)
    ids = np.zeros((h, w), np.int32)
    depth = np.ones((h, w), np.float32) if with_depth else None
    last: CameraImage | None = None
    for b, tb in enumerate(band_t):
        band = (int(edges[b]), int(edges[b + 1]))
        rows = slice(*band)
        for s, ts in enumerate(sample_t):
            dt = float(tb + ts)
            keep = s == len(sample_t) // 2
            last = _render(
                renderer,
                config,
                smoke,
                view_at(dt),
                t + dt,
                with_depth and keep,
                band if len(band_t) > 1 else None,
            )
            rgb[rows] += last.rgb[rows].astype(np.float32) / len(sample_t)
            if keep:
                ids[rows] = last.ids[rows]
                if depth is not None and last.depth_buffer is not None:
                    depth[rows] = last.depth_buffer[rows]
    if last is None:  # pragma: no cover - read_offsets gives at least one band and sample
        raise RuntimeError("no exposure samples")
    rgb8 = np.clip(np.rint(rgb), 0, 255).astype(np.uint8)
    return replace(last, rgb=rgb8, ids=ids, depth_buffer=depth)


def capture(
    renderer: Renderer,
    T_world_cam: NDArray[np.float64],
    config: CameraConfig,
    smoke: SmokeConfig,
    actor_poses: dict[int, NDArray[np.float64]],
    moving_lut: NDArray[np.bool_],
    target_lut: NDArray[np.bool_],
    *,
    seed: int,
    t: float,
    with_depth: bool,
    view_at: ViewAt | None = None,
) -> CameraFrame:
    """Render, encode and label one frame at capture time ``t`` (s).

    ``view_at`` gives the views at other read times; it is needed (and used) only with a
    rolling shutter or motion blur.
    """
    if (config.readout_s > 0 or config.exposure_s > 0) and view_at is not None:
        image = _exposed(renderer, config, smoke, view_at, t, with_depth)
    else:
        image = _render(renderer, config, smoke, (T_world_cam, actor_poses), t, with_depth)
    if distorted(config):
        image = distort(image, config)
    counts = np.bincount(image.ids.ravel(), minlength=len(target_lut))
    visible = np.flatnonzero((counts >= MIN_TARGET_PIXELS) & target_lut).astype(np.int32)
    rgb = add_noise(image.rgb, config.read_noise / np.sqrt(config.light), seed)
    if config.blacked_out(t):  # opt-in darkness: nothing reaches the sensor, noise clipped at 0
        rgb = np.zeros_like(rgb)
    return CameraFrame(encode_jpeg(rgb, config.jpeg_quality), moving_lut[image.ids], visible, image)
