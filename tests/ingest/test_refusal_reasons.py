"""ingest.service.refusal_reason: the metric label of a refusal follows its class, by name."""

from __future__ import annotations

from ingest.errors import TooFewPairsError
from ingest.service import refusal_reason
from shared.errors import VISCError
from shared.store import InvalidKeyError
from shared.transport import KeySpaceError


def test_an_invalid_object_key_and_a_key_outside_the_key_space_are_both_invalid_key() -> None:
    assert refusal_reason(InvalidKeyError("invalid object key 'a//b'")) == "invalid_key"
    assert refusal_reason(KeySpaceError("invalid ingest key 'x'")) == "invalid_key"


def test_a_labelled_refusal_keeps_its_label_and_others_fall_back() -> None:
    assert refusal_reason(TooFewPairsError("3 pairs, 16 needed")) == "too_few_pairs"
    assert refusal_reason(VISCError("other")) == "invalid"
    assert refusal_reason(ZeroDivisionError()) == "internal"
