"""Masked reductions shared by the losses.

Masks are (B, N) and either bool (True for a real, selected point) or float weights >= 0; None
means every point counts. Every reduction over an empty selection returns exactly 0 with zero
(finite) gradients, never NaN.
"""

from __future__ import annotations

import torch
from torch import Tensor

from radarflow.losses.errors import LossInputError


def as_weights(mask: Tensor | None, like: Tensor, name: str) -> Tensor:
    """``mask`` as float weights shaped like ``like``'s first two dimensions (B, N)."""
    shape = tuple(like.shape[:2])
    if mask is None:
        return like.new_ones(shape)
    if tuple(mask.shape) != shape:
        raise LossInputError(f"{name}: mask shape {tuple(mask.shape)} does not fit {shape}")
    return mask.to(like.dtype)


def combine(*masks: Tensor | None) -> Tensor | None:
    """The product of the given masks/weights (None ones are skipped; all None gives None)."""
    out: Tensor | None = None
    for m in masks:
        if m is None:
            continue
        m = m.float() if m.dtype == torch.bool else m
        out = m if out is None else out * m
    return out


def weighted_mean(values: Tensor, weights: Tensor) -> Tensor:
    """``Σ w v / Σ w`` over all elements (a pooled mean), exactly 0 when ``Σ w`` is 0.

    Values where the weight is 0 are ignored even if they are not finite.
    """
    selected = weights > 0
    num = (torch.where(selected, values, torch.zeros_like(values)) * weights).sum()
    return num / weights.sum().clamp_min(1e-12)


def check_points(x: Tensor, name: str, last: int = 3) -> None:
    """Raise unless ``x`` is a floating tensor of shape (B, N, last)."""
    if not isinstance(x, Tensor) or x.dim() != 3 or x.shape[-1] != last:
        shape = tuple(x.shape) if isinstance(x, Tensor) else type(x).__name__
        raise LossInputError(f"{name}: expected shape (B, N, {last}), got {shape}")
    if not x.is_floating_point():
        raise LossInputError(f"{name}: expected a floating-point tensor, got {x.dtype}")


def check_same(a: Tensor, b: Tensor, name: str) -> None:
    """Raise unless ``a`` and ``b`` have the same shape."""
    if a.shape != b.shape:
        raise LossInputError(f"{name}: shapes differ: {tuple(a.shape)} vs {tuple(b.shape)}")


def safe_norm(x: Tensor, dim: int = -1, eps: float = 1e-12) -> Tensor:
    """Euclidean norm with a finite gradient at 0 (``sqrt(|x|² + eps)`` minus ``sqrt(eps)``)."""
    return (x.square().sum(dim=dim) + eps).sqrt() - eps**0.5
