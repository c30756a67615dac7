"""The camera: occlusion, dynamic masks, smoke, low light, feature tracking, determinism."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim.actors import ActorTimeline
from sim.camera import CameraFrame, add_noise, capture
from sim.config import SimConfig
from sim.renderer import Renderer
from sim.scene import Scene
from sim.world import build_scene

from .conftest import short_config
from .helpers import ray_hits_box, wall_and_occluder

SEED = 5

Street = tuple[Scene, Renderer]


@pytest.fixture(scope="module")
def street() -> Iterator[tuple[Scene, Renderer]]:
    config = short_config(seconds=8.0, seed=SEED)
    scene = build_scene(config, np.random.default_rng(SEED))
    with Renderer(scene, (640, 480), (32, 8)) as renderer:
        yield scene, renderer


def _frames(
    scene: Scene, renderer: Renderer, config: SimConfig, times: np.ndarray, with_depth: bool = False
) -> list[CameraFrame]:
    T_bc = config.resolved_rig.camera.transform(optical=True)
    actors = ActorTimeline(scene, times)
    poses = scene.ego.poses(times) @ T_bc
    targets = np.array([False] + [b.target for b in scene.bodies])
    out = []
    for k, t in enumerate(times):
        moving = np.zeros(len(targets), dtype=bool)
        moving[actors.moving_at(k)] = True
        out.append(
            capture(
                renderer,
                poses[k],
                config.camera,
                config.smoke,
                actors.poses_at(k),
                moving,
                targets,
                seed=k,
                t=float(t),
                with_depth=with_depth,
            )
        )
    return out


def _gray(frame: CameraFrame) -> np.ndarray:
    return np.asarray(cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_GRAYSCALE))


def klt_track_lengths(images: list[np.ndarray]) -> np.ndarray:
    """Frames each KLT track survives (forward-backward checked, re-detected as tracks die)."""
    criteria = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01)

    def lk(a: np.ndarray, b: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out, status, _ = cv2.calcOpticalFlowPyrLK(
            a, b, p, None, winSize=(21, 21), maxLevel=3, criteria=criteria
        )
        return np.asarray(out), np.asarray(status)

    pts, ages, done = np.zeros((0, 1, 2), np.float32), np.zeros(0, int), []
    for k, img in enumerate(images):
        if k > 0 and len(pts):
            nxt, st = lk(images[k - 1], img, pts)
            back, st2 = lk(img, images[k - 1], nxt)
            fb = np.linalg.norm((back - pts).reshape(-1, 2), axis=1)
            good = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < 1.0)
            done += list(ages[~good])
            pts, ages = nxt[good], ages[good] + 1
        if len(pts) < 150:
            mask = np.full(img.shape, 255, np.uint8)
            for p in pts.reshape(-1, 2):
                cv2.circle(mask, (int(p[0]), int(p[1])), 15, 0, -1)
            new = cv2.goodFeaturesToTrack(img, 200 - len(pts), 0.01, 15, mask=mask)
            if new is not None:
                pts = np.concatenate([pts, new.astype(np.float32)])
                ages = np.concatenate([ages, np.zeros(len(new), int)])
    return np.array(done + list(ages))


def test_occluded_surfaces_produce_no_pixels() -> None:
    scene = wall_and_occluder()
    config = short_config()
    T_wc = scene.ego.poses([1.0])[0] @ config.resolved_rig.camera.transform(optical=True)
    K = config.camera.intrinsics()
    with Renderer(scene, (640, 480), (32, 8)) as renderer:
        image = renderer.camera(T_wc, K, 0.25, 400.0, {}, with_depth=True)
    v, u = np.mgrid[0:480, 0:640]
    rays_cam = np.stack(
        [(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], -1
    )
    rays = rays_cam.reshape(-1, 3) @ T_wc[:3, :3].T
    through_block = ray_hits_box(
        T_wc[:3, 3], rays, np.array([11.0, -2.0, 0.0]), np.array([13.0, 2.0, 4.0])
    ).reshape(480, 640)
    ids = image.ids
    assert (ids == 1).sum() > 10_000
    assert (ids == 2).sum() > 10_000
    edge = cv2.dilate((ids == 2).astype(np.uint8), np.ones((3, 3))) != cv2.erode(
        (ids == 2).astype(np.uint8), np.ones((3, 3))
    )
    assert not ((ids == 1) & through_block & ~edge).any()  # the wall never shows through
    depth = image.depth
    assert depth is not None
    assert np.median(depth[ids == 2]) < np.median(depth[ids == 1])


def test_dynamic_mask_covers_exactly_the_moving_actors(street: Street) -> None:
    scene, renderer = street
    frames = _frames(scene, renderer, short_config(seconds=8.0, seed=SEED), np.array([4.0, 6.0]))
    moving_ids = set(ActorTimeline(scene, np.array([4.0, 6.0])).moving_at(0))
    for frame in frames[:1]:
        ids = frame.image.ids
        assert frame.dynamic_mask.any()
        np.testing.assert_array_equal(frame.dynamic_mask, np.isin(ids, list(moving_ids)))
        assert not frame.dynamic_mask[ids == 0].any()
        assert all(scene.body(int(i)).target for i in frame.visible_targets)


def test_smoke_degrades_contrast_and_corners_monotonically(street: Street) -> None:
    scene, renderer = street
    contrast, corners = [], []
    fast = cv2.FastFeatureDetector.create(20)
    for density in (0.0, 0.25, 0.5, 0.75, 1.0):
        config = short_config(seconds=8.0, seed=SEED, smoke={"density": density})
        imgs = [_gray(f) for f in _frames(scene, renderer, config, np.array([3.0, 5.0, 7.0]))]
        contrast.append(np.mean([i.std() for i in imgs]))
        corners.append(np.mean([len(fast.detect(i)) for i in imgs]))
    assert all(a > b for a, b in itertools.pairwise(contrast))
    assert all(a >= b for a, b in itertools.pairwise(corners))
    assert corners[1] < corners[0]
    assert corners[2] < corners[1]
    assert corners[-1] < 0.02 * corners[0]  # dense smoke: few features survive


def test_klt_tracks_last_on_clear_images_and_collapse_in_dense_smoke(street: Street) -> None:
    scene, renderer = street
    times = np.arange(3.0, 6.0, 0.05)
    stats = {}
    for density in (0.0, 0.9):
        config = short_config(seconds=8.0, seed=SEED, smoke={"density": density})
        lengths = klt_track_lengths([_gray(f) for f in _frames(scene, renderer, config, times)])
        stats[density] = (np.median(lengths), np.mean(lengths >= 10))
    assert stats[0.0][0] >= 10  # clear: median track over ten frames (0.5 s)
    assert stats[0.0][1] > 0.5
    assert stats[0.9][0] <= 2  # dense smoke: tracks die at once
    assert stats[0.9][1] < 0.15


def test_low_light_is_darker_and_noisier(street: Street) -> None:
    scene, renderer = street
    t = np.array([5.0])
    noise, level = {}, {}
    for light in (1.0, 0.2):
        config = short_config(seconds=8.0, seed=SEED, camera={"light": light})
        frame = _frames(scene, renderer, config, t)[0]
        clean = cv2.cvtColor(frame.image.rgb, cv2.COLOR_RGB2GRAY).astype(np.float64)
        noise[light] = np.std(_gray(frame) - clean)  # sensor noise + JPEG error
        level[light] = clean.mean()
    assert level[0.2] < 0.3 * level[1.0]
    assert noise[0.2] / level[0.2] > 3 * noise[1.0] / level[1.0]  # a worse signal-to-noise


def test_sensor_noise_has_the_configured_std_and_changes_every_frame() -> None:
    flat = np.full((480, 640, 3), 128, np.uint8)
    a, b = add_noise(flat, 3.0, seed=1), add_noise(flat, 3.0, seed=2)
    assert np.std(a.astype(float) - 128) == pytest.approx(3.0, rel=0.03)
    assert np.corrcoef(a[..., 0].ravel(), b[..., 0].ravel())[0, 1] < 0.05
    assert np.array_equal(add_noise(flat, 3.0, seed=1), a)


def test_depth_sensor_follows_the_camera_and_loses_returns_in_smoke(street: Street) -> None:
    from sim.depth import depth_points

    scene, renderer = street
    counts = {}
    for density in (0.0, 0.9):
        config = short_config(seconds=8.0, seed=SEED, smoke={"density": density})
        frame = _frames(scene, renderer, config, np.array([5.0]), with_depth=True)[0]
        assert frame.image.depth_buffer is not None
        pts = depth_points(
            frame.image.depth_buffer,
            config.camera,
            config.depth,
            config.smoke,
            np.random.default_rng(0),
        )
        counts[density] = len(pts)
        if density == 0.0:
            K = config.camera.intrinsics()
            uv = (pts @ K.T)[:, :2] / pts[:, 2:3]
            depth = frame.image.depth
            assert depth is not None
            u = np.clip(np.round(uv[:, 0]).astype(int), 0, 639)
            v = np.clip(np.round(uv[:, 1]).astype(int), 0, 479)
            z = depth[v, u].astype(np.float64)
            sigma = config.depth.noise_quadratic * z * z + config.depth.noise_floor_m
            assert np.std((pts[:, 2] - z) / sigma) == pytest.approx(1.0, rel=0.15)
            assert z.max() <= config.depth.max_range_m
    assert counts[0.0] > 300
    assert counts[0.9] < 0.3 * counts[0.0]


def test_same_seed_renders_the_same_bytes(street: Street) -> None:
    scene, renderer = street
    config = short_config(seconds=8.0, seed=SEED, smoke={"density": 0.3})
    t = np.array([4.5])
    a = _frames(scene, renderer, config, t)[0]
    with Renderer(scene, (640, 480), (32, 8)) as fresh:
        b = _frames(scene, fresh, config, t)[0]
    assert a.jpeg == b.jpeg
    assert np.array_equal(a.image.ids, b.image.ids)


def test_missing_egl_fails_with_a_clear_message(tmp_path: Path) -> None:
    env = {
        **os.environ,
        "__EGL_VENDOR_LIBRARY_FILENAMES": str(tmp_path / "none.json"),
        "EGL_PLATFORM": "surfaceless",
    }
    result = subprocess.run(
        [sys.executable, "-m", "visc", "sim", "--seconds", "1", "--out", str(tmp_path)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert result.returncode == 5, result.stderr
    assert "EGL" in result.stderr
    assert "libegl1" in result.stderr
    assert "Traceback" not in result.stderr
