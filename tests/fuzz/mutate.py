"""Hypothesis strategies that mutate real inputs: bytes edited in place, JSON documents edited
field by field. Mutations of valid inputs reach far deeper into a decoder than random bytes."""

from __future__ import annotations

import json
import struct
from collections.abc import Callable, Sequence
from typing import Any

from hypothesis import strategies as st

#: Values that sit on the edges of integer fields (lengths, offsets, sizes, counts).
EDGE_INTS = (
    0, 1, 2, 7, 8, 9, 0x7F, 0x80, 0xFF, 0x100, 0x7FFF, 0x8000, 0xFFFF, 0x10000,
    0x7FFF_FFFF, 0x8000_0000, 0xFFFF_FFFF, 1 << 32, 1 << 40, (1 << 63) - 1, 1 << 63,
    (1 << 64) - 1,
)  # fmt: skip
_WIDTHS = (1, 2, 4, 8)
_edge_or_any = st.sampled_from(EDGE_INTS) | st.integers(0, 1 << 64)
_DELETE = object()


def _at(data: bytes, pos: int) -> int:
    return pos % len(data) if data else 0


def _int_bytes(value: int, width: int, big: bool) -> bytes:
    value %= 1 << (8 * width)
    return value.to_bytes(width, "big" if big else "little")


def _apply(data: bytes, ops: Sequence[tuple[Any, ...]]) -> bytes:
    out = bytearray(data)
    for op, *args in ops:
        if op == "flip" and out:
            out[_at(out, args[0])] ^= 1 << args[1]
        elif op == "set" and out:
            at = _at(out, args[0])
            out[at : at + len(args[1])] = args[1]
        elif op == "int":
            pos, value, width, big = args
            at = _at(out, pos)
            out[at : at + width] = _int_bytes(value, width, big)
        elif op == "cut":
            del out[_at(out, args[0]) :]
        elif op == "insert":
            at = _at(out, args[0])
            out[at:at] = args[1]
        elif op == "delete" and out:
            at = _at(out, args[0])
            del out[at : at + args[1]]
        elif op == "copy" and out:
            start = _at(out, args[0])
            piece = bytes(out[start : start + args[2]])
            at = _at(out, args[1])
            out[at:at] = piece
    return bytes(out)


def byte_ops(positions: st.SearchStrategy[int]) -> st.SearchStrategy[tuple[Any, ...]]:
    """One edit of a byte string at a position drawn from ``positions``."""
    return st.one_of(
        st.tuples(st.just("flip"), positions, st.integers(0, 7)),
        st.tuples(st.just("set"), positions, st.binary(min_size=1, max_size=8)),
        st.tuples(st.just("int"), positions, _edge_or_any, st.sampled_from(_WIDTHS), st.booleans()),
        st.tuples(st.just("cut"), positions),
        st.tuples(st.just("insert"), positions, st.binary(min_size=1, max_size=64)),
        st.tuples(st.just("delete"), positions, st.integers(1, 256)),
        st.tuples(st.just("copy"), positions, positions, st.integers(1, 512)),
    )


def mutated_bytes(
    seeds: Sequence[bytes],
    hot: Callable[[bytes], Sequence[int]] | None = None,
    max_ops: int = 6,
) -> st.SearchStrategy[bytes]:
    """A seed with up to ``max_ops`` edits; half of the positions, when ``hot`` is given, are
    drawn from the offsets it names for that seed (record lengths, header fields)."""

    @st.composite
    def build(draw: st.DrawFn) -> bytes:
        seed = draw(st.sampled_from(list(seeds)))
        positions: st.SearchStrategy[int] = st.integers(0, max(len(seed) - 1, 0))
        spots = list(hot(seed)) if hot is not None else []
        if spots:
            positions = positions | st.sampled_from(spots)
        return _apply(seed, draw(st.lists(byte_ops(positions), max_size=max_ops)))

    return build()


#: JSON scalars as a decoder meets them, edges included.
json_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(1 << 70), 1 << 70),
    st.sampled_from((*EDGE_INTS, -1, -(1 << 63))),
    st.floats(allow_nan=False, allow_infinity=False),
    st.text(max_size=24),
    st.sampled_from(["", "a" * 64, "0" * 64, "ab" * 32, "v1", "..", "a/b", "*", "\x00"]),
)
json_values = st.recursive(
    json_scalars,
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=10), inner, max_size=4)
    ),
    max_leaves=12,
)


def edited_doc(doc: Any, edits: Sequence[tuple[tuple[str, ...], Any]]) -> Any:
    """``doc`` with each (path, value) edit applied: a path of keys into nested objects; the
    value replaces the field, or removes it when it is the delete marker."""
    out = json.loads(json.dumps(doc))
    for path, value in edits:
        node = out
        for key in path[:-1]:
            if not isinstance(node, dict) or not isinstance(node.get(key), dict):
                break
            node = node[key]
        else:
            if isinstance(node, dict):
                if value is _DELETE:
                    node.pop(path[-1], None)
                else:
                    node[path[-1]] = value
    return out


def _paths(doc: Any, prefix: tuple[str, ...] = ()) -> list[tuple[str, ...]]:
    found: list[tuple[str, ...]] = []
    if isinstance(doc, dict):
        for key, value in doc.items():
            found.append((*prefix, key))
            found.extend(_paths(value, (*prefix, key)))
    return found


def mutated_docs(docs: Sequence[Any], max_edits: int = 4) -> st.SearchStrategy[Any]:
    """A valid document with up to ``max_edits`` fields replaced, removed or added."""

    @st.composite
    def build(draw: st.DrawFn) -> Any:
        doc = draw(st.sampled_from(list(docs)))
        paths = _paths(doc) or [("x",)]
        path = st.sampled_from(paths) | st.tuples(st.text(max_size=8))
        value = json_values | st.just(_DELETE)
        return edited_doc(doc, draw(st.lists(st.tuples(path, value), max_size=max_edits)))

    return build()


def length_prefixed(header: bytes, rest: bytes = b"") -> bytes:
    """A little-endian uint64 length, ``header``, then ``rest`` (the safetensors layout)."""
    return struct.pack("<Q", len(header)) + header + rest
