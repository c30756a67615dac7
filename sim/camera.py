"""The camera: one rendered frame becomes a JPEG, a dynamic mask and the targets it shows.

The radiometry happens in the fragment shader (see ``shaders/camera_frag.glsl``): Lambert shading
of the texture, smoke as Koschmieder's law ``I = J t + A (1 - t)``, ``t = exp(-beta d)`` with the
extinction ``beta`` modulated +-45 % by drifting wisps, and an exposure gain for low light.
Here Gaussian sensor noise of ``read_noise / sqrt(light)`` DN is added (low light needs more
gain, so more noise), the frame is JPEG-encoded, and the per-pixel instance ids give the dynamic
mask and the list of visible targets.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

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
) -> CameraFrame:
    """Render, encode and label one frame at capture time ``t`` (s)."""
    drift = (0.011 * t, 0.007 * t)  # wisps drift with a light breeze
    image = renderer.camera(
        T_world_cam,
        config.intrinsics(),
        config.near_m,
        config.far_m,
        actor_poses,
        beta=smoke.extinction,
        airlight=smoke.airlight,
        gain=config.light,
        drift=drift,
        with_depth=with_depth,
    )
    counts = np.bincount(image.ids.ravel(), minlength=len(target_lut))
    visible = np.flatnonzero((counts >= MIN_TARGET_PIXELS) & target_lut).astype(np.int32)
    rgb = add_noise(image.rgb, config.read_noise / np.sqrt(config.light), seed)
    if config.blacked_out(t):  # opt-in darkness: nothing reaches the sensor, noise clipped at 0
        rgb = np.zeros_like(rgb)
    return CameraFrame(encode_jpeg(rgb, config.jpeg_quality), moving_lut[image.ids], visible, image)
