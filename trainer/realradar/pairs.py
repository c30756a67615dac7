"""Real radar frame pairs in the raflow-demo JSON format, as model input.

One file is one pair of consecutive frames (RaFlow's ``demo_data``): ``pc1`` and ``pc2`` are
dicts of equal-length lists (``car_loc_x``, ``car_loc_y``, ``car_loc_z`` metres in the vehicle
frame, ``car_vel_r`` m/s, ``rcs``, ``power``, ``bev_*``, ``pose``), ``interval`` is the frame
gap in seconds, ``trans`` the 4x4 rigid transform mapping frame-2 coordinates into frame 1
(``T_12``; in these files ``inv(pc1.pose) @ pc2.pose``), and ``gt`` / ``mask`` the true flow
(N triples) and static mask (N values, 1 = static), empty where unknown.

Mapping to the model's ``(x, y, z, v_r, rcs)`` (see docs/real-radar.md for the checks):
``car_loc_*`` are taken as the radar frame of DESIGN §3 (x forward, y left, z up); ``car_vel_r``
is the raw relative radial velocity with the same sign (+ = receding) as the simulator's; ``rcs``
is used as is (dB, the simulator's unit is dBsm); ``power`` and the ``bev_*`` fields are unused.
The flow target of a static point follows DESIGN's ``pc1 + flow ≈ pc2``: ``T_21 = inv(trans)``.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from shared.geometry import se3_inv, static_flow
from trainer.data import PairSample
from trainer.realradar.errors import RealPairError, RealPairNotFoundError

CLOUD_KEYS = ("car_loc_x", "car_loc_y", "car_loc_z", "car_vel_r", "rcs")
TOP_KEYS = ("pc1", "pc2", "interval", "trans")
RIGID_TOL = 1e-3  # |RᵀR - I| and |det R - 1| allowed in ``trans`` (files store ~1e-15)


@dataclass(frozen=True)
class RealPair:
    """One real pair: clouds (N, 5)/(M, 5) ``(x, y, z, v_r, rcs)``, interval, odometry, truth.

    Attributes:
        name: the file's stem (``radar_seqs-0_samples-10``).
        path: the file read.
        pc1: frame-1 points, float32.
        pc2: frame-2 points, float32.
        dt: ``interval`` in seconds.
        T_12: ``trans`` as stored (frame-2 coordinates into frame 1).
        flow: true flow (N, 3) when the file has ``gt``, else None.
        static: true static mask (N,) when the file has ``mask``, else None.
    """

    name: str
    path: Path
    pc1: NDArray[np.float32]
    pc2: NDArray[np.float32]
    dt: float
    T_12: NDArray[np.float64]
    flow: NDArray[np.float32] | None = None
    static: NDArray[np.bool_] | None = None

    @property
    def T_21(self) -> NDArray[np.float64]:  # noqa: N802  (DESIGN: T_a_b)
        """Frame-1 coordinates into frame 2 (the model's and the metrics' convention)."""
        return se3_inv(self.T_12)

    @property
    def rigid_flow(self) -> NDArray[np.float64]:
        """The flow every frame-1 point would have if it were static: ``inv(trans) p - p``."""
        return static_flow(self.T_21, self.pc1[:, :3].astype(np.float64))

    @property
    def has_truth(self) -> bool:
        return self.flow is not None and self.static is not None

    def sample(self, max_points: int | None = None) -> PairSample:
        """The pair as a :class:`trainer.data.PairSample` (no targets), cut to ``max_points``."""
        s = PairSample(self.name, 0, self.pc1, self.pc2, self.dt)
        return s if max_points is None else s.truncated(max_points)


def _cloud(raw: Any, key: str, path: Path) -> NDArray[np.float32]:
    if not isinstance(raw, Mapping):
        raise RealPairError(f"{path}: {key} must be an object of lists, got {type(raw).__name__}")
    missing = [k for k in CLOUD_KEYS if k not in raw]
    if missing:
        raise RealPairError(f"{path}: {key} lacks {missing}")
    columns = []
    for k in CLOUD_KEYS:
        try:
            col = np.asarray(raw[k], dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise RealPairError(f"{path}: {key}.{k} is not a list of numbers") from err
        if col.ndim != 1:
            raise RealPairError(f"{path}: {key}.{k} must be a flat list, got shape {col.shape}")
        columns.append(col)
    lengths = {k: len(c) for k, c in zip(CLOUD_KEYS, columns, strict=True)}
    if len(set(lengths.values())) != 1:
        raise RealPairError(f"{path}: {key} lists differ in length: {lengths}")
    if lengths[CLOUD_KEYS[0]] == 0:
        raise RealPairError(f"{path}: {key} has no points")
    points = np.column_stack(columns)
    bad = ~np.isfinite(points)
    if bad.any():
        names = sorted({CLOUD_KEYS[j] for j in np.nonzero(bad)[1]})
        raise RealPairError(f"{path}: {key} has NaN or inf in {names}")
    return points.astype(np.float32)


def _transform(raw: Any, path: Path) -> NDArray[np.float64]:
    try:
        T = np.asarray(raw, dtype=np.float64)
    except (TypeError, ValueError) as err:
        raise RealPairError(f"{path}: trans is not a 4x4 matrix of numbers") from err
    if T.shape != (4, 4):
        raise RealPairError(f"{path}: trans must be 4x4, got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise RealPairError(f"{path}: trans has NaN or inf")
    R = T[:3, :3]
    ortho = float(np.abs(R.T @ R - np.eye(3)).max())
    det = float(np.linalg.det(R))
    last_row_ok = np.allclose(T[3], [0.0, 0.0, 0.0, 1.0], atol=RIGID_TOL)
    if ortho > RIGID_TOL or abs(det - 1.0) > RIGID_TOL or not last_row_ok:
        raise RealPairError(
            f"{path}: trans is not a rigid transform (|RᵀR - I| = {ortho:.2g}, "
            f"det R = {det:.6g}, last row {T[3].tolist()})"
        )
    return T


def _truth(
    data: Mapping[str, Any], n: int, path: Path
) -> tuple[NDArray[np.float32] | None, NDArray[np.bool_] | None]:
    gt_raw, mask_raw = data.get("gt", []), data.get("mask", [])
    if not (isinstance(gt_raw, list) and isinstance(mask_raw, list)):
        raise RealPairError(f"{path}: gt and mask must be lists")
    has_gt, has_mask = bool(len(gt_raw)), bool(len(mask_raw))
    if not has_gt and not has_mask:
        return None, None
    if has_gt != has_mask:
        raise RealPairError(f"{path}: gt and mask must both be given or both be empty")
    try:
        flow = np.asarray(gt_raw, dtype=np.float64)
        mask = np.asarray(mask_raw, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError) as err:
        raise RealPairError(f"{path}: gt or mask is not numeric") from err
    if flow.shape == (3, n) and n != 3:
        flow = flow.T  # stored as three lists (x, y, z)
    if flow.shape != (n, 3):
        raise RealPairError(f"{path}: gt must hold {n} flow vectors, got shape {flow.shape}")
    if mask.shape != (n,):
        raise RealPairError(f"{path}: mask must hold {n} values, got {mask.shape[0]}")
    if not (np.all(np.isfinite(flow)) and np.all(np.isfinite(mask))):
        raise RealPairError(f"{path}: gt or mask has NaN or inf")
    if not np.all((mask == 0) | (mask == 1)):
        raise RealPairError(f"{path}: mask values must be 0 (dynamic) or 1 (static)")
    return flow.astype(np.float32), mask.astype(bool)


def parse_pair(data: Any, path: Path) -> RealPair:
    """A :class:`RealPair` from a decoded JSON object (``path`` names it in errors)."""
    if not isinstance(data, Mapping):
        raise RealPairError(f"{path}: expected a JSON object, got {type(data).__name__}")
    missing = [k for k in TOP_KEYS if k not in data]
    if missing:
        raise RealPairError(f"{path}: missing keys {missing}")
    pc1 = _cloud(data["pc1"], "pc1", path)
    pc2 = _cloud(data["pc2"], "pc2", path)
    try:
        dt = float(data["interval"])
    except (TypeError, ValueError) as err:
        raise RealPairError(f"{path}: interval is not a number") from err
    if not (math.isfinite(dt) and dt > 0):
        raise RealPairError(f"{path}: interval must be a positive number of seconds, got {dt}")
    T_12 = _transform(data["trans"], path)
    flow, static = _truth(data, len(pc1), path)
    return RealPair(path.stem, path, pc1, pc2, dt, T_12, flow, static)


def read_pair(path: Path | str) -> RealPair:
    """Read and check one pair file."""
    p = Path(path)
    try:
        data = json.loads(p.read_text())
    except FileNotFoundError as err:
        raise RealPairNotFoundError(f"{p}: no such pair file") from err
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise RealPairError(f"{p}: not a readable JSON file: {err}") from err
    return parse_pair(data, p)


def _order(path: Path) -> tuple[str, ...]:
    # radar_seqs-0_samples-10: numeric runs compare as numbers, so samples-2 sorts before -10.
    parts = path.stem.replace("-", "_").split("_")
    return tuple(f"{int(x):012d}" if x.isdigit() else x for x in parts)


def read_pairs(folder: Path | str) -> list[RealPair]:
    """Every ``*.json`` pair in ``folder`` (not recursive), in sequence/sample order."""
    root = Path(folder)
    if not root.is_dir():
        raise RealPairNotFoundError(f"{root}: no such folder of pair files")
    files = sorted(root.glob("*.json"), key=_order)
    if not files:
        raise RealPairNotFoundError(f"{root}: no *.json pair files")
    return [read_pair(f) for f in files]


def pair_dict(
    pc1: NDArray[np.floating],
    pc2: NDArray[np.floating],
    dt: float,
    T_12: NDArray[np.floating],
    flow: NDArray[np.floating] | None = None,
    static: NDArray[np.bool_] | None = None,
) -> dict[str, Any]:
    """The JSON object of a pair in the raflow-demo layout (the fields this loader reads)."""

    def cloud(pc: NDArray[np.floating]) -> dict[str, list[float]]:
        out = {k: np.asarray(pc[:, j], np.float64).tolist() for j, k in enumerate(CLOUD_KEYS)}
        out["power"] = np.zeros(len(pc)).tolist()
        return out

    return {
        "pc1": cloud(pc1),
        "pc2": cloud(pc2),
        "interval": float(dt),
        "trans": np.asarray(T_12, np.float64).tolist(),
        "gt": [] if flow is None else np.asarray(flow, np.float64).tolist(),
        "mask": [] if static is None else np.asarray(static, np.int64).tolist(),
    }
