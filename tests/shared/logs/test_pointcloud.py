"""PointCloud2 from other drivers: other fields, datatypes, byte order, row padding."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from shared.logs import LogError, RadarFrame, TopicNames, read_log
from shared.logs.pointcloud import decode_pointcloud

TS = get_typestore(Stores.ROS2_HUMBLE)
TYPE = "sensor_msgs/msg/PointCloud2"
FLOAT32, FLOAT64, INT16, UINT8 = 7, 8, 3, 2


def _cloud(
    fields: list[tuple[str, int, int]],
    rows: np.ndarray,
    *,
    height: int = 1,
    row_pad: int = 0,
    big_endian: bool = False,
) -> Any:
    """A PointCloud2 (rosbags message) whose points are the records of a structured array."""
    n = len(rows)
    width = n // height
    step = rows.dtype.itemsize
    data = rows.tobytes()
    if row_pad:
        data = b"".join(
            data[i * width * step : (i + 1) * width * step] + b"\xee" * row_pad
            for i in range(height)
        )
    time = TS.types["builtin_interfaces/msg/Time"](sec=12, nanosec=34)
    return TS.types[TYPE](
        header=TS.types["std_msgs/msg/Header"](stamp=time, frame_id="radar_front"),
        height=height,
        width=width,
        fields=[
            TS.types["sensor_msgs/msg/PointField"](name=name, offset=offset, datatype=dt, count=1)
            for name, offset, dt in fields
        ],
        is_bigendian=big_endian,
        point_step=step,
        row_step=width * step + row_pad,
        data=np.frombuffer(data, np.uint8),
        is_dense=True,
    )


def _decode(msg: Any) -> RadarFrame:
    return decode_pointcloud(TS.serialize_cdr(msg, TYPE).tobytes())


def _xyzi(n: int, order: str = "<") -> np.ndarray:
    rows = np.zeros(
        n,
        dtype=np.dtype(
            [
                ("x", order + "f4"),
                ("y", order + "f4"),
                ("z", order + "f4"),
                ("intensity", order + "f4"),
            ]
        ),
    )
    g = np.random.default_rng(0)
    for name in rows.dtype.names:  # type: ignore[union-attr]
        rows[name] = g.normal(size=n)
    return rows


def test_a_cloud_of_x_y_z_intensity_gets_nan_radial_velocity_and_rcs_flagged() -> None:
    rows = _xyzi(7)
    fields = [("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 12, FLOAT32)]

    frame = _decode(_cloud(fields, rows))

    assert frame.t_ns == 12_000_000_034
    assert frame.frame_id == "radar_front"
    assert frame.missing_fields == ("v_r", "rcs")
    assert np.array_equal(frame.xyz, np.column_stack([rows["x"], rows["y"], rows["z"]]))
    assert np.isnan(frame.v_r).all()
    assert np.isnan(frame.rcs).all()
    assert frame.finite_mask().all()


def test_fields_of_other_datatypes_offsets_and_alias_names_are_converted() -> None:
    dtype = np.dtype(
        {
            "names": ["pad", "x", "y", "z", "velocity", "RCS"],
            "formats": ["<u4", "<f8", "<f8", "<f8", "<i2", "u1"],
            "offsets": [0, 4, 12, 20, 28, 31],
            "itemsize": 36,
        }
    )
    rows = np.zeros(5, dtype)
    rows["x"] = [1.25, -2.5, 3.0, 4.0, 5.5]
    rows["y"] = np.arange(5) * 0.5
    rows["z"] = -1.0
    rows["velocity"] = [-3, -1, 0, 2, 30000]
    rows["RCS"] = [0, 1, 100, 200, 255]
    fields = [
        ("pad", 0, 6),
        ("x", 4, FLOAT64),
        ("y", 12, FLOAT64),
        ("z", 20, FLOAT64),
        ("velocity", 28, INT16),
        ("RCS", 31, UINT8),
    ]

    frame = _decode(_cloud(fields, rows))

    assert frame.missing_fields == ()
    assert frame.points.dtype == np.float32
    assert frame.xyz[:, 0].tolist() == [1.25, -2.5, 3.0, 4.0, 5.5]
    assert frame.v_r.tolist() == [-3, -1, 0, 2, 30000]
    assert frame.rcs.tolist() == [0, 1, 100, 200, 255]


def test_a_big_endian_cloud_is_converted() -> None:
    rows = _xyzi(6, order=">")
    fields = [("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("rcs", 12, FLOAT32)]

    frame = _decode(_cloud(fields, rows, big_endian=True))

    assert frame.missing_fields == ("v_r",)
    assert np.array_equal(frame.xyz[:, 1], rows["y"].astype("<f4"))
    assert np.array_equal(frame.rcs, rows["intensity"].astype("<f4"))


def test_an_organised_cloud_with_padded_rows_is_flattened_row_by_row() -> None:
    rows = _xyzi(12)
    fields = [("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("v_r", 12, FLOAT32)]

    frame = _decode(_cloud(fields, rows, height=3, row_pad=6))

    assert len(frame) == 12
    assert frame.missing_fields == ("rcs",)
    assert np.array_equal(frame.v_r, rows["intensity"])
    assert np.array_equal(frame.xyz[:, 2], rows["z"])


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ([("x", 14, FLOAT32)], "overruns point_step"),
        ([("x", 0, 42)], "unknown datatype"),
    ],
)
def test_impossible_field_layouts_are_refused(fields: list, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        _decode(_cloud(fields, _xyzi(3)))


def test_data_shorter_than_its_rows_is_refused() -> None:
    msg = _cloud([("x", 0, FLOAT32)], _xyzi(4))
    msg.data = msg.data[:-5]

    with pytest.raises(ValueError, match="fewer than"):
        _decode(msg)


def test_a_users_bag_with_an_intensity_cloud_reads_through_read_log(tmp_path: Path) -> None:
    rows = _xyzi(9)
    fields = [("x", 0, FLOAT32), ("y", 4, FLOAT32), ("z", 8, FLOAT32), ("intensity", 12, FLOAT32)]
    bad = _cloud([("x", 14, FLOAT32)], rows)
    with Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/radar/points", TYPE, typestore=TS)
        w.write(conn, 5, TS.serialize_cdr(_cloud(fields, rows), TYPE))
        other = w.add_connection("/broken/points", TYPE, typestore=TS)
        w.write(other, 6, TS.serialize_cdr(bad, TYPE))
    [path] = (tmp_path / "bag").glob("*.mcap")

    log = read_log(path)

    assert [f.missing_fields for f in log.radar] == [("v_r", "rcs")]
    assert np.array_equal(log.radar[0].xyz[:, 0], rows["x"])
    assert log.skipped == {"/broken/points": 1}
    with pytest.raises(
        LogError, match=r"/broken/points message at log time 6: .*point_step"
    ) as err:
        read_log(path, TopicNames(radar="/broken/points"))
    assert err.value.__cause__ is not None


@pytest.mark.parametrize(
    ("fields", "step", "message"),
    [
        ([("x", 0, FLOAT32)], 16, "fewer than"),  # a known field: the data is too short
        ([("intensity", 0, FLOAT32)], 16, "fewer than"),  # no radar column: still checked
        ([("intensity", 0, FLOAT32)], 0, "point_step 0"),  # points of no bytes
    ],
)
def test_a_cloud_claiming_billions_of_points_is_refused_before_allocating_them(
    fields: list, step: int, message: str
) -> None:
    msg = _cloud(fields, _xyzi(2))
    msg.height, msg.width = 1 << 16, 1 << 20  # 2^36 points: 1.3 TiB as (N, 5) float32
    msg.point_step, msg.row_step = step, step * msg.width
    with pytest.raises(ValueError, match=message):
        _decode(msg)
