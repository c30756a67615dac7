"""The rigid-transformation head: weighted Kabsch on the static score, and the rigid flow.

The Kabsch solve itself is :func:`shared.geometry.kabsch` (the project's one implementation:
centroids weighted by the weight sum, reflection fixed on the last column of U, the identity with
finite gradients for a frame that spans no plane). This module only makes the weights honour the
padding mask and solves in float64. :func:`doppler_prior` is the other rigid motion the network
can take (``ModelConfig.rigid_prior == "doppler"``): the classical Doppler-plus-alignment
transform of :mod:`radarflow.model.doppler`, per batch element.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch
from torch import Tensor

from radarflow.model.doppler import DopplerConfig, EgoEstimate, FloatArray, pair_transform
from shared.geometry import kabsch


def rigid_fit(
    src: Tensor, dst: Tensor, weights: Tensor, mask: Tensor | None = None
) -> tuple[Tensor, Tensor]:
    """``(R, t)`` minimising ``Σ_i m_i w_i |R src_i + t - dst_i|²`` for each batch element.

    Solved in float64 (the 3x3 SVD is cheap; its gradient is better conditioned) and returned in
    the input dtype. A frame whose weighted points do not span a plane (no real point, all
    weights zero, or every weighted point on one line) gets the identity from
    :func:`shared.geometry.kabsch`: there the SVD gradient would be NaN and would poison the
    whole batch.

    Args:
        src: frame-1 points (B, N, 3).
        dst: their estimated frame-2 positions (B, N, 3), e.g. ``src + coarse_flow``.
        weights: non-negative weights (B, N), e.g. static scores.
        mask: (B, N) bool, True for real points; None when all are real.

    Returns:
        ``R`` (B, 3, 3) and ``t`` (B, 3) with ``dst ≈ src @ R.mT + t``: ``T_21``, frame 1 into 2.
    """
    w = weights.to(torch.float64)
    if mask is not None:
        w = w * mask.to(torch.float64)
    R, t = kabsch(src.to(torch.float64), dst.to(torch.float64), w)
    return R.to(src.dtype), t.to(src.dtype)


def rigid_flow(xyz: Tensor, R: Tensor, t: Tensor) -> Tensor:
    """Scene flow of static points ``(R - I) p + t``, shape (B, N, 3).

    Paper Eq. 4 prints ``(I - R) P + t``; with ``p_2 = R p_1 + t`` (Eq. 5, DESIGN §3) the flow
    ``p_2 - p_1`` is ``(R - I) p_1 + t``, which is what is computed.
    """
    return xyz @ R.mT + t[:, None, :] - xyz


def doppler_prior(
    pc1: Tensor,
    pc2: Tensor,
    mask1: Tensor,
    mask2: Tensor,
    interval: Tensor,
    config: DopplerConfig | None = None,
    fits: Sequence[tuple[FloatArray, EgoEstimate]] | None = None,
) -> tuple[Tensor, Tensor]:
    """``(R, t)`` of ``T_21`` per batch element from :func:`radarflow.model.doppler.pair_transform`.

    The classical Doppler-plus-alignment ego-motion on each element's real points, solved in
    numpy float64 (no gradient flows through it) and returned in ``pc1``'s dtype and device.

    Args:
        pc1: frame-1 points (B, N, 5) ``(x, y, z, v_r, rcs)``.
        pc2: frame-2 points (B, M, 5).
        mask1: (B, N) bool, True for real points.
        mask2: (B, M) bool.
        interval: (B,) frame intervals in seconds.
        config: the fit's constants (the baseline's when None).
        fits: the batch's :func:`classical_fits` when already made (then ``config`` is unused).
    """
    if fits is None:
        fits = classical_fits(pc1, pc2, mask1, mask2, interval, config)
    T = np.stack([T for T, _ in fits])  # (B, 4, 4)
    T_t = torch.from_numpy(T).to(device=pc1.device, dtype=pc1.dtype)
    return T_t[:, :3, :3], T_t[:, :3, 3]


def real_points(
    pc1: Tensor, pc2: Tensor, mask1: Tensor, mask2: Tensor, interval: Tensor
) -> tuple[list[FloatArray], list[FloatArray], FloatArray]:
    """Per batch element its real points of each frame in float64 numpy, and the intervals (B,)."""
    a1 = pc1.detach().to("cpu", torch.float64).numpy()
    a2 = pc2.detach().to("cpu", torch.float64).numpy()
    k1, k2 = mask1.detach().cpu().numpy(), mask2.detach().cpu().numpy()
    dts = interval.detach().to("cpu", torch.float64).numpy()
    real1 = [a[k] for a, k in zip(a1, k1, strict=True)]
    return real1, [a[k] for a, k in zip(a2, k2, strict=True)], dts


def classical_fits(
    pc1: Tensor,
    pc2: Tensor,
    mask1: Tensor,
    mask2: Tensor,
    interval: Tensor,
    config: DopplerConfig | None = None,
) -> list[tuple[FloatArray, EgoEstimate]]:
    """Per batch element the classical ``T_21`` and its Doppler fit
    (:func:`~radarflow.model.doppler.pair_transform` on the real points), made once for the
    refinement's second start, the checked prior and :func:`doppler_prior` alike (the yaw
    search is the costly part); arguments as :func:`doppler_prior`'s.
    """
    cfg = config or DopplerConfig()
    p1, p2, dts = real_points(pc1, pc2, mask1, mask2, interval)
    return [pair_transform(a, b, float(dt), cfg) for a, b, dt in zip(p1, p2, dts, strict=True)]
