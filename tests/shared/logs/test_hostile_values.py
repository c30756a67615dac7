"""Values no sensor sends, as a hostile log carries them: refused as bad input, quietly."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from shared.logs import LogError
from shared.logs.messages import decode_tf, encode_tf
from tests.shared.logs.builders import T0, static_transforms


def test_a_transform_whose_quaternion_overflows_its_norm_is_refused_without_a_warning() -> None:
    data = bytearray(encode_tf(T0, list(static_transforms())))
    good = static_transforms()[0]
    at = bytes(data).find(np.asarray(good.quaternion, "<f8").tobytes())  # x, y, z, w in place
    assert at > 0
    data[at : at + 32] = np.full(4, 1e200, "<f8").tobytes()  # finite, but its norm is not

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # numpy's "overflow encountered" was printed before
        with pytest.raises(LogError, match="has no rotation"):
            decode_tf(bytes(data))
