"""Small control messages as JSON bytes, and attachments (bytes, or a JSON object).

Payloads stay bytes end to end; these helpers are for the small JSON documents beside them
(acks, status, error bodies, attachment fields). Every message comes off the network, so it is
decoded by the bounded decoder (:mod:`shared.bounded_json`: size, depth and number length
checked before anything is built). Decoding failures raise InvalidInputError, so a request
handler that decodes a bad message replies ``invalid`` without extra code.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any, Final

from shared.bounded_json import DEFAULT_LIMITS, JsonLimits, KiB, decode
from shared.errors import InvalidInputError

JSON_ENCODING: Final = "application/json"
#: An attachment carries a request's auth and header fields (a few hundred bytes).
ATTACHMENT_LIMITS: Final = JsonLimits(max_bytes=64 * KiB)

Attachment = bytes | Mapping[str, Any] | None


def encode_json(value: Any) -> bytes:
    """Compact UTF-8 JSON for a small control message."""
    return json.dumps(value, separators=(",", ":"), sort_keys=True, allow_nan=False).encode()


def decode_json(
    data: bytes | None, what: str = "payload", limits: JsonLimits = DEFAULT_LIMITS
) -> Any:
    """Parse untrusted JSON bytes within ``limits``, or raise InvalidInputError naming ``what``.

    Raises:
        JsonLimitError: over a bound of ``limits`` (an InvalidInputError).
        JsonSyntaxError: empty, or not JSON (an InvalidInputError).
    """
    return decode(data or b"", what, limits=limits)


def encode_attachment(attachment: Attachment) -> bytes | None:
    """Bytes as they are; a mapping as a JSON object; None as no attachment."""
    if attachment is None or isinstance(attachment, bytes):
        return attachment
    return encode_json(dict(attachment))


def decode_attachment(attachment: bytes | None) -> dict[str, Any]:
    """The JSON object a client sent as attachment ({} when there was none)."""
    if attachment is None:
        return {}
    value = decode_json(attachment, "attachment", ATTACHMENT_LIMITS)
    if not isinstance(value, dict):
        raise InvalidInputError("attachment: expected a JSON object")
    return value
