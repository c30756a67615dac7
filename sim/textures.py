"""Procedural, tileable textures: asphalt with markings, facades, foliage, indoor surfaces.

Every layer is a 512x512 RGB image drawn from a fixed seed (textures never vary between drives;
the scene's layout does), tileable because noise is made in the Fourier domain and patterns
repeat with the tile. They carry enough high-contrast corners (joints, window frames, bricks,
lettering, book spines) for corner tracking at the distances the camera sees them.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import cv2
import numpy as np

SIZE = 512
U8 = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
F32 = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy

# Metres one tile covers (u, v) where a layer is mapped by world size.
TILE_M: dict[str, tuple[float, float]] = {
    "asphalt": (4.0, 4.0),
    "road": (14.0, 12.0),
    "sidewalk": (3.0, 3.0),
    "curb": (2.0, 0.3),
    "brick": (8.0, 7.0),
    "concrete_facade": (9.0, 7.0),
    "glass_facade": (6.0, 8.0),
    "roof": (6.0, 6.0),
    "grass": (5.0, 5.0),
    "bark": (1.0, 2.0),
    "foliage": (3.0, 3.0),
    "metal": (1.0, 2.0),
    "car_body": (1.0, 1.0),
    "car_glass": (1.0, 1.0),
    "car_end": (1.8, 0.75),
    "clothing": (1.0, 1.0),
    "crosswalk": (4.0, 3.0),
    "floor_tiles": (2.4, 2.4),
    "indoor_wall": (8.0, 4.0),
    "ceiling": (2.4, 2.4),
    "wood": (1.2, 1.2),
    "shelf": (2.0, 2.0),
    "concrete": (2.0, 3.0),
    "fabric": (1.0, 1.0),
    "sign": (1.0, 1.0),
    "skin": (1.0, 1.0),
}


def _noise(rng: np.random.Generator, beta: float = 2.0, size: int = SIZE) -> F32:
    """Tileable fractal noise in [0, 1] with a 1/f^beta power spectrum."""
    f = np.fft.fftfreq(size)
    r = np.hypot(f[:, None], f[None, :])
    r[0, 0] = 1.0
    spec = (rng.normal(size=(size, size)) + 1j * rng.normal(size=(size, size))) / r ** (beta / 2)
    spec[0, 0] = 0.0
    img = np.real(np.fft.ifft2(spec))
    img = (img - img.min()) / (np.ptp(img) + 1e-12)
    return img.astype(np.float32)


def _shade(base: tuple[int, int, int], field: F32, amount: float) -> F32:
    """An RGB image of colour ``base`` modulated by ``field`` (0..1)."""
    col = np.asarray(base, dtype=np.float32)[None, None, :]
    return col * (1.0 + amount * (field[..., None] - 0.5))


def _text(img: F32, word: str, org: tuple[int, int], scale: float, thick: int) -> None:
    """White lettering drawn in place (OpenCV draws text on 8-bit images only)."""
    canvas = np.zeros(img.shape[:2], dtype=np.uint8)
    cv2.putText(canvas, word, org, cv2.FONT_HERSHEY_DUPLEX, scale, 255, thick)
    img[canvas > 127] = 248.0


def _finish(img: F32) -> U8:
    return np.clip(img, 0, 255).astype(np.uint8)


def _asphalt(rng: np.random.Generator) -> F32:
    grain = rng.random((SIZE, SIZE)).astype(np.float32)
    img = _shade((72, 72, 74), 0.6 * _noise(rng, 2.2) + 0.4 * grain, 0.55)
    spots = rng.random((SIZE, SIZE)) > 0.985
    img[spots] *= 1.6
    for _ in range(6):  # tar repair lines
        p = rng.integers(0, SIZE, 2)
        q = p + rng.integers(-160, 160, 2)
        cv2.line(img, tuple(int(v) for v in p), tuple(int(v) for v in q), (35, 35, 37), 3)
    return img


def _road(rng: np.random.Generator) -> F32:
    img = _asphalt(rng)
    px = SIZE / 14.0  # across: 14 m kerb to kerb, u = 0.5 is the centre line
    white = (225, 225, 220)
    for off in (-3.5, 3.5):  # lane / bike-lane lines
        x = int(SIZE / 2 + off * px)
        img[:, x - 2 : x + 3] = white
    for off in (-5.0, 5.0):  # parking lane boundary, short dashes
        x = int(SIZE / 2 + off * px)
        for k in range(4):
            y0 = k * SIZE // 4
            img[y0 : y0 + 20, x - 1 : x + 2] = white
    x = SIZE // 2
    for k in range(2):  # centre line: 3 m dashes every 6 m
        y0 = k * SIZE // 2
        img[y0 : y0 + SIZE // 4, x - 3 : x + 3] = white
    return img


def _crosswalk(rng: np.random.Generator) -> F32:
    img = _asphalt(rng)
    for k in range(4):
        x0 = k * SIZE // 4
        img[30:-30, x0 + 10 : x0 + 70] = (230, 230, 225)
    return img


def _tiles(
    rng: np.random.Generator, n: int, base: tuple[int, int, int], joint: int, spread: float
) -> F32:
    img = _shade(base, 0.5 * _noise(rng, 1.6) + 0.5 * rng.random((SIZE, SIZE)), 0.35)
    step = SIZE // n
    for i in range(n):
        for j in range(n):
            img[i * step : (i + 1) * step, j * step : (j + 1) * step] *= 1.0 + rng.normal(0, spread)
    for k in range(n):
        img[k * step : k * step + joint, :] *= 0.55
        img[:, k * step : k * step + joint] *= 0.55
    return img


def _windows(
    img: F32,
    rng: np.random.Generator,
    cols: int,
    rows: int,
    frame: tuple[int, ...],
    margin: float = 0.22,
) -> F32:
    cw, rh = SIZE // cols, SIZE // rows
    for r in range(rows):
        for c in range(cols):
            x0, y0 = c * cw + int(margin * cw), r * rh + int(0.25 * rh)
            x1, y1 = (c + 1) * cw - int(margin * cw), (r + 1) * rh - int(0.2 * rh)
            cv2.rectangle(img, (x0 - 5, y0 - 5), (x1 + 5, y1 + 5), frame, -1)
            tone = rng.uniform(25, 80)
            glass = np.linspace(tone * 1.8, tone, y1 - y0, dtype=np.float32)[:, None, None]
            img[y0:y1, x0:x1] = glass * np.array([0.8, 0.95, 1.15], dtype=np.float32)
            xm = (x0 + x1) // 2
            img[y0:y1, xm - 2 : xm + 2] = frame
            ym = y0 + (y1 - y0) // 3
            img[ym - 2 : ym + 2, x0:x1] = frame
            if rng.random() < 0.5:  # blinds / curtains
                h = int(rng.uniform(0.1, 0.6) * (y1 - y0))
                img[y0 : y0 + h, x0 + 3 : x1 - 3] = rng.uniform(150, 230)
    return img


def _brick(rng: np.random.Generator) -> F32:
    img = _shade((150, 72, 52), _noise(rng, 1.2), 0.3)
    bh, bw = 8, 32
    for r in range(SIZE // bh):
        off = (r % 2) * bw // 2
        img[r * bh : r * bh + 1, :] = (185, 180, 170)
        for c in range(-1, SIZE // bw + 1):
            x = c * bw + off
            if 0 <= x < SIZE:
                img[r * bh : (r + 1) * bh, x : x + 1] = (185, 180, 170)
            img[r * bh + 1 : (r + 1) * bh, max(x + 1, 0) : max(min(x + bw, SIZE), 0)] *= (
                rng.uniform(0.8, 1.2)
            )
    return _windows(img, rng, 2, 2, (225, 222, 210))


def _concrete_facade(rng: np.random.Generator) -> F32:
    img = _shade((178, 172, 160), _noise(rng, 1.8), 0.35)
    for k in range(0, SIZE, SIZE // 6):
        img[:, k : k + 2] *= 0.7
    return _windows(img, rng, 3, 2, (90, 90, 95), margin=0.15)


def _glass_facade(rng: np.random.Generator) -> F32:
    sky = _noise(rng, 2.6)
    img = _shade((70, 95, 120), sky, 0.9)
    for k in range(0, SIZE, SIZE // 4):
        img[:, k : k + 6] = (60, 62, 66)
    for k in range(0, SIZE, SIZE // 4):
        img[k : k + 8, :] = (60, 62, 66)
    return img


def _foliage(rng: np.random.Generator) -> F32:
    n = 0.5 * _noise(rng, 1.0) + 0.5 * _noise(rng, 2.5)
    img = _shade((58, 98, 42), n, 1.1)
    dark = rng.random((SIZE, SIZE)) > 0.9
    img[dark] *= 0.45
    return img


def _bark(rng: np.random.Generator) -> F32:
    n = _noise(rng, 2.0)
    streak = np.repeat(rng.random((1, SIZE)), SIZE, 0).astype(np.float32)
    return _shade((92, 70, 52), 0.5 * n + 0.5 * streak, 0.8)


def _car_body(rng: np.random.Generator) -> F32:
    img = _shade((200, 200, 200), _noise(rng, 3.0), 0.15)
    img[:, SIZE // 2 - 2 : SIZE // 2 + 2] *= 0.3  # door seams
    img[SIZE // 3 : SIZE // 3 + 3, :] *= 0.4
    cv2.rectangle(img, (40, 300), (120, 330), (40, 40, 40), -1)  # handles / badges
    cv2.rectangle(img, (300, 300), (380, 330), (40, 40, 40), -1)
    cv2.rectangle(img, (0, 420), (SIZE, 470), (30, 30, 30), -1)  # sill
    return img


def _car_end(rng: np.random.Generator) -> F32:
    """Front/back of a car body: lamps, grille, number plate (u across the car's width)."""
    img = _shade((200, 200, 200), _noise(rng, 3.0), 0.15)
    cv2.rectangle(img, (20, 60), (110, 150), (250, 250, 235), -1)  # lamps
    cv2.rectangle(img, (402, 60), (492, 150), (250, 250, 235), -1)
    cv2.rectangle(img, (20, 60), (110, 150), (60, 60, 60), 4)
    cv2.rectangle(img, (402, 60), (492, 150), (60, 60, 60), 4)
    cv2.rectangle(img, (150, 80), (362, 170), (35, 35, 38), -1)  # grille
    for x in range(160, 362, 22):
        cv2.line(img, (x, 84), (x, 166), (90, 90, 95), 3)
    cv2.rectangle(img, (186, 230), (326, 290), (240, 240, 240), -1)  # plate
    _text(img, "VS 42", (196, 276), 1.2, 3)
    img[230:290][img[230:290].mean(-1) > 245] = (20, 20, 20)
    cv2.rectangle(img, (0, 400), (SIZE, 470), (30, 30, 30), -1)  # bumper
    return img


def _car_glass(rng: np.random.Generator) -> F32:
    img = _shade((200, 200, 200), _noise(rng, 3.0), 0.1)
    cv2.rectangle(img, (30, 40), (240, 470), (38, 44, 52), -1)
    cv2.rectangle(img, (272, 40), (482, 470), (38, 44, 52), -1)
    img[40:470, 30:482] *= 0.6 + 0.8 * _noise(rng, 2.8)[40:470, 30:482, None]
    return img


def _clothing(rng: np.random.Generator) -> F32:
    img = _shade((200, 200, 200), 0.5 * _noise(rng, 1.5) + 0.5 * rng.random((SIZE, SIZE)), 0.4)
    for k in range(0, SIZE, 64):  # stripes / folds
        img[k : k + 10, :] *= 0.6
    return img


def _wall(rng: np.random.Generator) -> F32:
    img = _shade((214, 208, 196), _noise(rng, 2.0), 0.15)
    img[-30:, :] = (90, 84, 78)  # skirting board
    cv2.rectangle(img, (40, 120), (150, 512), (120, 86, 60), -1)  # a door
    cv2.rectangle(img, (52, 132), (138, 300), (140, 104, 74), 3)
    cv2.circle(img, (135, 330), 6, (200, 190, 150), -1)
    for k in range(5):  # posters and notice boards with lettering
        x0, y0 = int(rng.integers(190, 420)), int(rng.integers(60, 330))
        w, h = int(rng.integers(40, 90)), int(rng.integers(50, 120))
        color = tuple(float(c) for c in rng.integers(30, 230, 3))
        cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), color, -1)
        cv2.rectangle(img, (x0, y0), (x0 + w, y0 + h), (40, 40, 40), 2)
        _text(img, "VISC"[k % 4] + str(k), (x0 + 5, y0 + h // 2), 0.7, 2)
    return img


def _ceiling(rng: np.random.Generator) -> F32:
    img = _tiles(rng, 4, (226, 226, 222), 3, 0.02)
    img[20:108, 20:108] = (255, 252, 240)  # a light panel
    return img


def _wood(rng: np.random.Generator) -> F32:
    rings = np.sin(np.linspace(0, 60 * np.pi, SIZE))[None, :] * 0.5 + 0.5
    n = 0.6 * rings.astype(np.float32) + 0.4 * _noise(rng, 2.0)
    img = _shade((150, 104, 64), n, 0.5)
    for k in range(0, SIZE, 128):
        img[:, k : k + 3] *= 0.5
    return img


def _shelf(rng: np.random.Generator) -> F32:
    img = _shade((120, 90, 60), _noise(rng, 2.0), 0.2)
    for r in range(4):
        y1 = (r + 1) * SIZE // 4 - 10
        x = 0
        while x < SIZE:
            w = int(rng.integers(8, 24))
            h = int(rng.integers(60, 110))
            color = tuple(float(c) for c in rng.integers(25, 230, 3))
            cv2.rectangle(img, (x, y1 - h), (x + w - 2, y1), color, -1)
            x += w
        img[y1 : y1 + 10, :] = (90, 66, 44)
    return img


def _concrete(rng: np.random.Generator) -> F32:
    img = _shade((160, 158, 152), 0.6 * _noise(rng, 1.8) + 0.4 * rng.random((SIZE, SIZE)), 0.35)
    for k in range(0, SIZE, 128):
        img[k : k + 2, :] *= 0.6
    for _ in range(40):
        x, y = rng.integers(0, SIZE, 2)
        cv2.circle(img, (int(x), int(y)), int(rng.integers(2, 5)), (110, 108, 104), -1)
    return img


def _sign(rng: np.random.Generator) -> F32:
    img = np.full((SIZE, SIZE, 3), 240.0, dtype=np.float32)
    cv2.rectangle(img, (16, 16), (496, 496), (30, 80, 170), -1)
    cv2.rectangle(img, (40, 40), (472, 472), (245, 245, 245), 8)
    for k, word in enumerate(("MAIN", "ST 12", "EXIT")):
        _text(img, word, (70, 160 + 120 * k), 2.4, 6)
    return img


def _grass(rng: np.random.Generator) -> F32:
    img = _shade((82, 112, 50), 0.5 * _noise(rng, 1.4) + 0.5 * rng.random((SIZE, SIZE)), 0.7)
    soil = _noise(rng, 2.0) > 0.7
    img[soil] = img[soil] * 0.3 + np.array([110, 90, 60], dtype=np.float32) * 0.7
    return img


def _roof(rng: np.random.Generator) -> F32:
    return _shade((96, 92, 90), 0.5 * _noise(rng, 1.5) + 0.5 * rng.random((SIZE, SIZE)), 0.5)


def _metal(rng: np.random.Generator) -> F32:
    streak = np.repeat(rng.random((1, SIZE)), SIZE, 0).astype(np.float32)
    img = _shade((150, 152, 156), 0.7 * streak + 0.3 * _noise(rng, 2.5), 0.3)
    for k in range(0, SIZE, 170):
        img[k : k + 6, :] *= 0.5
    return img


def _fabric(rng: np.random.Generator) -> F32:
    weave = (np.indices((SIZE, SIZE)).sum(0) % 8 < 4).astype(np.float32)
    return _shade((200, 200, 200), 0.3 * weave + 0.7 * _noise(rng, 1.5), 0.35)


def _skin(rng: np.random.Generator) -> F32:
    img = _shade((196, 160, 130), _noise(rng, 2.0), 0.2)
    img[: SIZE // 3] = _shade((50, 38, 30), _noise(rng, 1.0), 0.3)[: SIZE // 3]  # hair
    return img


_MAKERS: dict[str, Callable[[np.random.Generator], F32]] = {
    "asphalt": _asphalt,
    "road": _road,
    "sidewalk": lambda r: _tiles(r, 2, (168, 164, 156), 4, 0.06),
    "curb": lambda r: _tiles(r, 4, (140, 138, 134), 3, 0.05),
    "brick": _brick,
    "concrete_facade": _concrete_facade,
    "glass_facade": _glass_facade,
    "roof": _roof,
    "grass": _grass,
    "bark": _bark,
    "foliage": _foliage,
    "metal": _metal,
    "car_body": _car_body,
    "car_glass": _car_glass,
    "car_end": _car_end,
    "clothing": _clothing,
    "crosswalk": _crosswalk,
    "floor_tiles": lambda r: _tiles(r, 4, (190, 182, 168), 3, 0.08),
    "indoor_wall": _wall,
    "ceiling": _ceiling,
    "wood": _wood,
    "shelf": _shelf,
    "concrete": _concrete,
    "fabric": _fabric,
    "sign": _sign,
    "skin": _skin,
}
LAYERS: tuple[str, ...] = tuple(_MAKERS)


def layer(name: str) -> int:
    """Index of a texture layer by name."""
    return LAYERS.index(name)


@lru_cache(maxsize=1)
def texture_stack() -> U8:
    """All layers as one (L, 512, 512, 3) uint8 array, drawn once per process."""
    out = np.empty((len(LAYERS), SIZE, SIZE, 3), dtype=np.uint8)
    for i, name in enumerate(LAYERS):
        out[i] = _finish(_MAKERS[name](np.random.default_rng([2024, i])))
    out.setflags(write=False)
    return out


SPARSE_BLUR_PX = 24.0  # Gaussian sigma that wipes a layer's joints, lettering and grain
SPARSE_CONTRAST = 0.0  # what is left of each layer's deviation from its smoothed mean


@lru_cache(maxsize=1)
def sparse_texture_stack() -> U8:
    """:func:`texture_stack` with smooth surfaces (``CameraConfig.sparse_texture``): every
    layer its own mean colour, so corners remain only where geometry makes them (outlines,
    material boundaries, shading of faces)."""
    rich = texture_stack().astype(np.float32)
    out = np.empty_like(rich)
    for i, img in enumerate(rich):
        pad = int(3 * SPARSE_BLUR_PX)  # wrap-padded so the layer stays tileable
        wide = np.pad(img, ((pad, pad), (pad, pad), (0, 0)), mode="wrap")
        smooth = cv2.GaussianBlur(wide, (0, 0), SPARSE_BLUR_PX)[pad:-pad, pad:-pad]
        mean = img.reshape(-1, 3).mean(0)
        out[i] = mean + SPARSE_CONTRAST * (smooth - mean)
    result = np.clip(np.rint(out), 0, 255).astype(np.uint8)
    result.setflags(write=False)
    return result
