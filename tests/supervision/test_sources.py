"""The labeler's decoded-image cache: each image decoded once while it is in use, and only the
most recently used kept."""

from __future__ import annotations

import numpy as np

from shared.logs import read_log
from supervision.optical import shrink
from supervision.sources import Images, texture_mask
from tests.supervision.drives import Drive


def test_an_image_in_use_is_decoded_once_and_equals_a_fresh_decode(drive: Drive) -> None:
    log = read_log(drive.mcap)
    images = Images(log, keep=2)
    for k in (0, 1, 1, 0, 1):  # two consecutive pairs' images, asked again and again
        got = images.gray(k)
        assert got is not None
        np.testing.assert_array_equal(got, log.images[k].decode(grayscale=True))
    assert images.texture(0) is not None
    assert images.texture(1) is not None
    assert images.decoded == 2


def test_only_the_most_recently_used_images_stay(drive: Drive) -> None:
    log = read_log(drive.mcap)
    images = Images(log, keep=2)
    for k in range(5):
        images.texture(k)
    assert images.decoded == 5
    images.gray(4)
    images.gray(3)
    assert images.decoded == 5  # the last two are kept
    images.gray(0)
    assert images.decoded == 6  # an older one was dropped: decoded again
    first = Images(log).texture(0)
    again = images.texture(0)
    assert first is not None
    assert again is not None
    np.testing.assert_array_equal(again, first)


def test_shrunk_copies_and_textured_shares_are_made_once_per_image(drive: Drive) -> None:
    log = read_log(drive.mcap)
    images = Images(log, keep=2)
    for k in (0, 1, 1, 0):
        small = images.shrunk(k, 4)
        gray = log.images[k].decode(grayscale=True)
        assert small is not None
        np.testing.assert_array_equal(small, shrink(gray, 4))
        mask = texture_mask(gray, 4.0, 15)
        assert images.textured_share(k) == float(mask.mean())
    assert images.decoded == 2
    assert images.shrunk(0, 1) is images.gray(0)  # factor 1: the image itself


def test_images_a_front_end_decoded_are_not_decoded_again_and_give_the_same_masks(
    drive: Drive,
) -> None:
    log = read_log(drive.mcap)
    fresh = Images(log, keep=2)
    images = Images(log, keep=4)
    handing = images.handing(log, lambda shape: 4)
    assert [im.t_ns for im in handing.images] == [im.t_ns for im in log.images]
    for k in (0, 2):  # a front end decodes some images first (and in colour: nothing handed)
        handing.images[k].decode(grayscale=True)
    handing.images[1].decode()
    for k in (0, 1, 2, 0):
        assert images.shape(k) == log.images[k].decode(grayscale=True).shape
        for got, want in (
            (images.texture(k), fresh.texture(k)),
            (images.shrunk(k, 4), fresh.shrunk(k, 4)),
        ):
            assert got is not None
            assert want is not None
            assert got.dtype == want.dtype
            np.testing.assert_array_equal(got, want)
        assert images.textured_share(k) == fresh.textured_share(k)
    assert images.decoded == 1  # image 1 only: 0 and 2 were handed over
    small = Images(log, keep=1)
    small.take(0, log.images[0].decode(grayscale=True), 4)
    for k in (0, 1, 0):  # handed out once: image 0 asked again after it was dropped is decoded
        got, want = small.texture(k), fresh.texture(k)
        assert got is not None
        assert want is not None
        np.testing.assert_array_equal(got, want)
    assert small.decoded == 2
