"""TUM trajectory files (``timestamp tx ty tz qx qy qz qw``, seconds), which evo reads."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from odometry.pipeline.errors import OdometryInputError
from shared.files import atomic_writer
from shared.geometry import quat_to_rot, rot_to_quat


def write_tum(path: Path, t_ns: np.ndarray, T_world_body: np.ndarray) -> None:
    """Write poses (N, 4, 4) at ``t_ns`` (N,), atomically and durably (:mod:`shared.files`)."""
    q = rot_to_quat(T_world_body[:, :3, :3])
    rows = np.column_stack([np.asarray(t_ns) / 1e9, T_world_body[:, :3, 3], q])
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_writer(path) as f:
        np.savetxt(f, rows, fmt=["%.9f"] + ["%.6f"] * 3 + ["%.9f"] * 4)


def read_tum(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(t_ns (N,), T_world_body (N, 4, 4))`` from a TUM file.

    Raises:
        OdometryInputError: unreadable or not 8 columns.
    """
    try:
        rows = np.loadtxt(path, comments="#", ndmin=2)
    except (OSError, ValueError) as err:
        raise OdometryInputError(f"{path}: not a TUM trajectory: {err}") from err
    if rows.shape[1] != 8:
        raise OdometryInputError(f"{path}: {rows.shape[1]} columns, a TUM file has 8")
    T = np.tile(np.eye(4), (len(rows), 1, 1))
    T[:, :3, :3] = quat_to_rot(rows[:, 4:8])
    T[:, :3, 3] = rows[:, 1:4]
    return np.round(rows[:, 0] * 1e9).astype(np.int64), T
