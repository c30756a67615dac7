"""Helpers for federated-update tests: a base model and an open round in a real store and
catalog, and a vehicle sending its weights as a signed request (shared.protocol signing)."""

from __future__ import annotations

import hashlib
import time
from collections.abc import Mapping
from typing import Any

import numpy as np
import zenoh

from shared.catalog import Catalog
from shared.federated import FedUpdateHeader, FedUpdateReply, RoundSpec, dump_update, sign_round
from shared.protocol import Signer, generate_keypair, signed_request
from shared.releases import utc_stamp
from shared.store import ObjectStore, model_key
from shared.transport import Reply, wait_until_served
from shared.transport.keys import fed_update_key

TRAINER_KEY = generate_keypair()
MODEL = "radar-flow"


def base_weights(seed: int = 0) -> dict[str, np.ndarray]:
    """A small state dict standing in for the scene-flow model's."""
    rng = np.random.default_rng(seed)
    return {
        "enc.weight": rng.normal(size=(8, 5)).astype(np.float32),
        "enc.bias": np.zeros(8, np.float32),
        "head.weight": rng.normal(size=(3, 8)).astype(np.float32),
    }


def shifted(weights: Mapping[str, np.ndarray], by: float) -> dict[str, np.ndarray]:
    """``weights`` with ``by`` added to every value (delta norm ``|by| * sqrt(n_params)``)."""
    return {k: (v + np.float32(by)).astype(v.dtype) for k, v in weights.items()}


def install_base(
    store: ObjectStore, catalog: Catalog, weights: Mapping[str, np.ndarray], version: str = "v1"
) -> str:
    """Store and register ``weights`` as model ``MODEL`` ``version``; their sha256."""
    data = dump_update(weights)
    digest = hashlib.sha256(data).hexdigest()
    key = model_key(MODEL, version)
    store.put_bytes(key, data, sha256=digest)
    catalog.add_model(MODEL, version, digest, key)
    return digest


def open_round(
    catalog: Catalog,
    base_sha256: str,
    round_id: str = "r1",
    *,
    version: str = "v1",
    duration_s: float = 600.0,
    now_s: float | None = None,
    **rules: Any,
) -> RoundSpec:
    """Sign a round spec with ``TRAINER_KEY`` and open the round with it in its summary."""
    now = time.time() if now_s is None else now_s
    values: dict[str, Any] = {
        "local_steps": 5, "learning_rate": 1e-3, "batch_pairs": 2, "min_pairs": 4,
        "max_delta_norm": 10.0, **rules,
    }  # fmt: skip
    spec = sign_round(
        RoundSpec(
            round_id, MODEL, version, base_sha256, utc_stamp(now), utc_stamp(now + duration_s),
            **values,
        ),
        TRAINER_KEY[0],
    )  # fmt: skip
    catalog.open_round(MODEL, version, round_id, summary={"spec": spec.to_dict()})
    return spec


def update_fields(
    round_id: str, payload: bytes, n_pairs: int = 8, **changes: Any
) -> dict[str, Any]:
    header = FedUpdateHeader(round_id, hashlib.sha256(payload).hexdigest(), len(payload),
                             n_pairs, 1.0, 0.5)  # fmt: skip
    return {**header.to_fields(), **changes}


def send_update(
    session: zenoh.Session,
    signer: Signer,
    round_id: str,
    payload: bytes,
    n_pairs: int = 8,
    **changes: Any,
) -> FedUpdateReply:
    """Send ``payload`` as ``signer``'s update to ``round_id``; the parsed reply."""
    reply: Reply = signed_request(
        session, signer, fed_update_key(signer.vehicle, round_id), payload,
        update_fields(round_id, payload, n_pairs, **changes), timeout_s=20.0,
    )  # fmt: skip
    return FedUpdateReply.from_json(reply.json())


def wait_for_fed_queryable(session: zenoh.Session) -> None:
    if not wait_until_served(session, fed_update_key("car-a", "probe")):
        raise RuntimeError("the ingest service's federated update queryable is not served")
