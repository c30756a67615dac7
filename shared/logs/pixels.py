"""The pixel size of a compressed image, read from its header before anything is decoded.

A JPEG or PNG says in its first bytes how large a picture it decodes to, and the decoder
allocates that picture first: a 4 KB JPEG claiming 20000 x 20000 pixels takes 2.3 GB. The
camera topic carries ``sensor_msgs/CompressedImage``, which ROS encodes as JPEG or PNG only, so
anything else is refused rather than handed to OpenCV's other decoders.
"""

from __future__ import annotations

import struct
from typing import Final

#: Most pixels a decoded image may have: 8K UHD (7680 x 4320) fits; about 100 MiB as BGR.
MAX_IMAGE_PIXELS: Final = 1 << 25

_PNG: Final = b"\x89PNG\r\n\x1a\n"
#: Markers without a length: TEM and the restart markers.
_STANDALONE: Final = frozenset({0x01, *range(0xD0, 0xD8)})
#: Start-of-frame markers (every coding process; not DHT 0xC4, JPG 0xC8, DAC 0xCC).
_SOF: Final = frozenset(range(0xC0, 0xD0)) - {0xC4, 0xC8, 0xCC}


def image_size(data: bytes | memoryview) -> tuple[int, int]:
    """(width, height) a JPEG or PNG decodes to; ValueError if its header does not say."""
    if data[:2] == b"\xff\xd8":
        return _jpeg_size(data)
    if data[:8] == _PNG:
        if len(data) < 24 or data[12:16] != b"IHDR":
            raise ValueError("PNG without a complete IHDR header")
        width, height = struct.unpack_from(">II", data, 16)
        return _nonzero(width, height)
    raise ValueError("neither a JPEG nor a PNG")


def _jpeg_size(data: bytes | memoryview) -> tuple[int, int]:
    at, end = 2, len(data)
    while at + 4 <= end:
        if data[at] != 0xFF:
            raise ValueError(f"JPEG: no marker at byte {at}")
        marker = data[at + 1]
        if marker == 0xFF:  # a fill byte before the marker
            at += 1
            continue
        if marker in _STANDALONE:
            at += 2
            continue
        if marker in (0xD9, 0xDA):
            raise ValueError("JPEG: the image ends or its scan starts before any frame header")
        if marker in _SOF:
            if at + 9 > end:
                break
            height, width = struct.unpack_from(">HH", data, at + 5)
            return _nonzero(width, height)
        (length,) = struct.unpack_from(">H", data, at + 2)
        if length < 2:
            raise ValueError(f"JPEG: a segment of length {length} at byte {at}")
        at += 2 + length
    raise ValueError("JPEG: cut before its frame header")


def _nonzero(width: int, height: int) -> tuple[int, int]:
    if not width or not height:
        raise ValueError(f"a picture of {width} x {height} pixels")
    return width, height
