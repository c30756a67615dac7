"""The bounded JSON decoder: size, depth and number length refused before anything is built."""

from __future__ import annotations

import contextlib
import json
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.bounded_json import (
    DEFAULT_LIMITS,
    JsonLimitError,
    JsonLimits,
    JsonSyntaxError,
    decode,
    nesting_depth,
)
from shared.errors import InvalidInputError
from shared.releases import ModelOffer
from shared.releases.errors import ReleaseError
from shared.transport.messages import decode_attachment, decode_json


def nested(levels: int, open_: str = "[", close: str = "]") -> bytes:
    return (open_ * levels + close * levels).encode()


def test_a_50k_level_attachment_is_invalid_input_not_a_recursion_error() -> None:
    with pytest.raises(JsonLimitError, match="over the limit"):  # attachments are small
        decode_attachment(nested(50_000))
    with pytest.raises(JsonLimitError, match="nested deeper than"):
        decode_json(b'{"a":' * 50_000 + b"1" + b"}" * 50_000, "attachment")
    with pytest.raises(JsonLimitError, match="nested deeper than"):
        decode_attachment(nested(20_000))


def test_a_100k_level_model_offer_is_a_release_error_not_a_recursion_error() -> None:
    with pytest.raises(JsonLimitError, match="nested deeper than 32 levels"):
        decode(b'{"a":' * 100_000 + b"1" + b"}" * 100_000, "model offer")
    offer = b'{"kind":"visc-model-offer","release":' + b"[" * 100_000 + b"]" * 100_000 + b"}"
    with pytest.raises(ReleaseError, match="nested deeper than"):
        ModelOffer.from_json(offer, "offer from test")
    with pytest.raises(ReleaseError, match="digits"):
        ModelOffer.from_json(b'{"release": {"sequence": 1' + b"0" * 400 + b"}}", "offer")


@pytest.mark.parametrize(
    "text",
    ['{"log_size": 1' + "0" * 400 + "}", "[-" + "9" * 21 + "]", "1" * 4301],
    ids=["10**400", "-21 digits", "4301 digits"],
)
def test_an_integer_of_too_many_digits_is_refused_before_it_is_built(text: str) -> None:
    with pytest.raises(JsonLimitError, match="digits"):
        decode_json(text.encode(), "attachment")


def test_int64_and_uint64_integers_pass() -> None:
    doc = {"a": 2**63 - 1, "b": -(2**63), "c": 2**64 - 1}
    assert decode(json.dumps(doc).encode()) == doc


@pytest.mark.parametrize("text", ["[1e400]", "[-1e400]", "[NaN]", "[Infinity]", "[-Infinity]"])
def test_non_finite_numbers_are_refused(text: str) -> None:
    with pytest.raises(InvalidInputError, match=r"finite|not allowed"):
        decode(text.encode())


def test_a_float_written_with_too_many_characters_is_refused() -> None:
    with pytest.raises(JsonLimitError, match="characters"):
        decode(b"[0." + b"1" * 100 + b"]")


def test_a_document_over_the_size_limit_is_refused_before_parsing() -> None:
    limits = JsonLimits(max_bytes=100)
    assert decode(b'"' + b"x" * 98 + b'"', limits=limits) == "x" * 98
    with pytest.raises(JsonLimitError, match="over the limit of 100 bytes"):
        decode(b'"' + b"x" * 99 + b'"', limits=limits)


def test_brackets_inside_strings_do_not_count_toward_the_depth() -> None:
    tricky = json.dumps({"a": "[" * 1000, "b": ['\\"[[[[', "{{{{"], "c": "\\" * 7})
    assert nesting_depth(tricky.encode()) == 2
    assert decode(tricky.encode(), limits=JsonLimits(max_depth=2)) == json.loads(tricky)


def test_the_depth_limit_is_exact() -> None:
    limits = JsonLimits(max_depth=5)
    assert decode(nested(5), limits=limits) == [[[[[]]]]]
    with pytest.raises(JsonLimitError, match="nested deeper than 5 levels"):
        decode(nested(6), limits=limits)


def test_an_unterminated_string_after_deep_brackets_is_still_bounded() -> None:
    # json would stop at the unterminated string, but only after recursing into the brackets.
    with pytest.raises(JsonLimitError):
        decode(b'"\\"' + b"[" * 10_000)
    with pytest.raises(JsonLimitError):
        decode(b"[" * 10_000 + b'"\\"')


@pytest.mark.parametrize(
    "data", [b"", b"{", b"\xff\xfe", b"[1,]", b'"\x01"', b"nul", "\ufeff[]".encode()]
)
def test_malformed_bytes_are_a_syntax_error_of_the_invalid_input_class(data: bytes) -> None:
    with pytest.raises(JsonSyntaxError) as info:
        decode(data, "attachment")
    assert isinstance(info.value, InvalidInputError)
    assert str(info.value).startswith("attachment: ")


JSONISH = '[]{}"\\,:01e.-nul '


def json_values(max_leaves: int = 30) -> st.SearchStrategy[Any]:
    scalars = (
        st.none()
        | st.booleans()
        | st.integers(-(2**63), 2**64 - 1)
        | st.floats(allow_nan=False, allow_infinity=False)
        | st.text()
    )
    return st.recursive(
        scalars,
        lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(), inner, max_size=4),
        max_leaves=max_leaves,
    )


def true_depth(value: Any) -> int:
    if isinstance(value, list):
        return 1 + max((true_depth(v) for v in value), default=0)
    if isinstance(value, dict):
        return 1 + max((true_depth(v) for v in value.values()), default=0)
    return 0


@settings(max_examples=300, deadline=None)
@given(json_values(), st.booleans())
def test_the_depth_scan_matches_the_documents_depth_and_decoding_round_trips(
    value: Any, ascii_only: bool
) -> None:
    data = json.dumps(value, ensure_ascii=ascii_only).encode()
    assert nesting_depth(data) == true_depth(value)
    if true_depth(value) <= DEFAULT_LIMITS.max_depth:
        assert decode(data) == value


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=200) | st.text(alphabet=JSONISH, max_size=200).map(str.encode))
def test_any_bytes_decode_or_raise_invalid_input_only(data: bytes) -> None:
    with contextlib.suppress(InvalidInputError):
        decode(data, limits=JsonLimits(max_depth=3))
