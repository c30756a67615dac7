"""Camera blackouts (``CameraConfig.blackouts``): black frames inside, the rest unchanged."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from sim import SimConfigError, make_config
from sim.actors import ActorTimeline
from sim.camera import capture
from sim.renderer import Renderer
from sim.world import build_scene

from .conftest import short_config


def _gray_frames(blackouts: tuple[tuple[float, float], ...], times: np.ndarray) -> list[np.ndarray]:
    config = short_config(seconds=3.0, seed=5, camera={"blackouts": blackouts})
    scene = build_scene(config, np.random.default_rng(5))
    T_bc = config.resolved_rig.camera.transform(optical=True)
    actors = ActorTimeline(scene, times)
    poses = scene.ego.poses(times) @ T_bc
    targets = np.array([False] + [b.target for b in scene.bodies])
    out = []
    with Renderer(scene, (config.camera.width, config.camera.height), (32, 8)) as renderer:
        for k, t in enumerate(times):
            frame = capture(
                renderer,
                poses[k],
                config.camera,
                config.smoke,
                actors.poses_at(k),
                np.zeros(len(targets), dtype=bool),
                targets,
                seed=k,
                t=float(t),
                with_depth=False,
            )
            gray = cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
            out.append(np.asarray(gray))
    return out


def test_frames_inside_a_blackout_are_black_and_the_others_are_not() -> None:
    times = np.array([0.5, 1.2, 1.8, 2.5])
    blacked = _gray_frames(((1.0, 2.0),), times)
    plain = _gray_frames((), times)
    assert blacked[1].max() == 0
    assert blacked[2].max() == 0
    assert blacked[0].std() > 10
    assert blacked[3].std() > 10
    np.testing.assert_array_equal(blacked[0], plain[0])
    np.testing.assert_array_equal(blacked[3], plain[3])


def test_blackout_intervals_are_half_open_and_default_to_none() -> None:
    camera = short_config(camera={"blackouts": [(1.0, 2.0), (5.0, 6.5)]}).camera
    assert [camera.blacked_out(t) for t in (0.99, 1.0, 1.99, 2.0, 6.0)] == [
        False,
        True,
        True,
        False,
        True,
    ]
    assert short_config().camera.blackouts == ()


@pytest.mark.parametrize("interval", [(2.0, 1.0), (-1.0, 1.0), (3.0, 3.0)])
def test_an_empty_or_negative_blackout_is_a_config_error(interval: tuple[float, float]) -> None:
    with pytest.raises(SimConfigError, match="blackout"):
        make_config(camera={"blackouts": [interval]})
