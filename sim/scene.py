"""A simulated world: static geometry, moving actors, the ego trajectory and the lighting.

Every body has an instance id (``index + 1``; 0 is the sky/nothing), a kind, a mesh, a radar
reflectivity and, for actors, a :class:`~sim.motion.Motion`. Targets are the bodies the
paper counts in its images (vehicles, cyclists, people, carts), moving or not;
:func:`select_targets` keeps the share of *seen* targets that move near the requested value.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from shared.geometry import se3_inv
from sim.mesh import Mesh
from sim.motion import Motion
from sim.trajectory import SplineTrajectory

FloatArray = np.ndarray  # dtype noted in the name; numpy dtype generics trip mypy
TARGET_KINDS = frozenset({"car", "cyclist", "pedestrian", "cart"})
#: Radar backscatter per unit projected area (linear), by kind: metal high, people and
#: vegetation low, ground at grazing incidence lowest.
REFLECTIVITY: dict[str, float] = {
    "car": 8.0,
    "cart": 4.0,
    "cyclist": 1.5,
    "pedestrian": 0.6,
    "pole": 6.0,
    "sign": 6.0,
    "building": 1.0,
    "wall": 1.0,
    "pillar": 1.2,
    "tree": 0.4,
    "furniture": 0.8,
    "shelf": 1.0,
    "road": 0.15,
    "sidewalk": 0.15,
    "ground": 0.1,
    "floor": 0.15,
    "ceiling": 0.3,
    "curb": 0.4,
    "bench": 2.0,
    "bin": 2.5,
    "marking": 0.15,
}


@dataclass(frozen=True)
class Body:
    """One object: static geometry (mesh in world coordinates) or an actor (mesh in its frame)."""

    kind: str
    mesh: Mesh
    motion: Motion | None = None
    extent: tuple[float, float, float] = (1.0, 1.0, 1.0)  # bounding box size, for visibility

    @property
    def target(self) -> bool:
        """Whether the body counts as an image target."""
        return self.kind in TARGET_KINDS

    @property
    def moving(self) -> bool:
        """Whether the body ever moves."""
        return self.motion is not None and self.motion.moving

    @property
    def reflectivity(self) -> float:
        """Radar backscatter coefficient."""
        return REFLECTIVITY.get(self.kind, 1.0)


@dataclass(frozen=True)
class Lighting:
    """A directional light, ambient share and the sky's colours (linear 0..1 RGB)."""

    sun: tuple[float, float, float] = (0.35, 0.25, 0.9)
    ambient: float = 0.45
    sky_zenith: tuple[float, float, float] = (0.42, 0.58, 0.85)
    sky_horizon: tuple[float, float, float] = (0.80, 0.85, 0.90)
    sky: bool = True  # False indoors: the ceiling hides it, so the sky pass is skipped


@dataclass(frozen=True)
class Scene:
    """Everything the sensors see; body ``i`` has instance id ``i + 1``."""

    scenario: str
    bodies: tuple[Body, ...]
    ego: SplineTrajectory
    reflectors: FloatArray  # (P, 4) planes n . x = d, unit n: multipath mirrors
    lighting: Lighting = field(default_factory=Lighting)

    def instance_id(self, index: int) -> int:
        """Instance id of body ``index``."""
        return index + 1

    def body(self, instance_id: int) -> Body:
        """The body with an instance id (>= 1)."""
        return self.bodies[instance_id - 1]

    @property
    def actor_ids(self) -> list[int]:
        """Instance ids of the bodies that have a motion."""
        return [i + 1 for i, b in enumerate(self.bodies) if b.motion is not None]

    @property
    def triangles(self) -> int:
        """Triangle count of the whole world."""
        return sum(b.mesh.triangles for b in self.bodies)


def visibility(
    candidates: list[Body],
    ego: SplineTrajectory,
    T_body_cam: FloatArray,
    K: FloatArray,
    size: tuple[int, int],
    times: FloatArray,
    max_range: float = 45.0,
) -> FloatArray:
    """How often each candidate's centre falls in the camera's view (count over ``times``).

    Occlusion is ignored: this steers the target mix, it does not define ground truth.
    """
    T_cam_world = se3_inv(ego.poses(times) @ T_body_cam)  # (F, 4, 4)
    counts = np.zeros(len(candidates))
    w, h = size
    for k, body in enumerate(candidates):
        if body.motion is None:
            continue
        T = body.motion.pose(times)
        centre = T[:, :3, 3] + T[:, :3, 2] * (body.extent[2] / 2)
        pc = np.einsum("fij,fj->fi", T_cam_world[:, :3, :3], centre) + T_cam_world[:, :3, 3]
        z = pc[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = K[0, 0] * pc[:, 0] / z + K[0, 2]
            v = K[1, 1] * pc[:, 1] / z + K[1, 2]
        seen = (z > 1.0) & (z < max_range) & (u > 0) & (u < w) & (v > 0) & (v < h)
        counts[k] = seen.sum()
    return counts


def select_targets(
    moving: list[Body],
    still: list[Body],
    weights_moving: FloatArray,
    weights_still: FloatArray,
    share: float,
    rng: np.random.Generator,
) -> tuple[list[Body], list[Body]]:
    """Subsets of moving and still targets whose seen-weight ratio is close to ``share``.

    Keeps every candidate of the scarcer side and adds candidates of the other in random order
    until the moving share of the summed weights reaches ``share``.
    """
    wm, ws = float(weights_moving.sum()), float(weights_still.sum())
    if share >= 1.0 or ws == 0.0:
        return list(moving), []
    if share <= 0.0 or wm == 0.0:
        return [], list(still)
    want_still = wm * (1.0 - share) / share
    if want_still <= ws:
        return list(moving), _fill(still, weights_still, want_still, rng)
    return _fill(moving, weights_moving, ws * share / (1.0 - share), rng), list(still)


def _fill(
    bodies: list[Body], weights: FloatArray, target: float, rng: np.random.Generator
) -> list[Body]:
    kept: list[Body] = []
    total = 0.0
    for i in rng.permutation(len(bodies)):
        if weights[i] == 0.0:
            continue
        if total >= target or (total + weights[i] - target > target - total and kept):
            continue
        kept.append(bodies[i])
        total += weights[i]
    return kept
