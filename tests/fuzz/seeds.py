"""Valid inputs the fuzz targets start from, each made by the project's own writers and signers
(built once per process, deterministic: fixed seeds and a fixed signing key)."""

from __future__ import annotations

import functools
import struct
import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from shared.logs import LogWriter
from shared.logs.messages import (
    encode_camera_info,
    encode_compressed_image,
    encode_imu,
    encode_nav_sat_fix,
    encode_tf,
)
from shared.logs.pointcloud import encode_pointcloud
from shared.logs.schemas import (
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    IMU,
    NAV_SAT_FIX,
    POINT_CLOUD2,
    TF_MESSAGE,
)
from shared.protocol import ChunkAck, CommitReply, CommitRequest, StatusReply, UploadRef
from shared.protocol.signing import public_key_of
from shared.releases import (
    ModelManifest,
    ModelOffer,
    ModelRelease,
    WeightsInfo,
    manifest_digest,
    sign_manifest,
    sign_release,
)
from tests.shared.logs import bombs
from tests.shared.logs.builders import (
    T0,
    camera_info,
    gnss_fix,
    imu_sample,
    jpeg,
    radar_frame,
    static_transforms,
)

#: A fixed signing key: the seeds are the same bytes in every run.
PRIVATE_KEY = bytes(range(32))
PUBLIC_KEY = public_key_of(PRIVATE_KEY)
SHA = "ab" * 32
NOW_S = 1_800_000_000.0


def _drive(path: Path, compression: str, chunk_size: int) -> None:
    with LogWriter(path, chunk_size=chunk_size, compression=compression) as w:  # type: ignore[arg-type]
        w.write_tf_static(T0, list(static_transforms()))
        w.write_camera_info(T0, camera_info(T0))
        for i in range(24):
            t = T0 + i * 10_000_000
            sample = imu_sample(t, i, orientation=i % 2 == 0)
            w.write_imu(t, sample.accel, sample.gyro, sample.orientation)
            if i % 6 == 0:
                w.write_radar(t, radar_frame(t, i, n=8).points)
            if i % 12 == 0:
                w.write_image(t, jpeg(i, 16, 16))
                w.write_gnss(t, gnss_fix(t, i))


@functools.cache
def mcap_logs() -> tuple[bytes, ...]:
    """Small real logs (a few KB): zstd, lz4 and uncompressed chunks, one chunk or several, and
    cut copies without their footer; and the 107-byte bomb."""
    out: list[bytes] = []
    with tempfile.TemporaryDirectory() as tmp:
        for compression, chunk_size in (("zstd", 1500), ("lz4", 1 << 20), ("none", 1200)):
            path = Path(tmp) / f"{compression}.mcap"
            _drive(path, compression, chunk_size)
            data = path.read_bytes()
            out += [data, data[: len(data) * 2 // 3]]
    return (*out, bombs.tiny_claim_bomb())


def record_offsets(data: bytes) -> list[int]:
    """Offsets worth editing in an MCAP: each top-level record's opcode and length, and the
    first few 8-byte fields of its body (chunk sizes, offsets, summary pointers)."""
    spots, pos = [], 8
    while pos + 9 <= len(data):
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        spots += [pos, pos + 1] + [pos + 9 + 8 * k for k in range(min(6, length // 8))]
        if length > len(data):
            break
        pos += 9 + length
    return spots


@functools.cache
def cdr_messages() -> dict[str, tuple[bytes, ...]]:
    """Encoded messages of every type the readers decode, a few of each."""
    return {
        IMU: tuple(
            encode_imu(T0 + i, s.accel, s.gyro, s.orientation, "base_link")
            for i, s in ((i, imu_sample(T0, i, orientation=i % 2 == 0)) for i in range(3))
        ),
        COMPRESSED_IMAGE: (encode_compressed_image(T0, jpeg(0, 16, 16), "jpeg", "camera"),),
        CAMERA_INFO: (encode_camera_info(T0, camera_info(T0)),),
        POINT_CLOUD2: tuple(
            encode_pointcloud(T0, radar_frame(T0, i, n).points, "radar")
            for i, n in ((0, 0), (1, 3), (2, 12))
        ),
        TF_MESSAGE: (encode_tf(T0, list(static_transforms())),),
        NAV_SAT_FIX: (encode_nav_sat_fix(T0, gnss_fix(T0, 0)),),
    }


@functools.cache
def images() -> tuple[bytes, ...]:
    """A small real JPEG and PNG."""
    import cv2

    picture = (np.random.default_rng(0).random((24, 32, 3)) * 255).astype(np.uint8)
    return tuple(cv2.imencode(ext, picture)[1].tobytes() for ext in (".jpg", ".png"))


def request_docs() -> dict[str, list[Any]]:
    """Valid JSON documents of each request record and reply, by decoder name."""
    ref = UploadRef(SHA, 5_000_000, 1 << 20)
    fields = {**ref.to_fields(), "chunk_sha256": SHA, "v": 1, "vehicle": "car-a",
              "ts_ns": 1, "nonce": "00" * 16, "sig": "00" * 64}  # fmt: skip
    fed = {"round": "r-1", "sha256": SHA, "size": 1000, "n_pairs": 10,
           "loss_before": 0.5, "loss_after": 0.25}  # fmt: skip
    fed_reply = {"v": 1, "round": "r-1", "vehicle": "car-a", "sha256": SHA,
                 "object_key": "fed/r-1/car-a.safetensors", "duplicate": False,
                 "delta_norm": 0.125}  # fmt: skip
    return {
        "upload_ref": [ref.to_fields(), fields],
        "chunk_header": [fields],
        "commit_request": [CommitRequest(ref, ref.n_chunks, {"a": "b"}).to_json()],
        "chunk_ack": [ChunkAck(3, True).to_json()],
        "status_reply": [
            StatusReply("partial", 5, ((0, 2), (3, 4))).to_json(),
            StatusReply("quarantined", 5, (), "quarantine/a/b.mcap", ("truncated:x",)).to_json(),
        ],
        "commit_reply": [CommitReply("committed", "logs/a/b.mcap", (), True).to_json()],
        "fed_update_header": [fed],
        "fed_update_reply": [fed_reply],
    }


@functools.cache
def offer_parts() -> tuple[ModelOffer, bytes]:
    """A signed offer (release and manifest) and its JSON bytes."""
    manifest = sign_manifest(
        ModelManifest(
            "radar-flow", "v3", WeightsInfo(SHA, 1000), {"schema_version": 1, "hidden": 8},
            training={"logs": 3}, metrics={"epe_m": 0.25}, created_at="2026-12-13T13:00:00Z",
        ),
        PRIVATE_KEY,
    )  # fmt: skip
    release = sign_release(
        ModelRelease("radar-flow", "v3", 7, manifest_digest(manifest), "2026-12-13T13:00:00Z"),
        PRIVATE_KEY,
    )
    offer = ModelOffer(release, manifest)
    return offer, offer.to_json()


@functools.cache
def safetensors_files() -> tuple[bytes, ...]:
    """Small real safetensors files: several dtypes and shapes, an empty and a scalar tensor."""
    from safetensors.numpy import save

    g = np.random.default_rng(0)
    return (
        save({"w": g.normal(size=(3, 4)).astype(np.float32), "b": np.arange(4, dtype=np.int64)}),
        save({"h": g.normal(size=(2, 2, 2)).astype(np.float16), "m": np.array([True, False])}),
        save({"e": np.zeros((0, 3), np.float32), "s": np.array(2.5, np.float64)}),
    )


def safetensors_hot(data: bytes) -> list[int]:
    """Offsets of the header length and of each digit in the header's JSON."""
    (length,) = struct.unpack_from("<Q", data) if len(data) >= 8 else (0,)
    header = data[8 : 8 + min(length, 4096)]
    return [0, 4] + [8 + i for i, c in enumerate(header) if chr(c).isdigit()]
