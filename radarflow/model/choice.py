"""Which rigid motion to trust, per pair (``ModelConfig.rigid_prior == "checked"``).

The network's own rigid motion (the weighted Kabsch of its coarse flow) is the better one on
simulated drives and the worse one on real radar, where it hardly turns; the classical
Doppler-plus-alignment transform (:mod:`radarflow.model.doppler`) is the other way round. The
check: warp frame 1's Doppler-static points (the Doppler fit's inliers) by each transform and
compare their truncated nearest-neighbour alignment cost to frame 2. The classical transform
replaces the network's only when it lowers that cost by more than ``margin`` of the network's
cost. Doppler cannot see rotation (``d · (ω × r d) = 0``) and the network's velocity is off the
Doppler fit by far more than the fit's own noise even where its flow is right, so the test is on
geometry, not on a Doppler F-test (measured: docs/real-radar.md).

:func:`doppler_residual` is the second use of the Doppler: the radial-velocity residual
``v_r + d · v`` of every point under a rigid motion, ``v`` the radar's velocity that the motion
implies. A point whose measured radial velocity the rigid motion explains is static; for the
others the residual is their own radial velocity, which :func:`doppler_motion` takes as the
radial part of their motion (the network keeps the tangential part).

:func:`frame2_supported` is the geometric check of a single point's own motion: whether it puts
the point nearer to frame 2 than the rigid flow does. ``"checked-frame2"`` asks it only on the
pairs where the classical transform replaced the network's: there the network's flow has failed
the pair's frame-2 check already, so a motion of a point's own is kept only where frame 2
supports it (measured on real and simulated training pairs: docs/real-radar.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from numpy.typing import NDArray
from torch import Tensor

from radarflow.model.doppler import (
    DopplerConfig,
    EgoEstimate,
    FloatArray,
    align_cost,
    pair_transform,
)
from radarflow.model.rigid import real_points
from shared.geometry import se3


def choose_rigid(
    pc1: NDArray[np.floating],
    pc2: NDArray[np.floating],
    dt: float,
    T_net: FloatArray,
    margin: float,
    config: DopplerConfig,
    fit: tuple[FloatArray, EgoEstimate] | None = None,
) -> tuple[FloatArray, bool]:
    """``T_21`` (4, 4) to trust for one pair, and whether it is the classical one.

    Args:
        pc1: frame-1 points (N, 5) ``(x, y, z, v_r, rcs)``, real points only.
        pc2: frame-2 points (M, 5).
        dt: frame interval, seconds.
        T_net: the network's ``T_21``.
        margin: share of the network's alignment cost the classical transform must save.
        config: the Doppler fit's constants.
        fit: this pair's :func:`~radarflow.model.doppler.pair_transform` when already made.
    """
    T_dop, ego = pair_transform(pc1, pc2, dt, config) if fit is None else fit
    src = np.asarray(pc1, np.float64)[ego.inliers, :3]
    if len(src) < 3 or not len(pc2):  # no Doppler fit to check against: keep the network's
        return T_net, False
    dst = np.asarray(pc2, np.float64)[:, :3]
    cap = config.align_cap_m
    cost_net = align_cost(src @ T_net[:3, :3].T + T_net[:3, 3], dst, cap)
    cost_dop = align_cost(src @ T_dop[:3, :3].T + T_dop[:3, 3], dst, cap)
    use = cost_net - cost_dop > margin * cost_net
    return (T_dop if use else T_net), bool(use)


def checked_prior(
    pc1: Tensor,
    pc2: Tensor,
    mask1: Tensor,
    mask2: Tensor,
    interval: Tensor,
    R_net: Tensor,
    t_net: Tensor,
    margin: float,
    config: DopplerConfig | None = None,
    fits: Sequence[tuple[FloatArray, EgoEstimate]] | None = None,
) -> tuple[Tensor, Tensor, Tensor]:
    """Per batch element, :func:`choose_rigid` on its real points (numpy, no gradient).

    Args:
        pc1: frame-1 points (B, N, 5).
        pc2: frame-2 points (B, M, 5).
        mask1: (B, N) bool, True for real points.
        mask2: (B, M) bool.
        interval: (B,) frame intervals in seconds.
        R_net: the network's rotations (B, 3, 3) of ``T_21``.
        t_net: its translations (B, 3).
        margin: see :func:`choose_rigid`.
        config: the Doppler fit's constants (the baseline's when None).
        fits: per batch element its :func:`~radarflow.model.rigid.classical_fits` entry when
            already made.

    Returns:
        The chosen ``R`` (B, 3, 3) and ``t`` (B, 3) in ``pc1``'s dtype and device (the
        network's own tensors where it is trusted, so their gradient flows), and ``use`` (B,)
        bool, True where the classical transform was taken.
    """
    cfg = config or DopplerConfig()
    p1, p2, dts = real_points(pc1, pc2, mask1, mask2, interval)
    Rn = R_net.detach().to("cpu", torch.float64).numpy()
    tn = t_net.detach().to("cpu", torch.float64).numpy()
    chosen = [
        choose_rigid(
            p1[b],
            p2[b],
            float(dts[b]),
            se3(Rn[b], tn[b]),
            margin,
            cfg,
            None if fits is None else fits[b],
        )
        for b in range(len(p1))
    ]
    T = torch.from_numpy(np.stack([c[0] for c in chosen])).to(device=pc1.device, dtype=pc1.dtype)
    use = torch.tensor([c[1] for c in chosen], dtype=torch.bool, device=pc1.device)
    R = torch.where(use[:, None, None], T[:, :3, :3], R_net)
    t = torch.where(use[:, None], T[:, :3, 3], t_net)
    return R, t, use


def doppler_residual(pc1: Tensor, R: Tensor, t: Tensor, interval: Tensor) -> Tensor:
    """``v_r + d · v`` (B, N) of frame-1 points under the rigid motion ``T_21 = (R, t)``.

    ``v = -Rᵀ t / Δt`` is the radar's velocity in frame 1 that the motion implies (``T_12``'s
    translation over the interval); a static point measures ``v_r = -d · v`` (DESIGN §3: v_r
    positive receding), so its residual is its own radial velocity, about zero when static.
    Points at the origin get ``d = 0``.

    Args:
        pc1: frame-1 points (B, N, 5).
        R: (B, 3, 3).
        t: (B, 3).
        interval: (B,) seconds.
    """
    d = radial_units(pc1[..., :3])  # (B, N, 3)
    v = -(R.mT @ t[..., None])[..., 0] / interval.to(pc1.dtype)[:, None]  # (B, 3)
    return pc1[..., 3] + (d * v[:, None, :]).sum(-1)


def radial_units(xyz: Tensor) -> Tensor:
    """Unit vectors (..., 3) from the radar to each point; zero for a point at the origin."""
    r = xyz.norm(dim=-1, keepdim=True)
    return torch.where(r > 1e-6, xyz / r.clamp_min(1e-6), torch.zeros_like(xyz))


def doppler_motion(
    xyz: Tensor, rigid: Tensor, relative: Tensor, residual: Tensor, interval: Tensor
) -> Tensor:
    """The flow (B, N, 3) of points judged dynamic: rigid flow plus their own motion.

    The point's own motion over the interval is split along its line of sight ``d``: the radar
    measures the radial part (its Doppler residual times the interval), the network's
    ``relative`` motion (its coarse flow minus its own rigid flow) gives the tangential part.

    Args:
        xyz: frame-1 points (B, N, 3).
        rigid: the chosen rigid flow (B, N, 3).
        relative: the network's motion of each point relative to its own rigid fit (B, N, 3).
        residual: :func:`doppler_residual` under the chosen rigid motion (B, N), m/s.
        interval: (B,) seconds.
    """
    d = radial_units(xyz)
    tangential = relative - (relative * d).sum(-1, keepdim=True) * d
    radial = (residual * interval.to(xyz.dtype)[:, None])[..., None] * d
    return rigid + tangential + radial


def frame2_supported(
    xyz1: Tensor, moving: Tensor, rigid: Tensor, xyz2: Tensor, mask2: Tensor
) -> Tensor:
    """(B, N) bool: ``xyz1 + moving`` lies strictly nearer to a real frame-2 point than
    ``xyz1 + rigid`` (Euclidean distance to the nearest one; no gradient).

    A point whose moving flow equals its rigid flow is not supported (ties go to the rigid flow).

    Args:
        xyz1: frame-1 points (B, N, 3).
        moving: the flow of a point judged dynamic (B, N, 3).
        rigid: the chosen rigid flow (B, N, 3).
        xyz2: frame-2 points (B, M, 3).
        mask2: (B, M) bool, True for real frame-2 points.
    """
    q, far = xyz2.detach(), ~mask2[:, None, :]  # (B, 1, M)

    def nearest(points: Tensor) -> Tensor:
        d2 = ((points.detach()[:, :, None, :] - q[:, None, :, :]) ** 2).sum(-1)  # (B, N, M)
        return d2.masked_fill(far, float("inf")).amin(-1)

    return nearest(xyz1 + moving) < nearest(xyz1 + rigid)
