"""Synthetic radar frame pairs with exact answers, for the model and loss tests.

A static scene seen from a radar that moves by a known ``T_21`` (frame-1 coordinates into
frame 2), plus one box moving with its own velocity. The radial velocity of each point is the
radial component of its true flow divided by ``dt`` (so RaFlow's radial loss is 0 at the truth).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
from torch import Tensor

# A 640x480 pinhole camera looking along the radar's x axis, 0.2 m above it: radar x forward,
# y left, z up -> camera optical frame z forward, x right, y down.
K = torch.tensor([[400.0, 0.0, 320.0], [0.0, 400.0, 240.0], [0.0, 0.0, 1.0]])
T_CAM_RADAR = torch.tensor(
    [[0.0, -1.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.2], [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
)


@dataclass(frozen=True)
class Scene:
    """One batch of frame pairs with point correspondences (pc2[i] is pc1[i] moved)."""

    pc1: Tensor  # (B, N, 5)
    pc2: Tensor  # (B, N, 5), same order as pc1
    flow: Tensor  # (B, N, 3), true scene flow
    dynamic: Tensor  # (B, N) bool
    R: Tensor  # (B, 3, 3), T_21 rotation
    t: Tensor  # (B, 3)
    dt: float


def yaw_rotation(yaw: float) -> Tensor:
    """Rotation about z by ``yaw`` radians (3, 3)."""
    c, s = math.cos(yaw), math.sin(yaw)
    return torch.tensor([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def make_scene(
    batch: int = 2,
    n_static: int = 80,
    n_box: int = 16,
    seed: int = 0,
    dt: float = 0.1,
) -> Scene:
    """A reproducible batch: static clutter moved by the ego-motion plus one moving box."""
    g = torch.Generator().manual_seed(seed)
    pc1s, pc2s, flows, dyns, Rs, ts = [], [], [], [], [], []
    for _ in range(batch):
        lo, hi = torch.tensor([5.0, -15.0, -1.0]), torch.tensor([40.0, 15.0, 3.0])
        static = lo + (hi - lo) * torch.rand(n_static, 3, generator=g)
        centre = torch.tensor([15.0, 4.0, 0.5]) + torch.randn(3, generator=g) * torch.tensor(
            [3.0, 2.0, 0.1]
        )
        box = centre + (torch.rand(n_box, 3, generator=g) - 0.5) * torch.tensor([4.0, 2.0, 1.5])
        yaw = float(torch.randn(1, generator=g)) * 0.03
        R = yaw_rotation(yaw)
        t = torch.tensor([-1.0, 0.05, 0.0]) + 0.1 * torch.randn(3, generator=g)
        v_box = torch.tensor([8.0, -2.0, 0.0]) + torch.randn(3, generator=g)
        xyz1 = torch.cat([static, box])  # (N, 3)
        moved = torch.cat([static, box + v_box * dt])  # world motion of the box
        xyz2 = moved @ R.T + t  # (N, 3), in radar frame 2
        flow = xyz2 - xyz1
        v_r = (flow * xyz1 / xyz1.norm(dim=-1, keepdim=True)).sum(-1) / dt  # (N,)
        rcs = torch.randn(len(xyz1), generator=g) * 5.0
        pc1s.append(torch.cat([xyz1, v_r[:, None], rcs[:, None]], dim=-1))
        pc2s.append(torch.cat([xyz2, v_r[:, None], rcs[:, None]], dim=-1))
        flows.append(flow)
        dyns.append(torch.cat([torch.zeros(n_static), torch.ones(n_box)]).bool())
        Rs.append(R)
        ts.append(t)
    return Scene(
        pc1=torch.stack(pc1s),
        pc2=torch.stack(pc2s),
        flow=torch.stack(flows),
        dynamic=torch.stack(dyns),
        R=torch.stack(Rs),
        t=torch.stack(ts),
        dt=dt,
    )


def pad(x: Tensor, length: int, value: float = 0.0) -> Tensor:
    """Pad dimension 1 of ``x`` to ``length`` with ``value`` (garbage that masks must hide)."""
    extra = x.new_full((x.shape[0], length - x.shape[1], *x.shape[2:]), value)
    return torch.cat([x, extra], dim=1)
