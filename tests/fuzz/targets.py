"""Fuzz targets: every decoder of untrusted bytes, with the errors it documents.

A target's ``run`` feeds one generated input to its decoders and swallows only what each one
documents (an InvalidInputError subclass, or the module's own documented errors); anything else
that escapes (MemoryError, RecursionError, OverflowError, KeyError, a RuntimeError from a
binding) is a finding. The suite runs each briefly (``tests/fuzz/test_fuzz.py``);
``bench/fuzz.py`` runs them for minutes.
"""

from __future__ import annotations

import contextlib
import functools
import json
import struct
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hypothesis import strategies as st

from ingest.settings import ValidationSettings
from ingest.validation import validate_log
from shared.errors import InvalidInputError
from shared.federated.errors import UpdateRejectedError
from shared.federated.records import FedUpdateHeader, FedUpdateReply
from shared.federated.update import load_update
from shared.logs import ImageFrame, LogError, TopicNames, inspect_log, iter_messages, read_log
from shared.logs import salvage as salvage_log
from shared.logs.cdr import CdrError
from shared.logs.messages import decode_imu_batch
from shared.logs.reader import DECODERS
from shared.logs.schemas import IMU
from shared.protocol import (
    ChunkAck,
    ChunkHeader,
    CommitReply,
    CommitRequest,
    StatusReply,
    UploadRef,
)
from shared.releases import (
    ModelManifest,
    ModelOffer,
    ModelPackError,
    ModelRelease,
    TrustedKeys,
    check_fresh,
    verify_offer,
)
from shared.releases.errors import ManifestError
from shared.releases.manifest import parse_json
from shared.transport import decode_json, encode_json
from shared.transport.messages import decode_attachment
from tests.fuzz import seeds
from tests.fuzz.mutate import length_prefixed, mutated_bytes, mutated_docs


@dataclass(frozen=True)
class Target:
    """A named decoder family: what to feed it, and how to feed one input."""

    name: str
    strategy: Callable[[], st.SearchStrategy[Any]]  # built on first use (seeds take a moment)
    run: Callable[[Any], None]
    documented: str


# --- MCAP: validation and every reader ---------------------------------------------------------
_VALIDATION = ValidationSettings()


def _mcap_strategy() -> st.SearchStrategy[bytes]:
    logs = seeds.mcap_logs()
    return mutated_bytes(logs, seeds.record_offsets, max_ops=4) | st.binary(max_size=256).map(
        lambda tail: logs[0][:8] + tail
    )


def run_mcap(data: bytes) -> None:
    """Ingest's validation must answer (reasons, never an exception); each reader may raise
    only LogError (DecompressionLimitError included)."""
    with tempfile.TemporaryDirectory(prefix="fuzz-mcap-") as tmp:
        path = Path(tmp) / "log.mcap"
        path.write_bytes(data)
        validate_log(path, TopicNames(), _VALIDATION, 1 << 30)
        readers: tuple[Callable[[Path], Any], ...] = (
            read_log,
            lambda p: list(iter_messages(p)),
            inspect_log,
            lambda p: salvage_log(p, Path(tmp) / "salvaged.mcap"),
        )
        for read in readers:
            with contextlib.suppress(LogError):
                read(path)


# --- CDR messages (what read_log decodes) and images -------------------------------------------
_CDR_ERRORS = (CdrError, LogError, ValueError, struct.error)  # shared.logs.reader's contract


def _cdr_strategy() -> st.SearchStrategy[tuple[str, bytes]]:
    messages = seeds.cdr_messages()
    return st.sampled_from(sorted(messages)).flatmap(
        lambda name: mutated_bytes(messages[name]).map(lambda data: (name, data))
    )


def run_cdr(value: tuple[str, bytes]) -> None:
    name, data = value
    with contextlib.suppress(_CDR_ERRORS):
        DECODERS[name](data)
    if name == IMU:
        with contextlib.suppress(_CDR_ERRORS):
            decode_imu_batch([data, data])


def run_image(data: bytes) -> None:
    with contextlib.suppress(LogError):
        ImageFrame(0, "jpeg", data).decode()


# --- request records and replies ----------------------------------------------------------------
_FIELDS_DECODERS: dict[str, Callable[[Any], Any]] = {
    "upload_ref": UploadRef.from_fields,
    "chunk_header": ChunkHeader.from_fields,
    "fed_update_header": FedUpdateHeader.from_fields,
}
_JSON_DECODERS: dict[str, Callable[[Any], Any]] = {
    "commit_request": CommitRequest.from_json,
    "chunk_ack": ChunkAck.from_json,
    "status_reply": StatusReply.from_json,
    "commit_reply": CommitReply.from_json,
    "fed_update_reply": FedUpdateReply.from_json,
}


def _records_strategy() -> st.SearchStrategy[tuple[str, Any]]:
    docs = seeds.request_docs()

    def of(name: str) -> st.SearchStrategy[tuple[str, Any]]:
        as_bytes = [encode_json(doc) for doc in docs[name]]
        return st.one_of(mutated_docs(docs[name]), mutated_bytes(as_bytes)).map(
            lambda value: (name, value)
        )

    return st.sampled_from(sorted(docs)).flatmap(of)


def run_records(value: tuple[str, Any]) -> None:
    """A document (as decoded JSON) or its bytes (as they come off the wire) into its record
    decoder; only InvalidInputError (ProtocolInputError, FedRecordError, the JSON errors)."""
    name, doc = value
    with contextlib.suppress(InvalidInputError):
        if name in _FIELDS_DECODERS:  # fields come from an attachment: always a JSON object
            fields = decode_attachment(doc) if isinstance(doc, bytes) else doc
            _FIELDS_DECODERS[name](fields)
        else:
            _JSON_DECODERS[name](decode_json(doc) if isinstance(doc, bytes) else doc)


# --- JSON itself --------------------------------------------------------------------------------
def _json_strategy() -> st.SearchStrategy[bytes]:
    valid = [encode_json(d) for docs in seeds.request_docs().values() for d in docs]
    valid.append(seeds.offer_parts()[1])
    nesting = st.builds(
        lambda n, opener, inner: opener * n + inner,
        st.integers(0, 200_000),
        st.sampled_from([b"[", b'{"a":', b'[{"a":[', b'"\\', b"[-"]),
        st.sampled_from([b"", b"1", b'"x"', b"]" * 10, b"}"]),
    )
    numbers = st.builds(
        lambda sign, digits, tail: sign + digits + tail,
        st.sampled_from([b"", b"-"]),
        st.integers(1, 5000).map(lambda n: b"9" * n),
        st.sampled_from([b"", b".5", b"e999999", b"e-999999", b".0e308", b"E+400"]),
    )
    return st.one_of(
        mutated_bytes(valid),
        nesting,
        numbers,
        st.binary(max_size=512),
        st.text(max_size=256).map(str.encode),
    )


def run_json(data: bytes) -> None:
    """decode_json and decode_attachment raise only InvalidInputError; the model records'
    parser only ManifestError (the error it is given)."""
    for decode in (decode_json, decode_attachment):
        with contextlib.suppress(InvalidInputError):
            decode(data)
    with contextlib.suppress(ManifestError):
        parse_json(data, ManifestError, "fuzz")


# --- model offers -------------------------------------------------------------------------------
_TRUSTED = TrustedKeys([seeds.PUBLIC_KEY])


def _offer_strategy() -> st.SearchStrategy[bytes]:
    data = seeds.offer_parts()[1]
    doc = json.loads(data)
    parts = [json.dumps(doc["release"]).encode(), json.dumps(doc["manifest"]).encode()]
    docs = mutated_docs([doc, doc["release"], doc["manifest"]]).map(
        lambda d: json.dumps(d).encode()
    )
    return st.one_of(mutated_bytes([data, *parts]), docs)


def run_offer(data: bytes) -> None:
    """What a vehicle does with an offer's bytes: parse, verify, check freshness; and the
    release and manifest parsers on their own. Only ModelPackError (ReleaseError,
    ManifestError, the signature and freshness refusals)."""
    with contextlib.suppress(ModelPackError):
        offer = ModelOffer.from_json(data)
        verify_offer(offer, _TRUSTED)
        check_fresh(offer.release, seeds.offer_parts()[0].release, seeds.NOW_S, 1)
    for parse in (ModelRelease.from_json, ModelManifest.from_json):
        with contextlib.suppress(ModelPackError):
            parse(data)


# --- safetensors --------------------------------------------------------------------------------
@functools.cache
def _model() -> tuple[Any, bytes]:
    """A tiny network's manifest and real weights (the edge's loader needs both)."""
    from safetensors.torch import save

    from radarflow.model import ModelConfig, build_model
    from shared.releases import WeightsInfo

    config = ModelConfig(hidden=4, feat_dim=4, encoder_k=(4,), encoder_radius=(2.0,),
                         cost_k=4, local_k=4)  # fmt: skip
    weights = save(build_model(config).state_dict())
    info = WeightsInfo(seeds.SHA, len(weights))
    return ModelManifest("radar-flow", "v1", info, config.to_dict()), weights


def _safetensors_strategy() -> st.SearchStrategy[bytes]:
    files = (*seeds.safetensors_files(), _model()[1])

    def header_of(data: bytes) -> tuple[Any, bytes]:
        (length,) = struct.unpack_from("<Q", data)
        return json.loads(data[8 : 8 + length]), data[8 + length :]

    split = [header_of(f) for f in files]
    edited = st.sampled_from(split).flatmap(
        lambda parts: mutated_docs([parts[0]]).map(
            lambda doc: length_prefixed(json.dumps(doc).encode(), parts[1])
        )
    )
    return st.one_of(mutated_bytes(files, seeds.safetensors_hot), edited)


def run_safetensors(data: bytes) -> None:
    """A federated update (ingest: only UpdateRejectedError) and the edge's weight loader
    (only ModelLoadError)."""
    from edge_agent.errors import ModelLoadError
    from edge_agent.model_runtime import load_network

    with contextlib.suppress(UpdateRejectedError):
        load_update(data)
    with contextlib.suppress(ModelLoadError):
        load_network(_model()[0], data)


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target("mcap", _mcap_strategy, run_mcap, "validate_log: none; readers: LogError"),
        Target("cdr", _cdr_strategy, run_cdr, "CdrError, LogError, ValueError, struct.error"),
        Target(
            "image", lambda: mutated_bytes(seeds.images()), run_image, "ImageFrame.decode: LogError"
        ),
        Target("records", _records_strategy, run_records, "InvalidInputError"),
        Target("json", _json_strategy, run_json, "InvalidInputError; parse_json: ManifestError"),
        Target("offer", _offer_strategy, run_offer, "ModelPackError"),
        Target(
            "safetensors",
            _safetensors_strategy,
            run_safetensors,
            "load_update: UpdateRejectedError; load_network: ModelLoadError",
        ),
    )
}
