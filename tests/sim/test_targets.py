"""Most targets the camera sees move, in the share the parameter asks for."""

from __future__ import annotations

import numpy as np
import pytest

from sim.actors import ActorTimeline
from sim.camera import MIN_TARGET_PIXELS
from sim.renderer import Renderer
from sim.world import build_scene

from .conftest import short_config


def _seen_share(scenario: str, share: float, seed: int) -> float:
    config = short_config(scenario, seconds=10.0, seed=seed, dynamic_share=share)
    scene = build_scene(config, np.random.default_rng(seed))
    times = np.arange(0.5, 10.0, 0.5)
    actors = ActorTimeline(scene, times)
    poses = scene.ego.poses(times) @ config.resolved_rig.camera.transform(optical=True)
    moving = {i + 1 for i, b in enumerate(scene.bodies) if b.moving}
    seen = []
    with Renderer(scene, (640, 480), (32, 8)) as renderer:
        for k in range(len(times)):
            ids = renderer.camera(
                poses[k], config.camera.intrinsics(), 0.25, 400.0, actors.poses_at(k)
            ).ids
            counts = np.bincount(ids.ravel())
            for iid in np.flatnonzero(counts >= MIN_TARGET_PIXELS):
                if iid and scene.body(int(iid)).target:
                    seen.append(int(iid) in moving)
    assert len(seen) > 30
    return float(np.mean(seen))


@pytest.mark.parametrize(
    ("scenario", "share"), [("urban-car", 0.8), ("urban-car", 0.4), ("campus-drone", 0.6)]
)
def test_dynamic_share_of_seen_targets_follows_the_parameter(scenario: str, share: float) -> None:
    assert _seen_share(scenario, share, seed=21) == pytest.approx(share, abs=0.15)
