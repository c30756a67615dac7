"""What Foxglove's readers say about a log (deploy/dev/foxglove/read_mcap.mjs under node), and
the same facts as the Python side sees them: the ``mcap`` package and shared.logs."""

from __future__ import annotations

import hashlib
import json
import math
import shutil
import subprocess
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader

from shared.logs import (
    RADAR_COLUMNS,
    CameraInfo,
    GnssFix,
    ImageFrame,
    ImuSample,
    RadarFrame,
    StaticTransform,
    inspect_log,
    iter_messages,
)
from shared.logs.limits import DEFAULT_LIMITS
from shared.logs.pointcloud import FLOAT32, POINT_STEP
from tests.system_parts import part_missing

READER_DIR = Path(__file__).resolve().parents[2] / "deploy" / "dev" / "foxglove"
SCRIPT = READER_DIR / "read_mcap.mjs"
INSTALLED = READER_DIR / "node_modules" / ".installed"  # written by `make foxglove`


def node() -> str:
    """The node executable, with the pinned Foxglove packages installed; else part_missing."""
    found = shutil.which("node")
    if found is None:
        part_missing("node is not installed (make sysdeps installs it)")
    if not INSTALLED.is_file():
        part_missing(f"the Foxglove packages are not installed in {READER_DIR} (make foxglove)")
    return found


def foxglove_read(path: Path, *extra: str) -> tuple[int, dict[str, Any]]:
    """(exit status, JSON report) of the Foxglove reader on ``path``, every message listed."""
    limit = str(DEFAULT_LIMITS.chunk_bytes)  # the same chunk bound as our own reader
    args = [node(), str(SCRIPT), str(path), "--every", "--max-chunk-bytes", limit, *extra]
    done = subprocess.run(args, capture_output=True, text=True, timeout=120, check=False)
    if done.returncode not in (0, 1):
        raise AssertionError(f"read_mcap.mjs exited {done.returncode}: {done.stderr}")
    return done.returncode, json.loads(done.stdout)


def mcap_view(path: Path) -> dict[str, dict[str, Any]]:
    """Per topic, as the independent ``mcap`` package reads it: schema, encodings, log times."""
    view: dict[str, dict[str, Any]] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        for channel in summary.channels.values():
            schema = summary.schemas[channel.schema_id]
            view[channel.topic] = {
                "schema": schema.name,
                "schema_encoding": schema.encoding,
                "message_encoding": channel.message_encoding,
                "log_times": [],
            }
        for _, channel, message in reader.iter_messages(log_time_order=True):
            view[channel.topic]["log_times"].append(str(message.log_time))
    return view


def shared_logs_counts(path: Path) -> dict[str, tuple[str, int]]:
    """Per topic (schema name, message count), as shared.logs' inspect_log reports."""
    return {t.topic: (t.schema_name, t.count) for t in inspect_log(path).topics}


def expected_messages(path: Path) -> dict[str, list[dict[str, Any]]]:
    """Per topic, each message's fields as shared.logs decodes them, in ROS 2 field names."""
    out: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for m in iter_messages(path):
        out[m.topic].append(_fields(m.record, m.log_time_ns))
    return dict(out)


def _number(value: float) -> float | str:
    """A float as read_mcap.mjs writes it: NaN and infinities as JavaScript spells them."""
    value = float(value)
    if math.isnan(value):
        return "NaN"
    if math.isinf(value):
        return "Infinity" if value > 0 else "-Infinity"
    return value


def _numbers(values: Any) -> list[float | str]:
    return [_number(v) for v in np.asarray(values, dtype=np.float64).ravel()]


def _xyz(v: Any, names: str = "xyz") -> dict[str, float | str]:
    return dict(zip(names, _numbers(v), strict=True))


def _header(t_ns: int, frame_id: str) -> dict[str, Any]:
    sec, nanosec = divmod(t_ns, 1_000_000_000)
    return {"stamp": {"sec": sec, "nanosec": nanosec}, "frame_id": frame_id}


def _digest(data: bytes) -> dict[str, Any]:
    return {"length": len(data), "sha256": hashlib.sha256(data).hexdigest()}


def _fields(record: Any, log_time_ns: int) -> dict[str, Any]:
    if isinstance(record, ImuSample):
        known = record.orientation is not None
        q = record.orientation if known else [0.0, 0.0, 0.0, 1.0]
        return {
            "header": _header(record.t_ns, record.frame_id),
            "orientation": _xyz(q, "xyzw"),
            "orientation_covariance": [0.0 if known else -1.0] + [0.0] * 8,
            "angular_velocity": _xyz(record.gyro),
            "linear_acceleration": _xyz(record.accel),
        }
    if isinstance(record, ImageFrame):
        return {
            "header": _header(record.t_ns, record.frame_id),
            "format": record.format,
            "data": _digest(record.data),
        }
    if isinstance(record, CameraInfo):
        return {
            "header": _header(record.t_ns, record.frame_id),
            "height": record.height,
            "width": record.width,
            "distortion_model": record.distortion_model,
            "d": _numbers(record.D),
            "k": _numbers(record.K),
            "r": _numbers(record.R),
            "p": _numbers(record.P),
            "binning_x": record.binning_x,
            "binning_y": record.binning_y,
        }
    if isinstance(record, RadarFrame):
        return _cloud(record)
    if isinstance(record, GnssFix):
        return {
            "header": _header(record.t_ns, record.frame_id),
            "status": {"status": record.status, "service": record.service},
            "latitude": _number(record.latitude),
            "longitude": _number(record.longitude),
            "altitude": _number(record.altitude),
            "position_covariance": _numbers(record.covariance),
            "position_covariance_type": record.covariance_type,
        }
    if isinstance(record, tuple) and all(isinstance(tf, StaticTransform) for tf in record):
        return {"transforms": [_transform(tf, log_time_ns) for tf in record]}
    raise TypeError(f"no expected fields for {type(record).__name__}")


def _cloud(frame: RadarFrame) -> dict[str, Any]:
    points = np.ascontiguousarray(frame.points, dtype="<f4")
    n = len(points)
    return {
        "header": _header(frame.t_ns, frame.frame_id),
        "height": 1,
        "width": n,
        "fields": [
            {"name": name, "offset": 4 * i, "datatype": FLOAT32, "count": 1}
            for i, name in enumerate(RADAR_COLUMNS)
        ],
        "is_bigendian": False,
        "point_step": POINT_STEP,
        "row_step": POINT_STEP * n,
        "data": _digest(points.tobytes()),
        "is_dense": bool(np.isfinite(points[:, :3]).all()),
        "first_point": dict(zip(RADAR_COLUMNS, _numbers(points[0]), strict=True)) if n else None,
    }


def _transform(tf: StaticTransform, t_ns: int) -> dict[str, Any]:
    return {
        "header": _header(t_ns, tf.parent),
        "child_frame_id": tf.child,
        "transform": {
            "translation": _xyz(tf.translation),
            "rotation": _xyz(tf.quaternion, "xyzw"),
        },
    }


def subset(decoded: Any, expected: Any) -> Any:
    """``decoded`` cut down to the keys ``expected`` has, recursively, to compare with ==."""
    if isinstance(expected, dict) and isinstance(decoded, dict):
        return {k: subset(decoded.get(k), v) for k, v in expected.items()}
    if isinstance(expected, list) and isinstance(decoded, list) and len(expected) == len(decoded):
        return [subset(d, e) for d, e in zip(decoded, expected, strict=True)]
    return decoded
