"""Sampling the world at sensor times: actor poses and velocities, the radar's own motion.

Actors are evaluated once, vectorised, for every capture time of a sensor; the frame loop then
only indexes. :func:`sensor_track` gives a body-mounted sensor's pose and the velocity of its
origin (``v_body + omega x lever``), which the radar's Doppler needs.
"""

from __future__ import annotations

import numpy as np

from shared.geometry import se3_inv
from sim.config import SimConfig
from sim.radar import ActorState, RadarModel
from sim.scene import Scene
from sim.trajectory import SplineTrajectory

FloatArray = np.ndarray  # float64
MOVING_SPEED = 0.05  # m/s: an actor slower than this (and turning slower than below) is still
MOVING_RATE = 0.02  # rad/s
SPECULAR_KINDS = frozenset({"car", "cart", "building", "wall", "pole", "sign", "pillar", "bin"})


class ActorTimeline:
    """Poses and velocities of every actor of a scene at the capture times of one sensor."""

    def __init__(self, scene: Scene, times: FloatArray) -> None:
        self.times = times
        self.pose: dict[int, FloatArray] = {}
        self.vel: dict[int, tuple[FloatArray, FloatArray]] = {}
        for index, body in enumerate(scene.bodies):
            if body.motion is not None:
                iid = scene.instance_id(index)
                self.pose[iid] = body.motion.pose(times)
                self.vel[iid] = body.motion.velocity(times)
        self._to_next: dict[int, FloatArray] | None = None

    def poses_at(self, k: int) -> dict[int, FloatArray]:
        """``T_world_actor`` of every actor at capture ``k``."""
        return {iid: T[k] for iid, T in self.pose.items()}

    def moving_at(self, k: int) -> list[int]:
        """Instance ids of the actors in motion at capture ``k``."""
        return [
            iid
            for iid, (v, w) in self.vel.items()
            if np.linalg.norm(v[k]) > MOVING_SPEED or np.linalg.norm(w[k]) > MOVING_RATE
        ]

    def states(self, k: int) -> dict[int, ActorState]:
        """Actor states at capture ``k``, with their motion to capture ``k + 1``."""
        if self._to_next is None:
            self._to_next = {iid: T[1:] @ se3_inv(T[:-1]) for iid, T in self.pose.items()}
        return {
            iid: ActorState(T[k], self.vel[iid][0][k], self.vel[iid][1][k], self._to_next[iid][k])
            for iid, T in self.pose.items()
        }


def sensor_track(
    ego: SplineTrajectory, T_body_sensor: FloatArray, t: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """``T_world_sensor`` (N, 4, 4) and the world velocity of the sensor's origin (N, 3)."""
    state = ego.state(t)
    lever = np.einsum("nij,j->ni", state.rotation, T_body_sensor[:3, 3])
    return state.poses @ T_body_sensor, state.velocity + np.cross(state.omega_world, lever)


def radar_model(scene: Scene, config: SimConfig) -> RadarModel:
    """The radar model with the scene's reflectivity, specularity and multipath mirrors."""
    rho = np.array([0.0] + [b.reflectivity for b in scene.bodies])
    spec = np.array([0.0] + [float(b.kind in SPECULAR_KINDS) for b in scene.bodies])
    return RadarModel(config.radar, config.smoke, rho, spec, scene.reflectors)


def radar_half_fov(config: SimConfig) -> tuple[float, float]:
    """Half field of view of the visibility pass (the radar's, plus a margin for noise)."""
    r = config.radar
    return (
        float(np.deg2rad(r.fov_azimuth_deg + 2.0)),
        float(np.deg2rad(r.fov_elevation_deg + abs(r.elevation_boresight_deg) + 2.0)),
    )
