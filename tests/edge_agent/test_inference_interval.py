"""The edge's inference and local training hand the model each pair's own frame interval.

Only a model whose rigid motion comes from the Doppler prior reads the interval (translation =
velocity × interval), so a radar at 20 Hz run as if at the 10 Hz default would report twice its
speed. These tests run such a model through the edge's real code paths.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from edge_agent.inference import Inference, RadarTap
from edge_agent.local_training import collate, pair_loss
from edge_agent.model_runtime import LoadedModel, ModelSlot
from edge_agent.radar_frames import RadarPair
from radarflow.losses import SelfSupervisedLoss
from radarflow.model import build_model
from shared.releases import ModelManifest, WeightsInfo, utc_stamp
from tests.trainer.publishing.checkpoints import SMALL

SPEED_M_S = 10.0
INTERVAL_S = 0.05  # a 20 Hz radar


def static_scene(n: int = 200, seed: int = 0) -> np.ndarray:
    """(n, 3) static points around the radar, 5-40 m away, within ±60° azimuth."""
    rng = np.random.default_rng(seed)
    r = rng.uniform(5.0, 40.0, n)
    az = np.radians(rng.uniform(-60.0, 60.0, n))
    z = rng.uniform(-1.0, 2.0, n)
    return np.stack([r * np.cos(az), r * np.sin(az), z], axis=1)


def frame(world: np.ndarray, x_radar: float) -> np.ndarray:
    """The (n, 5) frame of a radar at ``x_radar`` driving along +x at SPEED_M_S: x y z v_r rcs."""
    xyz = world - np.array([x_radar, 0.0, 0.0])
    direction = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    v_r = -direction @ np.array([SPEED_M_S, 0.0, 0.0])  # static points approach: v_r < 0
    return np.column_stack([xyz, v_r, np.full(len(xyz), 10.0)]).astype(np.float32)


def doppler_model() -> LoadedModel:
    torch.manual_seed(0)
    config = replace(SMALL, rigid_prior="doppler")
    network = build_model(config)
    network.eval()
    manifest = ModelManifest("radar-flow", "v1", WeightsInfo("0" * 64, 1), config.to_dict(),
                             created_at=utc_stamp(0))  # fmt: skip
    return LoadedModel(manifest, network, 0)


def test_live_inference_reports_the_speed_of_a_20_hz_radar() -> None:
    world = static_scene()
    tap = RadarTap(())
    t0 = 1_000_000_000
    tap.add(t0, frame(world, 0.0))
    tap.add(t0 + int(INTERVAL_S * 1e9), frame(world, SPEED_M_S * INTERVAL_S))
    slot = ModelSlot()
    slot.swap(doppler_model())
    result = Inference(slot, tap, "car-1").step()
    assert result.outcome == "ran", result.error
    # the prior's translation is v · Δt: 0.5 m, not the 1.0 m a 0.1 s default would give
    assert np.linalg.norm(result.summary["ego_translation_m"]) == pytest.approx(0.5, rel=0.05)
    assert result.summary["ego_speed_m_s"] == pytest.approx(SPEED_M_S, rel=0.05)


def test_local_training_reads_each_pairs_interval() -> None:
    world = static_scene()
    pair = RadarPair(1, 0, int(INTERVAL_S * 1e9), frame(world, 0.0),
                     frame(world, SPEED_M_S * INTERVAL_S))  # fmt: skip
    loss = SelfSupervisedLoss()
    network = doppler_model().network
    pc1, pc2, mask1, mask2, dt = collate([pair])

    def loss_with(interval: float) -> float:
        out = network(pc1, pc2, mask1, mask2, interval=interval)
        return float(loss(pc1[..., :3], pc2[..., :3], out.flow, pc1[..., 3], dt, mask1,
                          mask2).total)  # fmt: skip

    with torch.no_grad():
        trained_on = float(pair_loss(network, loss, [pair]))
        assert trained_on == pytest.approx(loss_with(INTERVAL_S), rel=1e-6)
        assert trained_on != pytest.approx(loss_with(0.1), rel=1e-3)
