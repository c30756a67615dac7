"""Image bombs: a few KB of JPEG or PNG whose header claims a huge picture is refused before
OpenCV allocates it (a 4 KB JPEG claiming 20000 x 20000 pixels took 2.3 GB to decode)."""

from __future__ import annotations

import struct
import zlib

import cv2
import numpy as np
import pytest

from shared.errors import InvalidInputError
from shared.logs import ImageFrame, LogError
from shared.logs.pixels import MAX_IMAGE_PIXELS, image_size

PICTURE = (np.random.default_rng(0).random((48, 64, 3)) * 255).astype(np.uint8)


def encoded(ext: str) -> bytes:
    ok, data = cv2.imencode(ext, PICTURE)
    assert ok
    return data.tobytes()


def jpeg_claiming(width: int, height: int) -> bytes:
    """A real small JPEG whose frame header (SOF) is patched to claim ``width`` x ``height``."""
    data = bytearray(encoded(".jpg"))
    at = 2
    while data[at + 1] not in (0xC0, 0xC1, 0xC2):
        at += 2 + struct.unpack_from(">H", data, at + 2)[0]
    struct.pack_into(">HH", data, at + 5, height, width)
    return bytes(data)


def png_claiming(width: int, height: int) -> bytes:
    """A real small PNG whose IHDR is patched to claim ``width`` x ``height`` (CRC fixed)."""
    data = bytearray(encoded(".png"))
    struct.pack_into(">II", data, 16, width, height)
    struct.pack_into(">I", data, 29, zlib.crc32(bytes(data[12:29])))
    return bytes(data)


@pytest.mark.parametrize(
    ("data", "size"),
    [(encoded(".jpg"), (64, 48)), (encoded(".png"), (64, 48))],
    ids=["jpeg", "png"],
)
def test_the_size_of_a_real_image_is_read_from_its_header(data: bytes, size: tuple) -> None:
    assert image_size(data) == size
    assert ImageFrame(0, "jpeg", data).decode().shape == (48, 64, 3)


@pytest.mark.parametrize(
    "data", [jpeg_claiming(20000, 20000), png_claiming(20000, 20000)], ids=["jpeg", "png"]
)
def test_an_image_claiming_400_megapixels_is_refused_before_decoding(data: bytes) -> None:
    assert len(data) < 10_000
    with pytest.raises(LogError, match=r"claims 20000 x 20000 pixels, over the") as err:
        ImageFrame(7, "jpeg", data).decode()
    assert isinstance(err.value, InvalidInputError)
    assert "image at t_ns=7" in str(err.value)


def test_an_image_just_within_the_bound_is_not_refused_for_its_size() -> None:
    side = int(MAX_IMAGE_PIXELS**0.5)
    assert image_size(jpeg_claiming(side, side)) == (side, side)


@pytest.mark.parametrize(
    "data",
    [
        b"",
        b"\xff\xd8",  # a JPEG start, nothing else
        b"\xff\xd8\xff\xda\x00\x02",  # scan data before any frame header
        b"\xff\xd8\xff\xc0\x00\x11\x08\x00\x00\x00\x40",  # height 0 (set later by DNL)
        b"\x89PNG\r\n\x1a\n\x00\x00\x00\x0dIHDR",  # a PNG cut inside its header
        b"BM" + bytes(60),  # BMP: OpenCV would decode it, a camera topic never carries it
        bytes(100),
    ],
    ids=["empty", "soi_only", "sos_first", "dnl_height", "png_cut", "bmp", "zeros"],
)
def test_an_image_whose_size_cannot_be_read_is_undecodable(data: bytes) -> None:
    with pytest.raises(LogError, match="image at t_ns=3"):
        ImageFrame(3, "jpeg", data).decode()
