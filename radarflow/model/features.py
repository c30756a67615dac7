"""Input normalisation of radar points, part of the model so that training and the edge agree."""

from __future__ import annotations

import torch
from torch import Tensor

from radarflow.model.config import ModelConfig

# Point fields, in order (DESIGN §3: PointCloud2 fields x, y, z, v_r, rcs).
POINT_FIELDS = ("x", "y", "z", "v_r", "rcs")


def normalize_points(points: Tensor, config: ModelConfig) -> Tensor:
    """Network input features of raw points (..., 5) ``(x, y, z, v_r, rcs)``, same shape.

    ``(xyz / xyz_scale, v_r / vr_scale, (rcs - rcs_offset) / rcs_scale)``.
    """
    xyz = points[..., 0:3] / config.xyz_scale
    vr = points[..., 3:4] / config.vr_scale
    rcs = (points[..., 4:5] - config.rcs_offset) / config.rcs_scale
    return torch.cat([xyz, vr, rcs], dim=-1)  # (..., 5)
