"""L_opt: agreement of the projected scene flow with the camera's optical flow (paper Eq. 8).

Convention: ``p`` is a frame-1 radar point in radar frame-1 coordinates and ``p + f`` its
position at frame 2 in radar frame-2 coordinates (DESIGN §3). The camera is rigidly mounted,
so the same extrinsic ``T_cam_radar`` (radar coordinates into the camera optical frame: z
forward, x right, y down) holds at both times, and

    proj(f) = π(K T_cam_radar (p + f)) - π(K T_cam_radar p),   π(x, y, z) = (x / z, y / z)

is the pixel displacement from image 1 to image 2 (u right, v down), compared with the optical
flow target ``o`` sampled at the projection of ``p`` in image 1 (images taken at, or
interpolated to, the radar timestamps).

Units (``normalisation``): Eq. 8 compares pixels, whose squares (hundreds at the start of
training) outweigh the other terms of Eq. 9, which are in metres², about 100×. ``"metric"`` (the
default) divides each pixel error by the focal length and multiplies it by the point's
frame-1 camera depth, ``e_m = (o - proj(f)) z / (fx, fy)``: the displacement across the viewing
ray, at the point's depth, that moves its projection by that many pixels. L_opt is then in
metres², like L_dyn, and λ_opt = 0.1 weighs it as the paper's constant suggests. ``"focal"``
divides by the focal length only (normalised image coordinates, radians²); ``"pixels"`` is
Eq. 8 as written. docs/training.md holds the evidence for the default.
"""

from __future__ import annotations

from typing import Literal, get_args

from torch import Tensor, nn

from radarflow.losses.errors import LossInputError
from radarflow.losses.masks import as_weights, check_points, check_same, combine, weighted_mean

OpticalNormalisation = Literal["metric", "focal", "pixels"]
OPTICAL_NORMALISATIONS: tuple[str, ...] = get_args(OpticalNormalisation)


def project(
    points: Tensor, K: Tensor, T_cam_radar: Tensor, min_depth: float
) -> tuple[Tensor, Tensor]:
    """Pixels (B, N, 2) of radar points (B, N, 3), and whether each lies ``min_depth`` ahead.

    Depths are clamped to ``min_depth`` before the division, so the pixels (and gradients) stay
    finite for points behind the camera; callers drop those with the returned mask.
    """
    R, t = T_cam_radar[..., :3, :3], T_cam_radar[..., :3, 3]  # (B|1, 3, 3), (B|1, 3)
    cam = points @ R.mT + t[..., None, :]  # (B, N, 3)
    pix = cam @ K.mT  # (B, N, 3), homogeneous
    depth = cam[..., 2:3]  # (B, N, 1)
    ahead = depth[..., 0] > min_depth  # (B, N)
    return pix[..., :2] / depth.clamp_min(min_depth), ahead


def _batched(m: Tensor, size: int, batch: int, name: str) -> Tensor:
    if m.shape == (size, size):
        return m[None]
    if m.shape == (batch, size, size):
        return m
    raise LossInputError(f"OpticalFlowLoss: {name} must be ({size}, {size}) or ({batch}, ...)")


class OpticalFlowLoss(nn.Module):
    """``L_opt = 1/N Σ_{i ∈ D} |o_i - proj(f̂_i)|²`` (Eq. 8) over the selected points (dynamic
    points with an optical-flow target) that lie ahead of the camera at both times, with each
    error in the units of ``normalisation`` (module doc).

    Args:
        min_depth: depth (m) in front of the camera below which a point is left out.
        normalisation: ``"metric"`` (metres², default), ``"focal"`` or ``"pixels"`` (Eq. 8).
    """

    def __init__(
        self, min_depth: float = 0.1, normalisation: OpticalNormalisation = "metric"
    ) -> None:
        super().__init__()
        if normalisation not in OPTICAL_NORMALISATIONS:
            raise LossInputError(
                f"OpticalFlowLoss: normalisation {normalisation!r} is not one of "
                f"{OPTICAL_NORMALISATIONS}"
            )
        self.min_depth = min_depth
        self.normalisation = normalisation

    def forward(
        self,
        flow_pred: Tensor,
        pc1: Tensor,
        optical_flow: Tensor,
        selected: Tensor,
        K: Tensor,
        T_cam_radar: Tensor,
        weights: Tensor | None = None,
    ) -> Tensor:
        """Scalar loss.

        Args:
            flow_pred: estimated flow (B, N, 3); the paper applies Eq. 8 to the coarse flow.
            pc1: frame-1 points (B, N, 3), radar coordinates.
            optical_flow: target pixel displacement (B, N, 2) ``(du, dv)`` of each point.
            selected: (B, N) bool, points with a target (False at padding).
            K: camera intrinsics (3, 3) or (B, 3, 3).
            T_cam_radar: radar-to-camera extrinsic (4, 4) or (B, 4, 4).
            weights: optional (B, N) confidences >= 0.
        """
        check_points(flow_pred, "OpticalFlowLoss: flow_pred")
        check_same(flow_pred, pc1, "OpticalFlowLoss: flow_pred and pc1")
        check_points(optical_flow, "OpticalFlowLoss: optical_flow", last=2)
        B = pc1.shape[0]
        K = _batched(K.to(pc1.dtype), 3, B, "K")
        T = _batched(T_cam_radar.to(pc1.dtype), 4, B, "T_cam_radar")
        uv1, ahead1 = project(pc1, K, T, self.min_depth)
        uv2, ahead2 = project(pc1 + flow_pred, K, T, self.min_depth)
        w = as_weights(combine(selected, weights), pc1, "OpticalFlowLoss: selected")
        w = w * (ahead1 & ahead2).detach().to(w.dtype)
        diff = optical_flow - (uv2 - uv1)  # (B, N, 2) pixels
        if self.normalisation != "pixels":
            focal = K.diagonal(dim1=-2, dim2=-1)[..., None, :2]  # (B|1, 1, 2): fx, fy
            diff = diff / focal
            if self.normalisation == "metric":
                cam = pc1 @ T[..., :3, :3].mT + T[..., None, :3, 3]  # (B, N, 3)
                diff = diff * cam[..., 2:3].detach().clamp_min(self.min_depth)
        err = diff.square().sum(dim=-1)  # (B, N)
        return weighted_mean(err, w)
