"""L_flow, the scene-flow loss of paper Eq. 9: ``λ_opt L_opt + L_self + L_dyn``."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from radarflow.losses.config import LossConfig
from radarflow.losses.dynamic import DynamicFlowLoss
from radarflow.losses.errors import LossInputError
from radarflow.losses.optical import OpticalFlowLoss
from radarflow.losses.result import LossResult
from radarflow.losses.self_supervised import SelfSupervisedLoss


class FlowLoss(nn.Module):
    """``L_flow = λ_opt L_opt + L_self + L_dyn`` (Eq. 9, λ_opt = 0.1 in the paper)."""

    def __init__(self, config: LossConfig | None = None) -> None:
        super().__init__()
        self.config = config or LossConfig()
        self.self_supervised = SelfSupervisedLoss(self.config.self_supervised)
        self.dynamic = DynamicFlowLoss()
        self.optical = OpticalFlowLoss(self.config.min_depth, self.config.opt_normalisation)

    def forward(
        self,
        *,
        flow: Tensor,
        coarse_flow: Tensor,
        pc1: Tensor,
        pc2: Tensor,
        radial_velocity: Tensor,
        dt: Tensor | float,
        mask1: Tensor | None = None,
        mask2: Tensor | None = None,
        dyn_flow: Tensor | None = None,
        dyn_selected: Tensor | None = None,
        optical_flow: Tensor | None = None,
        optical_selected: Tensor | None = None,
        K: Tensor | None = None,
        T_cam_radar: Tensor | None = None,
        weights: Tensor | None = None,
    ) -> LossResult:
        """The three terms and their sum.

        L_self acts on the final ``flow`` (as in RaFlow); L_dyn and L_opt on ``coarse_flow``
        (paper: "f̂_i is the coarse flow from the scene flow head"). A supervised term whose
        targets are None is 0.

        Args:
            flow: final flow (B, N, 3).
            coarse_flow: coarse flow (B, N, 3).
            pc1: frame-1 points (B, N, 3).
            pc2: frame-2 points (B, M, 3).
            radial_velocity: frame-1 v_r (B, N), m/s.
            dt: frame interval, seconds (scalar or (B,)).
            mask1: (B, N) real points of frame 1.
            mask2: (B, M) real points of frame 2.
            dyn_flow: (B, N, 3) dynamic flow targets.
            dyn_selected: (B, N) bool, points that have one.
            optical_flow: (B, N, 2) optical-flow targets in pixels.
            optical_selected: (B, N) bool, points that have one.
            K: intrinsics (3, 3) or (B, 3, 3), needed with ``optical_flow``.
            T_cam_radar: extrinsic (4, 4) or (B, 4, 4), needed with ``optical_flow``.
            weights: optional (B, N) confidences for L_dyn and L_opt.
        """
        self_sup = self.self_supervised(pc1, pc2, flow, radial_velocity, dt, mask1, mask2)
        zero = flow.new_zeros(())
        dyn = zero
        if dyn_flow is not None and dyn_selected is not None:
            if self.config.dyn_needs_optical:
                seen = (
                    torch.zeros_like(dyn_selected) if optical_selected is None else optical_selected
                )
                dyn_selected = dyn_selected & seen
            dyn = self.dynamic(coarse_flow, dyn_flow, dyn_selected, weights)
        opt = zero
        if optical_flow is not None and optical_selected is not None:
            if K is None or T_cam_radar is None:
                raise LossInputError("FlowLoss: optical_flow needs K and T_cam_radar")
            opt = self.optical(
                coarse_flow, pc1, optical_flow, optical_selected, K, T_cam_radar, weights
            )
        total = self.config.lambda_opt * opt + self_sup.total + dyn
        terms = {"opt": opt, "self": self_sup.total, "dyn": dyn, **self_sup.terms}
        return LossResult(total, terms)
