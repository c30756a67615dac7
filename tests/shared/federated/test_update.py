"""Update validation: safetensors parsing and the checks against the base weights."""

from __future__ import annotations

import math

import numpy as np
import pytest

from shared.errors import InvalidInputError
from shared.federated import UpdateRejectedError, check_update, dump_update, load_update


def base() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "conv.weight": rng.normal(size=(4, 3)).astype(np.float32),
        "conv.bias": np.zeros(4, np.float32),
        "bn.count": np.array([7], np.int64),
    }


def test_load_update_reads_back_what_dump_update_wrote() -> None:
    tensors = base()
    back = load_update(dump_update(tensors))
    assert sorted(back) == sorted(tensors)
    for name, value in tensors.items():
        np.testing.assert_array_equal(back[name], value)
        assert back[name].dtype == value.dtype


@pytest.mark.parametrize(
    "data",
    [b"", b"garbage", dump_update(base())[:-3], dump_update(base())[:10], b"\x08" + b"\0" * 7],
)
def test_load_update_refuses_non_safetensors_and_truncated_bytes(data: bytes) -> None:
    with pytest.raises(UpdateRejectedError, match="not a valid safetensors"):
        load_update(data)
    assert issubclass(UpdateRejectedError, InvalidInputError)


def test_load_update_refuses_an_empty_state_dict() -> None:
    with pytest.raises(UpdateRejectedError, match="no tensors"):
        load_update(dump_update({}))


def test_check_update_measures_the_l2_norm_of_the_delta() -> None:
    ref = base()
    new = {k: v.copy() for k, v in ref.items()}
    new["conv.bias"] = np.array([3.0, 0.0, 0.0, 4.0], np.float32)
    stats = check_update(ref, new, max_delta_norm=5.0)
    assert math.isclose(stats.delta_norm, 5.0)
    assert stats.n_params == 12 + 4 + 1
    assert check_update(ref, ref, 1e-9).delta_norm == 0.0


def test_check_update_refuses_a_delta_over_the_limit() -> None:
    ref = base()
    new = {**ref, "conv.bias": np.full(4, 3.0, np.float32)}
    with pytest.raises(UpdateRejectedError, match="over the round's max_delta_norm 5"):
        check_update(ref, new, max_delta_norm=5.0)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_check_update_refuses_nan_and_infinity_naming_the_tensor(bad: float) -> None:
    ref = base()
    weight = ref["conv.weight"].copy()
    weight[1, 2] = bad
    with pytest.raises(UpdateRejectedError, match=r"'conv\.weight' has 1 NaN or infinite"):
        check_update(ref, {**ref, "conv.weight": weight}, max_delta_norm=1e9)


def test_check_update_refuses_other_names_shapes_and_dtypes() -> None:
    ref = base()
    with pytest.raises(UpdateRejectedError, match=r"missing \['conv.bias'\]"):
        check_update(ref, {k: v for k, v in ref.items() if k != "conv.bias"}, 1.0)
    with pytest.raises(UpdateRejectedError, match=r"unexpected \['extra'\]"):
        check_update(ref, {**ref, "extra": np.zeros(1, np.float32)}, 1.0)
    with pytest.raises(UpdateRejectedError, match=r"'conv.weight' has shape \(3, 4\)"):
        check_update(ref, {**ref, "conv.weight": ref["conv.weight"].T.copy()}, 1.0)
    with pytest.raises(UpdateRejectedError, match=r"'conv\.bias' has dtype float64"):
        check_update(ref, {**ref, "conv.bias": ref["conv.bias"].astype(np.float64)}, 1.0)
