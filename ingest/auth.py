"""Vehicle authentication of ingest requests: signature, key-path binding, registry, replays.

A request passes when, in this order: its attachment carries the auth fields; the vehicle that
signed is the vehicle of the key path (so vehicle A cannot write under vehicle B); that vehicle
is registered in the catalog and not disabled; the signature verifies with its public key; and
the replay guard finds it fresh (inside the window, nonce unseen). The nonce is recorded only
after the signature verified, so forged requests cannot use up a vehicle's nonces.
"""

from __future__ import annotations

from typing import Any

from shared.bounded_json import JsonLimitError
from shared.catalog import Catalog, Vehicle
from shared.errors import InvalidInputError
from shared.protocol import (
    ReplayGuard,
    SignatureError,
    UnknownVehicleError,
    VehicleMismatchError,
    check_auth_fields,
    verify_request,
)
from shared.transport import IngestKey, decode_attachment


class Authenticator:
    """Checks each request against the catalog's vehicles and the replay guard."""

    def __init__(self, catalog: Catalog, guard: ReplayGuard) -> None:
        self.catalog = catalog
        self.guard = guard

    @staticmethod
    def fields(key_expr: str, attachment: bytes | None) -> dict[str, Any]:
        """The attachment's fields, refused (SignatureError) when it carries no auth fields.

        An attachment over a bound of the JSON decoder (size, depth, a number's length) is
        invalid (:class:`~shared.bounded_json.JsonLimitError`), not merely unsigned.
        """
        try:
            auth = decode_attachment(attachment)
        except JsonLimitError:
            raise  # over a bound of the JSON decoder: invalid, signed or not
        except InvalidInputError as err:
            raise SignatureError(f"{key_expr}: request is not signed: {err}") from err
        check_auth_fields(auth, key_expr)
        return auth

    def authenticate(
        self,
        key: IngestKey,
        key_expr: str,
        payload: bytes,
        auth: dict[str, Any],
        *,
        payload_sha256: str | None = None,
    ) -> Vehicle:
        """Pass an authentic, fresh request of the key path's own vehicle (returned, with its
        upload policy); else an AuthError.

        Args:
            key: the parsed key the request arrived on.
            key_expr: that key as text (what the signature covers).
            payload: the request payload.
            auth: its attachment's fields, from :meth:`fields`.
            payload_sha256: the payload hash to check the signature against (see
                :func:`shared.protocol.verify_request`).
        """
        if auth["vehicle"] != key.vehicle:
            raise VehicleMismatchError(
                f"{key_expr}: vehicle {auth['vehicle']!r} may not write under vehicle "
                f"{key.vehicle!r}"
            )
        vehicle = self.catalog.get_vehicle(key.vehicle)
        if vehicle is None:
            raise UnknownVehicleError(f"{key_expr}: vehicle {key.vehicle!r} is not registered")
        if vehicle.disabled:
            raise UnknownVehicleError(f"{key_expr}: vehicle {key.vehicle!r} is disabled")
        verify_request(
            vehicle.public_key_bytes, key_expr, payload, auth, payload_sha256=payload_sha256
        )
        self.guard.check(key.vehicle, auth["nonce"], auth["ts_ns"])
        return vehicle
