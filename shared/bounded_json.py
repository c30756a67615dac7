"""One JSON decoder for untrusted bytes: size, nesting depth and numbers bounded before parsing.

Python's :func:`json.loads` recurses once per nested array or object (a few thousand levels
raise :class:`RecursionError`), builds integers of any length (``10**400`` is exact, and
overflows later wherever it meets a float), and accepts ``NaN`` and ``Infinity``. Every JSON
document that comes from outside (network requests and replies, Zenoh attachments, vehicle
uploads, model offers, release records, round specs) goes through :func:`decode` instead, which:

1. refuses a document over ``max_bytes`` before looking at it;
2. measures the nesting depth with a linear scan, before ``json.loads`` can recurse: escape
   pairs (``\\x``) are dropped first, so that every remaining ``"`` delimits a string; then the
   strings, then everything but brackets; the deepest prefix sum of ``[{`` (+1) and ``]}`` (-1)
   is the depth. Dropping escape pairs outside strings (where JSON has none) or scanning past an
   unterminated string can only overcount, and ``json`` refuses both anyway;
3. bounds every integer literal to ``max_int_digits`` digits and every float literal to
   ``max_float_chars`` characters while parsing, and refuses non-finite numbers.

Failures raise :class:`JsonLimitError` (over a bound) or :class:`JsonSyntaxError` (not JSON),
both :class:`~shared.errors.InvalidInputError`: a request handler replies ``invalid``. Range
checks of each field (sizes, indexes, timestamps) are the records' own.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from itertools import accumulate
from typing import Any, Final, NoReturn

from shared.errors import InvalidInputError

KiB: Final = 1024


@dataclass(frozen=True)
class JsonLimits:
    """Bounds on one untrusted document.

    Attributes:
        max_bytes: the encoded document's size.
        max_depth: arrays and objects nested in one another.
        max_int_digits: digits of one integer literal (20 holds every int64 and uint64).
        max_float_chars: characters of one float literal (``repr`` of a float needs 24).
    """

    max_bytes: int = 1024 * KiB
    max_depth: int = 32
    max_int_digits: int = 20
    max_float_chars: int = 64


#: What :func:`decode` allows unless told otherwise; the project's documents nest under 10
#: levels and their largest (a model offer with its manifest) is a few KiB.
DEFAULT_LIMITS: Final = JsonLimits()


class JsonSyntaxError(InvalidInputError):
    """Bytes that are not one JSON document (or not UTF-8)."""


class JsonLimitError(InvalidInputError):
    """A JSON document over one of the bounds of :class:`JsonLimits`."""


_ESCAPE: Final = re.compile(rb"\\.", re.DOTALL)
_STRING: Final = re.compile(rb'"[^"]*+"')
_NOT_BRACKET: Final = bytes(b for b in range(256) if b not in b"[]{}")
_STEP: Final = tuple(1 if b in b"[{" else -1 if b in b"]}" else 0 for b in range(256))


def nesting_depth(data: bytes) -> int:
    """How deeply arrays and objects nest in ``data`` (0 for a scalar), in linear time.

    Exact for valid JSON; for invalid JSON it never undercounts the part ``json`` would parse
    before it stops.
    """
    brackets = _STRING.sub(b"", _ESCAPE.sub(b"", data)).translate(None, _NOT_BRACKET)
    return max(accumulate(map(_STEP.__getitem__, brackets)), default=0)


def decode(
    data: bytes | bytearray | memoryview | str,
    what: str = "document",
    *,
    limits: JsonLimits = DEFAULT_LIMITS,
) -> Any:
    """Parse one untrusted JSON document within ``limits``.

    Args:
        data: the document (bytes are decoded as strict UTF-8).
        what: names the document in error messages (a key, "attachment").
        limits: the bounds.

    Raises:
        JsonLimitError: over a bound (size, depth, an integer's digits, a float's length).
        JsonSyntaxError: not UTF-8, or not exactly one JSON document.
    """
    raw = data.encode() if isinstance(data, str) else bytes(data)
    if len(raw) > limits.max_bytes:
        raise JsonLimitError(f"{what}: {len(raw)} bytes of JSON, over the limit of "
                             f"{limits.max_bytes} bytes")  # fmt: skip
    if raw.count(b"[") + raw.count(b"{") > limits.max_depth:  # else it cannot nest deeper
        depth = nesting_depth(raw)
        if depth > limits.max_depth:
            raise JsonLimitError(
                f"{what}: JSON nested deeper than {limits.max_depth} levels ({depth})"
            )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise JsonSyntaxError(f"{what}: not valid JSON: not UTF-8 ({err.reason})") from err

    def integer(literal: str) -> int:
        if len(literal) - literal.startswith("-") > limits.max_int_digits:
            raise JsonLimitError(
                f"{what}: an integer of {len(literal.lstrip('-'))} digits, over the limit of "
                f"{limits.max_int_digits} digits"
            )
        return int(literal)

    def real(literal: str) -> float:
        if len(literal) > limits.max_float_chars:
            raise JsonLimitError(
                f"{what}: a number of {len(literal)} characters, over the limit of "
                f"{limits.max_float_chars} characters"
            )
        value = float(literal)
        if not math.isfinite(value):
            raise JsonLimitError(f"{what}: the number {literal[:32]} is not finite as a float")
        return value

    def constant(name: str) -> NoReturn:
        raise JsonSyntaxError(f"{what}: not valid JSON: {name} is not allowed")

    if not text:
        raise JsonSyntaxError(f"{what}: empty, expected JSON")
    try:
        return json.loads(text, parse_int=integer, parse_float=real, parse_constant=constant)
    except ValueError as err:  # JSONDecodeError; our own errors are not ValueErrors
        raise JsonSyntaxError(f"{what}: not valid JSON: {err}") from err
