"""RadarFlowNet: radar scene flow and rigid transformation from two consecutive 4D radar clouds.

RaFlow/CMFlow family (paper §III-A, "point-wise latent features from two consecutive point
clouds ... sent to two heads to infer the radar rigid transformation and coarse scene flow"):

1. a shared multi-scale set-conv encoder on ``(x, y, z, v_r, rcs)`` of each cloud;
2. a cost volume from each frame-1 point to its nearest frame-2 points;
3. a set-conv decoder, then a coarse scene-flow head and a per-point static-score head;
4. a rigid head: weighted Kabsch of ``p -> p + coarse_flow`` with the static scores as weights,
   or, with ``ModelConfig.rigid_prior == "doppler"``, the classical Doppler-plus-alignment
   transform of the two clouds (:func:`~radarflow.model.rigid.doppler_prior`), a dynamic point
   then taking that rigid flow plus its coarse flow's departure from the Kabsch fit; with
   ``"checked"``, that transform only on the pairs where it aligns the clouds clearly better
   (:mod:`radarflow.model.choice`), and a point the chosen motion's Doppler explains static
   (``"checked-radial"``: a dynamic point's radial motion is the one its Doppler measures;
   ``"checked-frame2"``: where the classical transform was taken, a dynamic point keeps its own
   motion only where that puts it nearer to frame 2 than the rigid flow);
5. points judged static (score above the threshold) take the rigid flow ``(R - I) p + t``.

With ``ModelConfig.doppler_refine`` the rigid head's fit is refined jointly with the Doppler of
its weighted points (:mod:`radarflow.model.refine`; with ``refine_classical_start`` also from the
classical motion, the lower joint cost kept) before step 4's priors; with
``prior_in_training`` off, the refinement and the prior run only in eval mode.

Inputs may be padded to a bucket size; masks mark the real points and every neighbourhood,
pooling and the Kabsch weights honour them. The module knows nothing about training.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor, nn

from radarflow.model.choice import (
    checked_prior,
    doppler_motion,
    doppler_residual,
    frame2_supported,
)
from radarflow.model.config import ModelConfig
from radarflow.model.doppler import EgoEstimate, FloatArray
from radarflow.model.errors import ModelInputError
from radarflow.model.features import normalize_points
from radarflow.model.layers import CostVolume, SetConv, fill_invalid, knn
from radarflow.model.refine import refine_best
from radarflow.model.rigid import classical_fits, doppler_prior, rigid_fit, rigid_flow


@dataclass(frozen=True)
class FlowOutput:
    """What :class:`RadarFlowNet` returns; every per-point field is zero at padded points.

    Attributes:
        flow: final scene flow (B, N, 3), metres, frame-2 minus frame-1 coordinates.
        coarse_flow: the scene-flow head's estimate (B, N, 3).
        static_score: probability that a point is static (B, N), in [0, 1].
        static_logit: the logit of ``static_score`` (B, N), for the segmentation loss.
        R: rotation (B, 3, 3) of ``T_21`` (frame-1 coordinates into frame 2).
        t: translation (B, 3) of ``T_21``.
        rigid_flow: ``(R - I) p + t`` for every point (B, N, 3).
        is_static: (B, N) bool, the points that took the rigid flow.
    """

    flow: Tensor
    coarse_flow: Tensor
    static_score: Tensor
    static_logit: Tensor
    R: Tensor
    t: Tensor
    rigid_flow: Tensor
    is_static: Tensor


def _check_cloud(pc: Tensor, mask: Tensor | None, name: str, batch: int | None) -> None:
    if not isinstance(pc, Tensor) or pc.dim() != 3 or pc.shape[-1] != 5:
        shape = tuple(pc.shape) if isinstance(pc, Tensor) else type(pc).__name__
        raise ModelInputError(f"RadarFlowNet: {name} must be a (B, N, 5) tensor, got {shape}")
    if not pc.is_floating_point():
        raise ModelInputError(f"RadarFlowNet: {name} must be floating point, got {pc.dtype}")
    if pc.shape[1] == 0 or (batch is not None and pc.shape[0] != batch):
        raise ModelInputError(f"RadarFlowNet: {name} shape {tuple(pc.shape)} does not fit")
    if mask is not None and (mask.dtype != torch.bool or mask.shape != pc.shape[:2]):
        raise ModelInputError(
            f"RadarFlowNet: mask of {name} must be bool {tuple(pc.shape[:2])}, "
            f"got {mask.dtype} {tuple(mask.shape)}"
        )


def _pad(x: Tensor, length: int) -> Tensor:
    """Zero-pad dimension 1 of ``x`` to ``length``."""
    if x.shape[1] == length:
        return x
    pad = x.new_zeros((x.shape[0], length - x.shape[1], *x.shape[2:]))
    return torch.cat([x, pad], dim=1)


def _checked(
    cfg: ModelConfig,
    pc1: Tensor,
    pc2: Tensor,
    mask1: Tensor,
    mask2: Tensor,
    dt: Tensor,
    xyz1: Tensor,
    real: Tensor,
    coarse: Tensor,
    rigid: Tensor,
    R: Tensor,
    t: Tensor,
    fits: list[tuple[FloatArray, EgoEstimate]] | None,
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """The checked priors: ``(R, t)``, rigid flow, dynamic flow and the Doppler-static points.

    Per pair the classical transform replaces the network's ``(R, t)`` only where it aligns
    clearly better (:func:`~radarflow.model.choice.checked_prior`); there a dynamic point keeps
    its coarse flow's departure from the network's own rigid flow on top of the classical one.
    With ``"checked-radial"`` the radial part of that motion is the point's Doppler residual;
    with ``"checked-frame2"``, on the pairs that took the classical transform, a dynamic point
    whose own motion does not put it nearer to frame 2 than the rigid flow is static too.
    """
    R, t, use = checked_prior(pc1, pc2, mask1, mask2, dt, R, t, cfg.prior_margin, fits=fits)
    u = use[:, None, None]
    chosen = torch.where(u, rigid_flow(xyz1, R, t) * real, rigid)  # (B, L, 3)
    resid = doppler_residual(pc1, R, t, dt)  # (B, L), m/s
    if cfg.rigid_prior == "checked-radial":
        moving = doppler_motion(xyz1, chosen, coarse - rigid, resid, dt) * real
    else:
        moving = torch.where(u, chosen + coarse - rigid, coarse)
    static = resid.abs() < cfg.doppler_static_mps
    if cfg.rigid_prior == "checked-frame2" and bool(use.any()):
        # Frame 2 decides where the network's motion lost (pairs that kept it stay "checked").
        seen = frame2_supported(xyz1, moving, chosen, pc2[..., :3], mask2)
        static = static | (use[:, None] & ~seen)
    return R, t, chosen, moving, static


def refined(
    cfg: ModelConfig,
    pc1: Tensor,
    coarse: Tensor,
    weights: Tensor,
    mask1: Tensor,
    R: Tensor,
    t: Tensor,
    dt: Tensor,
    fits: list[tuple[FloatArray, EgoEstimate]] | None = None,
) -> tuple[Tensor, Tensor]:
    """The rigid head's ``(R, t)`` refined with the Doppler, per batch element (no gradient);
    with ``fits`` (:func:`~radarflow.model.rigid.classical_fits`) also from each pair's
    classical motion where its Doppler fit has inliers, keeping the lower joint cost."""
    a = pc1.detach().to("cpu", torch.float64).numpy()
    f = coarse.detach().to("cpu", torch.float64).numpy()
    w = weights.detach().to("cpu", torch.float64).numpy()
    k = mask1.detach().cpu().numpy()
    Rn = R.detach().to("cpu", torch.float64).numpy()
    tn = t.detach().to("cpu", torch.float64).numpy()
    dts = dt.detach().to("cpu", torch.float64).numpy()
    Rs, ts = [], []
    for b in range(len(a)):
        xyz = a[b][k[b], :3]
        starts = [(Rn[b], tn[b])]
        if fits is not None and fits[b][1].inliers.sum() >= 3:
            starts.append((fits[b][0][:3, :3], fits[b][0][:3, 3]))
        Rb, tb, _ = refine_best(
            xyz,
            xyz + f[b][k[b]],
            a[b][k[b], 3],
            w[b][k[b]],
            starts,
            float(dts[b]),
            cfg.refine_sigma_m,
            cfg.refine_sigma_mps,
        )
        Rs.append(Rb)
        ts.append(tb)
    R_out = torch.from_numpy(np.stack(Rs)).to(device=pc1.device, dtype=pc1.dtype)
    return R_out, torch.from_numpy(np.stack(ts)).to(device=pc1.device, dtype=pc1.dtype)


class RadarFlowNet(nn.Module):
    """The radar scene-flow network; build it with :func:`build_model`."""

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        c, h, s = config.feat_dim, config.hidden, config.xyz_scale
        self.scale_convs = nn.ModuleList(SetConv(5, h, h, s) for _ in config.encoder_k)
        self.encoder_out = SetConv(h * len(config.encoder_k), c, c, s)
        self.cost = CostVolume(c, s)
        self.flow_conv = SetConv(2 * c, c, c, s)
        self.flow_head = nn.Sequential(nn.Linear(2 * c, c), nn.ReLU(), nn.Linear(c, 3))
        self.static_head = nn.Sequential(nn.Linear(2 * c, c // 2), nn.ReLU(), nn.Linear(c // 2, 1))

    def forward(
        self,
        pc1: Tensor,
        pc2: Tensor,
        mask1: Tensor | None = None,
        mask2: Tensor | None = None,
        interval: Tensor | float | None = None,
    ) -> FlowOutput:
        """Scene flow of ``pc1``'s points towards ``pc2``.

        Args:
            pc1: frame-1 points (B, N, 5) ``(x, y, z, v_r, rcs)``, metres, m/s, dBsm.
            pc2: frame-2 points (B, M, 5).
            mask1: (B, N) bool, True for real points; None when all are real.
            mask2: (B, M) bool, likewise.
            interval: frame interval(s) in seconds, (B,) or one for all; read only by the
                Doppler rigid prior (None: ``config.frame_interval_s``).
        """
        _check_cloud(pc1, mask1, "pc1", None)
        _check_cloud(pc2, mask2, "pc2", pc1.shape[0])
        cfg = self.config
        B, N, M = pc1.shape[0], pc1.shape[1], pc2.shape[1]
        L = max(N, M)
        m1 = torch.ones(B, N, dtype=torch.bool, device=pc1.device) if mask1 is None else mask1
        m2 = torch.ones(B, M, dtype=torch.bool, device=pc2.device) if mask2 is None else mask2
        pts = torch.cat([_pad(pc1, L), _pad(pc2, L)], dim=0)  # (2B, L, 5), one encoder pass
        mask = torch.cat([_pad(m1, L), _pad(m2, L)], dim=0)  # (2B, L)
        xyz = pts[..., :3]  # (2B, L, 3)

        # 1. Multi-scale set-conv encoder (shared by both clouds).
        sq, idx, valid = knn(xyz, xyz, mask, cfg.neighbours)  # (2B, L, K) each
        feat0 = normalize_points(pts, cfg)  # (2B, L, 5)
        scales = []
        for conv, k, r in zip(self.scale_convs, cfg.encoder_k, cfg.encoder_radius, strict=True):
            near = valid[..., :k] & (sq[..., :k] <= r * r)  # (2B, L, k)
            scales.append(conv(xyz, xyz, feat0, fill_invalid(idx[..., :k], near)))
        local = fill_invalid(idx[..., : cfg.local_k], valid[..., : cfg.local_k])  # (2B, L, kl)
        feat = self.encoder_out(xyz, xyz, torch.cat(scales, dim=-1), local)  # (2B, L, C)
        xyz1, xyz2, f1, f2 = xyz[:B], xyz[B:], feat[:B], feat[B:]  # (B, L, 3|C)
        mask1_l = mask[:B]  # (B, L)

        # 2. Cost volume, frame-1 points against their nearest frame-2 points.
        _, cidx, cvalid = knn(xyz1, xyz2, mask[B:], cfg.cost_k)  # (B, L, kc)
        cost = self.cost(xyz1, f1, xyz2, f2, fill_invalid(cidx, cvalid))  # (B, L, C)

        # 3. Decoder and heads.
        g = self.flow_conv(xyz1, xyz1, torch.cat([f1, cost], dim=-1), local[:B])  # (B, L, C)
        h = torch.cat([g, cost], dim=-1)  # (B, L, 2C)
        real = mask1_l[..., None].to(pc1.dtype)  # (B, L, 1)
        coarse = self.flow_head(h) * real  # (B, L, 3)
        logit = self.static_head(h)[..., 0] * real[..., 0]  # (B, L)
        score = torch.sigmoid(logit) * real[..., 0]  # (B, L)

        # 4. Rigid head: weighted Kabsch on the static score (weights zero at padding), refined
        # with the Doppler where asked, then, with the Doppler prior, the Doppler-plus-alignment
        # transform of the clouds instead.
        R, t = rigid_fit(xyz1, xyz1 + coarse, score + cfg.weight_floor, mask1_l)
        moving = coarse  # (B, L, 3), the flow of points judged dynamic
        is_static = score > cfg.static_threshold  # (B, L)
        prior = cfg.prior_in_training or not self.training
        dt = torch.as_tensor(
            cfg.frame_interval_s if interval is None else interval, dtype=torch.float64
        ).expand(B)
        p1, p2 = _pad(pc1, L), _pad(pc2, L)
        fits = None  # the classical motion per pair, made once for the refinement and the check
        if cfg.doppler_refine and cfg.refine_classical_start and prior:
            fits = classical_fits(p1, p2, mask1_l, mask[B:], dt)
        if cfg.doppler_refine and prior:
            R, t = refined(cfg, p1, coarse, score + cfg.weight_floor, mask1_l, R, t, dt, fits)
        rigid = rigid_flow(xyz1, R, t) * real  # (B, L, 3)
        if cfg.rigid_prior != "none" and prior:
            if cfg.rigid_prior == "doppler":
                R, t = doppler_prior(p1, p2, mask1_l, mask[B:], dt, fits=fits)
                classical = rigid_flow(xyz1, R, t) * real  # (B, L, 3)
                # The coarse flow carries the network's own ego-motion; under the Doppler
                # transform a dynamic point keeps only its motion relative to that.
                moving, rigid = classical + coarse - rigid, classical
            else:
                R, t, rigid, moving, doppler_static = _checked(
                    cfg, p1, p2, mask1_l, mask[B:], dt, xyz1, real, coarse, rigid, R, t, fits
                )
                is_static = doppler_static if cfg.doppler_segments else is_static | doppler_static

        # 5. Points judged static take the rigid flow.
        is_static = is_static & mask1_l  # (B, L)
        flow = torch.where(is_static[..., None], rigid, moving)  # (B, L, 3)
        return FlowOutput(
            flow=flow[:, :N],
            coarse_flow=coarse[:, :N],
            static_score=score[:, :N],
            static_logit=logit[:, :N],
            R=R,
            t=t,
            rigid_flow=rigid[:, :N],
            is_static=is_static[:, :N],
        )


def build_model(config: ModelConfig | None = None) -> RadarFlowNet:
    """A freshly initialised :class:`RadarFlowNet` (default configuration when None)."""
    return RadarFlowNet(config if config is not None else ModelConfig())


def rebuilt(model: RadarFlowNet, config: ModelConfig) -> RadarFlowNet:
    """``model``'s weights in a network built under ``config`` (another inference setting or
    rigid prior: the parameters are the same), in ``model``'s train/eval mode."""
    out = build_model(config)
    out.load_state_dict(model.state_dict())
    return out.train(model.training)


def count_parameters(model: nn.Module, trainable_only: bool = True) -> int:
    """The number of (trainable) parameters of ``model``."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad or not trainable_only)
