"""Honest vehicles for the aggregation tests: genuine small training steps of the real
RadarFlowNet (default config) on each vehicle's own seeded radar scenes, with RaFlow's L_self.

A scene is a static world seen by a radar moving forward: frame 2 is frame 1 shifted by the ego
motion over ``DT`` plus a little noise, and each point's radial velocity is what that motion
gives, so L_self's Chamfer and radial terms both have something to fit.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from radarflow.losses import SelfSupervisedLoss
from radarflow.model import ModelConfig, RadarFlowNet, build_model

DT = 0.1
POINTS = 96


def base_model(seed: int = 0) -> RadarFlowNet:
    torch.manual_seed(seed)
    return build_model(ModelConfig())


def state(model: RadarFlowNet) -> dict[str, np.ndarray]:
    return {k: v.detach().cpu().numpy().copy() for k, v in model.state_dict().items()}


def scenes(seed: int, pairs: int = 4) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """``pairs`` radar frame pairs (B, N, 5) ``(x, y, z, v_r, rcs)`` of a radar driving forward
    along x, and each pair's speed (B,) in m/s."""
    rng = np.random.default_rng(seed)
    pc1 = np.zeros((pairs, POINTS, 5), np.float32)
    pc2 = np.zeros_like(pc1)
    speeds = np.zeros(pairs, np.float32)
    for b in range(pairs):
        xyz = np.column_stack([rng.uniform(4, 30, POINTS), rng.uniform(-10, 10, POINTS),
                               rng.uniform(-1, 2, POINTS)])  # fmt: skip
        speeds[b] = speed = rng.uniform(5.0, 12.0)
        ego = np.array([speed, 0.0, 0.0])
        unit = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
        pc1[b, :, :3] = xyz
        pc1[b, :, 3] = -(unit @ ego)  # static world: v_r = -u . v_ego
        pc1[b, :, 4] = rng.uniform(-5, 15, POINTS)
        pc2[b, :, :3] = xyz - ego * DT + rng.normal(0, 0.02, (POINTS, 3))
        pc2[b, :, 3] = pc1[b, :, 3]
        pc2[b, :, 4] = pc1[b, :, 4]
    return torch.from_numpy(pc1), torch.from_numpy(pc2), torch.from_numpy(speeds)


def self_loss(model: RadarFlowNet, pc1: torch.Tensor, pc2: torch.Tensor) -> torch.Tensor:
    out = model(pc1, pc2)
    return SelfSupervisedLoss()(pc1[..., :3], pc2[..., :3], out.flow, pc1[..., 3], DT).total


def held_out_loss(weights: Mapping[str, np.ndarray], seed: int = 999) -> float:
    """L_self of ``weights`` on held-out scenes (a cheap metric of the aggregate)."""
    model = base_model()
    model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in weights.items()})
    pc1, pc2, _ = scenes(seed, pairs=8)
    with torch.no_grad():
        return float(self_loss(model, pc1, pc2))


def held_out_epe(weights: Mapping[str, np.ndarray], seed: int = 999) -> float:
    """Mean end-point error (m) of ``weights`` on held-out scenes against the true flow, which
    for a static world is the ego motion's, ``-v_ego * DT``, at every point."""
    model = base_model()
    model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in weights.items()})
    pc1, pc2, speeds = scenes(seed, pairs=8)
    truth = torch.zeros_like(pc1[..., :3])
    truth[..., 0] = -speeds[:, None] * DT
    with torch.no_grad():
        flow = model(pc1, pc2).flow
    return float((flow - truth).norm(dim=-1).mean())


def trained_weights(base: Mapping[str, np.ndarray], seed: int, steps: int = 3,
                    lr: float = 1e-3) -> dict[str, np.ndarray]:  # fmt: skip
    """A vehicle's weights after ``steps`` Adam steps on its own scenes from ``base``."""
    model = base_model()
    model.load_state_dict({k: torch.from_numpy(np.array(v)) for k, v in base.items()})
    torch.manual_seed(seed)
    optimiser = torch.optim.Adam(model.parameters(), lr=lr)
    pc1, pc2, _ = scenes(seed)
    for _ in range(steps):
        optimiser.zero_grad()
        self_loss(model, pc1, pc2).backward()
        optimiser.step()
    return state(model)
