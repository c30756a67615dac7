"""Small worlds and single sensor frames for the simulator tests."""

from __future__ import annotations

import numpy as np

from shared.geometry import se3_inv
from sim.actors import ActorTimeline, radar_half_fov, radar_model, sensor_track
from sim.config import SimConfig
from sim.mesh import box
from sim.radar import RadarPose, RadarScan
from sim.renderer import Renderer
from sim.scene import Body, Scene
from sim.trajectory import SplineTrajectory


def still_ego(height: float = 1.5) -> SplineTrajectory:
    """An ego standing at the origin, facing +x."""
    t = np.arange(-1.0, 30.0, 0.01)
    zero = np.zeros((len(t), 3))
    p = zero + np.array([0.0, 0.0, height])
    return SplineTrajectory.from_knots(t, (p, zero, zero), (zero, zero, zero))


def box_body(
    kind: str,
    size: tuple[float, float, float],
    centre: tuple[float, float, float],
    texture: str = "concrete",
) -> Body:
    """A static box standing on ``centre``'s z (its base), centred in x and y."""
    return Body(kind, box(size, texture, top=texture).transformed(np.eye(3), centre))


def wall_and_occluder() -> Scene:
    """A 30 m wide wall 30 m ahead, a 2 x 4 x 4 m block 12 m ahead in front of it."""
    wall = box_body("wall", (1.0, 30.0, 12.0), (30.5, 0.0, 0.0), "brick")
    block = box_body("pillar", (2.0, 4.0, 4.0), (12.0, 0.0, 0.0))
    return Scene("test", (wall, block), still_ego(), np.zeros((0, 4)))


def ray_hits_box(
    origin: np.ndarray,
    dirs: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    max_t: np.ndarray | float = np.inf,
) -> np.ndarray:
    """Slab test: whether each ray ``origin + t dir`` (0 < t < max_t) meets the box."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t1, t2 = (lo - origin) / dirs, (hi - origin) / dirs
    near = np.nanmax(np.minimum(t1, t2), axis=1)
    far = np.nanmin(np.maximum(t1, t2), axis=1)
    return (far >= np.maximum(near, 0.0)) & (near < max_t)


def radar_scan(
    scene: Scene, config: SimConfig, renderer: Renderer, t: float, rng: np.random.Generator
) -> tuple[RadarScan, np.ndarray, np.ndarray]:
    """One radar frame at ``t`` (next frame 0.1 s later); also the two radar poses."""
    T_br = config.resolved_rig.radar.transform()
    times = np.array([t, t + 0.1])
    poses, vel = sensor_track(scene.ego, T_br, times)
    actors = ActorTimeline(scene, times)
    view = renderer.radar(
        poses[0], radar_half_fov(config), config.radar.max_range_m, actors.poses_at(0)
    )
    scan = radar_model(scene, config).scan(
        view, RadarPose(poses[0], poses[1], vel[0]), actors.states(0), rng
    )
    return scan, poses, vel


def to_world(T: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ T[:3, :3].T + T[:3, 3]


def to_local(T: np.ndarray, x: np.ndarray) -> np.ndarray:
    return to_world(se3_inv(T), x)
