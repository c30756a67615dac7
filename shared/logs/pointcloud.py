"""sensor_msgs/msg/PointCloud2 for radar scans.

The writer emits one row of points with five little-endian FLOAT32 fields x, y, z, v_r, rcs
(point_step 20). The reader takes any cloud: it finds each radar column by field name (with the
aliases other radar drivers use), honours offset, datatype, point/row step and byte order, and
fills a column the cloud lacks with NaN, naming it in ``RadarFrame.missing_fields``.
"""

from __future__ import annotations

import struct
from functools import lru_cache

import numpy as np

from shared.logs.cdr import CDR_LE, CdrError, CdrReader, CdrWriter
from shared.logs.messages import read_header, split_stamp, write_header
from shared.logs.records import RADAR_COLUMNS, RadarFrame

FLOAT32 = 7
#: PointField datatype code to numpy type.
DATATYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
#: Field names accepted for each radar column, case-insensitive, first match wins.
ALIASES: dict[str, tuple[str, ...]] = {
    "x": ("x",),
    "y": ("y",),
    "z": ("z",),
    "v_r": ("v_r", "vr", "radial_velocity", "doppler", "velocity"),
    "rcs": ("rcs",),
}
POINT_STEP = 4 * len(RADAR_COLUMNS)
_STANDARD_FIELDS = [(name, 4 * i, FLOAT32, 1) for i, name in enumerate(RADAR_COLUMNS)]
_STAMP = struct.Struct("<iI")
_COUNTS = struct.Struct("<II")
_COUNTS3 = struct.Struct("<III")  # point_step, row_step, data length


@lru_cache(maxsize=64)
def _layout(frame_id: str) -> tuple[bytes, bytes]:
    """The constant parts of our clouds: frame id (after the stamp), and fields + is_bigendian.

    Every field after the header is 4-byte aligned, so the bytes between the stamp and the point
    data depend on the frame id alone; only the stamp, the counts and the data vary.
    """
    w = CdrWriter()
    write_header(w, 0, frame_id)
    w.align(4)
    frame = w.getvalue()[12:]
    w = CdrWriter()
    w.uint32(len(_STANDARD_FIELDS))
    for name, offset, datatype, count in _STANDARD_FIELDS:
        w.string(name)
        w.uint32(offset)
        w.uint8(datatype)
        w.uint32(count)
    w.boolean(False)  # is_bigendian
    w.align(4)
    return frame, w.getvalue()[4:]


def encode_pointcloud(t_ns: int, points: np.ndarray, frame_id: str) -> bytes:
    """One PointCloud2 of N points (rows x, y, z, v_r, rcs); dense when every xyz is finite."""
    pts = np.ascontiguousarray(points, dtype="<f4")
    n = len(pts)
    frame, fields = _layout(frame_id)
    dense = b"\x01" if np.isfinite(pts[:, :3]).all() else b"\x00"
    return b"".join(
        (
            CDR_LE,
            _STAMP.pack(*split_stamp(t_ns)),
            frame,
            _COUNTS.pack(1, n),
            fields,
            _COUNTS3.pack(POINT_STEP, POINT_STEP * n, POINT_STEP * n),
            pts.tobytes(),
            dense,
        )
    )


def _find(fields: list[tuple[str, int, int, int]], column: str) -> tuple[int, int] | None:
    by_name: dict[str, tuple[int, int, int]] = {}
    for name, offset, datatype, count in fields:
        by_name.setdefault(name.lower(), (offset, datatype, count))
    for alias in ALIASES[column]:
        found = by_name.get(alias)
        if found is not None and found[2] > 0:
            return found[0], found[1]
    return None


def _check_rows(size: int, height: int, width: int, point_step: int, row_step: int) -> None:
    """CdrError unless ``size`` bytes of data hold ``height`` rows of ``width`` points: checked
    before anything is allocated for them (a header may claim billions of points)."""
    used = width * point_step
    if height and width and not point_step:
        raise CdrError(f"{height * width} points of point_step 0")
    if row_step < used:
        raise CdrError(f"row_step {row_step} is smaller than width x point_step {used}")
    if height and size < (height - 1) * row_step + used:
        raise CdrError(f"data has {size} bytes, fewer than {height} rows of {row_step}")


def _packed_rows(raw: memoryview, height: int, width: int, point_step: int, row_step: int) -> bytes:
    """The point bytes without any padding at the end of each row."""
    _check_rows(len(raw), height, width, point_step, row_step)
    used = width * point_step
    if row_step == used:
        return bytes(raw[: height * used])
    return b"".join(bytes(raw[i * row_step : i * row_step + used]) for i in range(height))


def decode_pointcloud(data: bytes | memoryview) -> RadarFrame:
    """One PointCloud2 as a radar frame (see the module docstring for other layouts)."""
    r = CdrReader(data)
    t_ns, frame_id = read_header(r)
    height, width = (int(v) for v in r.unpack("II", 4))
    standard = _layout(frame_id)[1]
    if r.byte_order == "<" and data[r.pos : r.pos + len(standard)] == standard:
        r.pos += len(standard)  # our own field list: skip parsing it field by field
        point_step, row_step = (int(v) for v in r.unpack("II", 4))
        raw = r.uint8_sequence()
        n = height * width
        if point_step == POINT_STEP and row_step == POINT_STEP * width and len(raw) == 20 * n:
            return RadarFrame(t_ns, np.frombuffer(raw, "<f4").reshape(n, 5).copy(), frame_id)
        r = CdrReader(data)  # an odd step or size: read it the general way
        read_header(r)
        r.unpack("II", 4)
    fields = []
    for _ in range(r.uint32()):
        name = r.string()
        offset = r.uint32()
        datatype = r.uint8()
        fields.append((name, offset, datatype, r.uint32()))
    big_endian = r.boolean()
    point_step, row_step = (int(v) for v in r.unpack("II", 4))
    raw = r.uint8_sequence()
    n = height * width
    if (
        fields == _STANDARD_FIELDS
        and not big_endian
        and point_step == POINT_STEP
        and row_step == POINT_STEP * width
        and len(raw) == POINT_STEP * n
    ):
        points = np.frombuffer(raw, "<f4").reshape(n, 5).copy()
        return RadarFrame(t_ns, points, frame_id)

    order = ">" if big_endian else "<"
    names, formats, offsets, missing = [], [], [], []
    for column in RADAR_COLUMNS:
        found = _find(fields, column)
        if found is None:
            missing.append(column)
            continue
        offset, datatype = found
        base = DATATYPES.get(datatype)
        if base is None:
            raise CdrError(f"field for {column} has unknown datatype {datatype}")
        if offset + int(base[1]) > point_step:
            raise CdrError(f"field for {column} at {offset} overruns point_step {point_step}")
        names.append(column)
        formats.append(order + base)
        offsets.append(offset)
    _check_rows(len(raw), height, width, point_step, row_step)
    points = np.full((n, 5), np.nan, np.float32)
    if n and names:
        dtype = np.dtype(
            {"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step}
        )
        rows = np.frombuffer(_packed_rows(raw, height, width, point_step, row_step), dtype)
        for column in names:
            points[:, RADAR_COLUMNS.index(column)] = rows[column]
    return RadarFrame(t_ns, points, frame_id, tuple(missing))
