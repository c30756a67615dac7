"""Radar point clouds of other drivers to the contract's columns x, y, z, v_r, rcs.

The Doppler field is named by flag or found by name (the aliases of
:data:`shared.logs.pointcloud.ALIASES`, which include TI ti_mmwave's ``velocity``); the RCS
column takes the field named by flag, else ``rcs``, ``intensity``, ``snr``, ``snr_db`` or
``power`` (whatever the sensor reports of echo strength), else 0. The cloud is then decoded by
the log package's own PointCloud2 reader, so every layout it accepts is accepted here.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from shared.logs.cdr import CdrError
from shared.logs.errors import LogError
from shared.logs.importers.errors import ImportSourceError
from shared.logs.pointcloud import ALIASES, decode_pointcloud

DOPPLER_NAMES = (*ALIASES["v_r"], "v_doppler_mps")
STRENGTH_NAMES = ("rcs", "intensity", "snr", "snr_db", "power")


def _pick(names: list[str], wanted: str | None, candidates: tuple[str, ...]) -> str | None:
    if wanted is not None:
        return wanted if wanted in names else None
    lower = {n.lower(): n for n in reversed(names)}
    return next((lower[c] for c in candidates if c in lower), None)


class RadarFields:
    """The choice of Doppler and strength fields for one topic, made on its first cloud."""

    def __init__(self, topic: str, doppler: str | None, strength: str | None) -> None:
        self.topic = topic
        self._wanted = (doppler, strength)
        self.doppler: str | None = None
        self.strength: str | None = None
        self._chosen = False

    def choose(self, names: list[str]) -> None:
        """Pick the fields; ImportSourceError listing the cloud's fields when none is Doppler."""
        doppler, strength = self._wanted
        self.doppler = _pick(names, doppler, DOPPLER_NAMES)
        if self.doppler is None:
            how = f"no field {doppler!r}" if doppler else "no Doppler field"
            raise ImportSourceError(
                f"{self.topic}: {how} in the PointCloud2 (fields: {', '.join(names)}); "
                "name the radial-velocity field with --doppler-field"
            )
        self.strength = _pick(names, strength, STRENGTH_NAMES)
        if strength is not None and self.strength is None:
            raise ImportSourceError(
                f"{self.topic}: no field {strength!r} in the PointCloud2 (fields: "
                f"{', '.join(names)})"
            )
        self._chosen = True

    def renamed(self, name: str) -> str:
        """The name a field takes so the log reader finds the chosen columns, and only them."""
        if name == self.doppler:
            return "v_r"
        if name == self.strength:
            return "rcs"
        taken = {*ALIASES["v_r"], *ALIASES["rcs"]}
        return f"source_{name}" if name.lower() in taken else name

    def points(self, msg: Any, typestore: Any, sign: float) -> np.ndarray:
        """(N, 5) float32 x, y, z, v_r (× ``sign``), rcs of one rosbags PointCloud2 message."""
        names = [str(f.name) for f in msg.fields]
        if not self._chosen:
            self.choose(names)
        elif self.doppler not in names:
            raise ImportSourceError(f"{self.topic}: a cloud lacks field {self.doppler!r}")
        types = typestore.types
        field_type = types["sensor_msgs/msg/PointField"]
        fields = [
            field_type(
                name=self.renamed(str(f.name)), offset=f.offset, datatype=f.datatype, count=f.count
            )
            for f in msg.fields
        ]
        stamp = types["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
        cloud = types["sensor_msgs/msg/PointCloud2"](
            header=types["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
            height=msg.height,
            width=msg.width,
            fields=fields,
            is_bigendian=msg.is_bigendian,
            point_step=msg.point_step,
            row_step=msg.row_step,
            data=np.asarray(msg.data, np.uint8),
            is_dense=msg.is_dense,
        )
        try:
            frame = decode_pointcloud(typestore.serialize_cdr(cloud, "sensor_msgs/msg/PointCloud2"))
        except (CdrError, LogError, ValueError) as err:
            raise ImportSourceError(f"{self.topic}: undecodable PointCloud2: {err}") from err
        pts = frame.points.copy()
        pts[:, 3] *= sign
        if self.strength is None:
            pts[:, 4] = 0.0
        return pts
