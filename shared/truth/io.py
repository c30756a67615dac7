"""The ground-truth side files of a simulated log: ``<log>.gt.npz`` and ``<log>.depth.npz``.

Plain ``.npz`` archives (``numpy.load`` reads them without this project; every key is listed in
docs/simulator.md), written with fixed zip timestamps so the same drive gives the same bytes.
Ragged per-frame data are concatenated with ``*_offsets`` (frame ``k`` owns rows
``offsets[k]:offsets[k+1]``). Never part of the MCAP: only evaluation reads them. Keys are
only ever added (the schema version stays 1): optional ones such as ``camera_time_offset_ns``,
``camera_capture_t_ns``, ``camera_D``, ``camera_readout_s`` and ``camera_exposure_s`` appear
only in drives simulated with those traits, and the accessors default them.
"""

from __future__ import annotations

import io
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared.files import atomic_writer
from shared.truth.errors import TruthError, TruthNotFoundError

SCHEMA_VERSION = 1
_DATE = (1980, 1, 1, 0, 0, 0)
REQUIRED = (
    "schema_version",
    "scenario",
    "seed",
    "body_t_ns",
    "body_position",
    "body_quaternion",
    "body_velocity",
    "T_body_camera",
    "T_body_radar",
    "camera_K",
    "radar_t_ns",
    "radar_capture_t_ns",
    "radar_next_capture_t_ns",
    "radar_pose",
    "radar_offsets",
    "radar_points",
    "radar_flow",
    "radar_instance",
    "radar_dynamic",
    "radar_kind",
    "camera_t_ns",
    "camera_pose",
    "camera_size",
    "camera_dynamic_mask",
    "camera_visible_offsets",
    "camera_visible_ids",
    "instance_id",
    "instance_kind",
    "instance_moving",
    "instance_target",
)


def write_npz(path: Path, arrays: dict[str, Any]) -> None:
    """A deflated ``.npz`` whose bytes depend on the arrays only (written atomically and
    durably, :mod:`shared.files`)."""
    with (
        atomic_writer(path) as f,
        zipfile.ZipFile(f, "w", zipfile.ZIP_DEFLATED, compresslevel=6) as zf,
    ):
        for name in sorted(arrays):
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(arrays[name]), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_DATE)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            zf.writestr(info, buf.getvalue())


@dataclass(frozen=True)
class DriveTruth:
    """A loaded ``.gt.npz``: the arrays by key, with per-frame accessors."""

    path: Path
    arrays: dict[str, NDArray[Any]]

    def __getitem__(self, key: str) -> NDArray[Any]:
        return self.arrays[key]

    @property
    def radar_frames(self) -> int:
        """Number of radar frames."""
        return len(self.arrays["radar_t_ns"])

    @property
    def camera_frames(self) -> int:
        """Number of camera frames."""
        return len(self.arrays["camera_t_ns"])

    def radar(self, k: int) -> dict[str, NDArray[Any]]:
        """Points, flow, instance, dynamic and kind of radar frame ``k``."""
        lo, hi = self.arrays["radar_offsets"][k], self.arrays["radar_offsets"][k + 1]
        return {
            key: self.arrays[f"radar_{key}"][lo:hi]
            for key in ("points", "flow", "instance", "dynamic", "kind")
        }

    def dynamic_mask(self, k: int) -> NDArray[np.bool_]:
        """The (H, W) dynamic mask of camera frame ``k``."""
        w = int(self.arrays["camera_size"][0])
        return np.unpackbits(self.arrays["camera_dynamic_mask"][k], axis=-1, count=w).astype(bool)

    @property
    def camera_time_offset_ns(self) -> int:
        """Camera stamp minus true capture time (0 when the file has no such key: a drive
        simulated without a camera offset, or before the key existed)."""
        value = self.arrays.get("camera_time_offset_ns")
        return 0 if value is None else int(value)

    @property
    def radar_time_offset_ns(self) -> int:
        """Radar stamp minus true capture time (0 when absent)."""
        value = self.arrays.get("radar_time_offset_ns")
        return 0 if value is None else int(value)

    @property
    def camera_capture_t_ns(self) -> NDArray[np.int64]:
        """True capture times of the camera frames (the stamps less the camera's offset)."""
        return self.arrays["camera_t_ns"] - self.camera_time_offset_ns

    def visible_targets(self, k: int) -> NDArray[np.int32]:
        """Instance ids of the targets visible in camera frame ``k``."""
        off = self.arrays["camera_visible_offsets"]
        return self.arrays["camera_visible_ids"][off[k] : off[k + 1]]


def _read(path: Path) -> dict[str, NDArray[Any]]:
    if not path.is_file():
        raise TruthNotFoundError(f"{path}: no such ground-truth file")
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
        raise TruthError(f"{path}: not a readable .npz archive: {err}") from err


def load_truth(path: Path | str) -> DriveTruth:
    """Load and check a ``.gt.npz``.

    Raises:
        TruthNotFoundError: the file does not exist.
        TruthError: unreadable, missing keys, inconsistent offsets or an unknown schema.
    """
    path = Path(path)
    arrays = _read(path)
    version = arrays.get("schema_version")
    if version is None or int(np.asarray(version).ravel()[0]) != SCHEMA_VERSION:
        raise TruthError(
            f"{path}: schema_version {None if version is None else version.tolist()}"
            f" is not {SCHEMA_VERSION}"
        )
    missing = [k for k in REQUIRED if k not in arrays]
    if missing:
        raise TruthError(f"{path}: missing keys {missing}")
    off = arrays["radar_offsets"]
    if len(off) != len(arrays["radar_t_ns"]) + 1 or off[-1] != len(arrays["radar_points"]):
        raise TruthError(f"{path}: radar_offsets do not match radar_t_ns / radar_points")
    if len(arrays["camera_dynamic_mask"]) != len(arrays["camera_t_ns"]):
        raise TruthError(f"{path}: camera_dynamic_mask does not match camera_t_ns")
    return DriveTruth(path, arrays)


def load_depth(path: Path | str) -> dict[str, NDArray[Any]]:
    """Load a ``.depth.npz`` (depth-sensor clouds); same errors as :func:`load_truth`."""
    path = Path(path)
    arrays = _read(path)
    for key in ("schema_version", "depth_t_ns", "depth_offsets", "depth_points"):
        if key not in arrays:
            raise TruthError(f"{path}: missing key {key!r}")
    return arrays
