"""Raw sensor_msgs/Image pixels to the compressed image the log carries (PNG or JPEG)."""

from __future__ import annotations

from typing import Any, Final

import numpy as np

from shared.logs.importers.errors import ImportSourceError

# encoding: (channels, numpy dtype, OpenCV conversion to BGR/gray or None)
_LAYOUTS: Final[dict[str, tuple[int, str, str | None]]] = {
    "mono8": (1, "u1", None),
    "8uc1": (1, "u1", None),
    "mono16": (1, "u2", None),
    "16uc1": (1, "u2", None),
    "bgr8": (3, "u1", None),
    "8uc3": (3, "u1", None),
    "rgb8": (3, "u1", "COLOR_RGB2BGR"),
    "bgra8": (4, "u1", "COLOR_BGRA2BGR"),
    "rgba8": (4, "u1", "COLOR_RGBA2BGR"),
    "bayer_rggb8": (1, "u1", "COLOR_BayerRG2BGR"),
    "bayer_bggr8": (1, "u1", "COLOR_BayerBG2BGR"),
    "bayer_gbrg8": (1, "u1", "COLOR_BayerGB2BGR"),
    "bayer_grbg8": (1, "u1", "COLOR_BayerGR2BGR"),
}
ENCODINGS: Final = tuple(_LAYOUTS)


def encode_raw_image(msg: Any, topic: str, image_format: str, max_pixels: int) -> bytes:
    """The pixels of a rosbags ``sensor_msgs/Image`` as PNG or JPEG bytes.

    ImportSourceError for an unknown encoding, a size over ``max_pixels`` or data shorter than
    its rows claim, each checked before any pixel is copied.
    """
    import cv2  # only imports with images pay for OpenCV

    encoding = str(msg.encoding).lower()
    layout = _LAYOUTS.get(encoding)
    if layout is None:
        raise ImportSourceError(
            f"{topic}: unknown image encoding {msg.encoding!r} (known: {', '.join(ENCODINGS)})"
        )
    channels, dtype, conversion = layout
    height, width, step = int(msg.height), int(msg.width), int(msg.step)
    if width * height > max_pixels or width == 0 or height == 0:
        raise ImportSourceError(
            f"{topic}: image of {width} x {height} pixels is empty or over the {max_pixels} bound"
        )
    item = np.dtype(dtype).itemsize
    data = np.asarray(msg.data, np.uint8)
    if step < width * channels * item or data.size < step * height:
        raise ImportSourceError(
            f"{topic}: {data.size} bytes of data, fewer than {height} rows of step {step}"
        )
    rows = data[: step * height].reshape(height, step)[:, : width * channels * item]
    order = ">" if msg.is_bigendian else "<"
    pixels = np.ascontiguousarray(rows).view(order + dtype).reshape(height, width, channels)
    image = pixels[:, :, 0] if channels == 1 else pixels
    if conversion is not None:
        image = cv2.cvtColor(image, getattr(cv2, conversion))
    if image_format == "jpeg":
        if image.dtype != np.uint8:
            image = (image >> 8).astype(np.uint8)
        ok, buf = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 95])
    else:
        ok, buf = cv2.imencode(".png", image.astype(image.dtype.newbyteorder("=")))
    if not ok:
        raise ImportSourceError(f"{topic}: OpenCV could not encode a {encoding} image")
    return bytes(buf)
