"""The per-point and per-frame quantities the realism report compares.

Per point: range, azimuth, elevation (radar frame), height ``z``, relative radial velocity
``v_r``, intensity (RCS or power), the distance to the nearest other point of the same frame
(spacing) and to the nearest point of the next frame (displacement). Per frame: the point count.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from sim.realism.distances import nearest_distances
from sim.realism.frames import FrameSet

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Quantity:
    """One compared quantity: its key, unit and a short description."""

    key: str
    unit: str
    description: str


QUANTITIES: tuple[Quantity, ...] = (
    Quantity("range", "m", "distance from the radar"),
    Quantity("azimuth", "deg", "atan2(y, x), + left"),
    Quantity("elevation", "deg", "angle above the x-y plane"),
    Quantity("z", "m", "height in the radar frame"),
    Quantity("v_r", "m/s", "relative radial velocity, + receding"),
    Quantity("rcs", "dB", "RCS (or power where the source has no RCS)"),
    Quantity("points", "1", "points per frame"),
    Quantity("spacing", "m", "nearest other point of the same frame"),
    Quantity("displacement", "m", "nearest point of the next frame"),
)


def samples(frames: FrameSet) -> dict[str, FloatArray]:
    """Every quantity's sample over all frames of ``frames`` (keys of :data:`QUANTITIES`)."""
    clouds = [f.astype(np.float64) for f in frames.frames]
    pts = np.concatenate(clouds) if clouds else np.zeros((0, 5))
    r = np.linalg.norm(pts[:, :3], axis=1)
    spacing = [nearest_distances(c[:, :3], c[:, :3], exclude_self=True) for c in clouds]
    moved = [
        nearest_distances(c[:, :3], nxt[:, :3].astype(np.float64))
        for c, nxt in zip(clouds, frames.successors, strict=True)
        if nxt is not None and len(nxt)
    ]
    out = {
        "range": r,
        "azimuth": np.degrees(np.arctan2(pts[:, 1], pts[:, 0])),
        "elevation": np.degrees(np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1]))),
        "z": pts[:, 2],
        "v_r": pts[:, 3],
        "rcs": pts[:, 4],
        "points": np.array([len(c) for c in clouds], np.float64),
        "spacing": np.concatenate(spacing) if spacing else np.zeros(0),
        "displacement": np.concatenate(moved) if moved else np.zeros(0),
    }
    return {k: v[np.isfinite(v)] for k, v in out.items()}
