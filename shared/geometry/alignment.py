"""Least-squares rigid and similarity alignment of point sets (Kabsch, Umeyama).

One algorithm, :func:`_procrustes`, serves numpy arrays and torch tensors alike (see
``_backend``); with tensors it is differentiable, which the radar model's rigid head relies on.
It minimises ``Σ w_i |s R src_i + t - dst_i|²`` over rotations ``R`` (det +1), translations ``t``
and, for Umeyama, a scale ``s``:

* weighted centroids ``μ = Σ w_i x_i / Σ w_i`` (divided by the weight sum, not by N);
* ``H = Σ w_i (src_i - μ_s)(dst_i - μ_d)ᵀ = U S Vᵀ``;
* ``R = V diag(1, 1, d) Uᵀ`` with ``d = sign det(V Uᵀ)``: when the best orthogonal matrix is a
  reflection, the singular vector of the smallest singular value (the last column of ``U``) is
  negated, which gives the best proper rotation;
* ``s = (S₁ + S₂ + d S₃) / Σ w_i |src_i - μ_s|²`` and ``t = μ_d - s R μ_s``.

numpy input is validated (shapes, NaN/inf, negative weights, all-zero weights raise
:class:`GeometryError`). torch input is checked for shapes only, so the training loop never
waits on a device sync; there the weight sum is clamped to ``WEIGHT_EPS`` instead of raising.
Fewer than three non-collinear points leave ``R`` under-determined. numpy still returns a proper
rotation that minimises the cost. torch :func:`kabsch` returns the identity for such a frame
(weights summing to at most ``WEIGHT_EPS``, or every weighted point on one line) with finite
(zero) gradients, so that one degenerate frame cannot poison a batch with NaN: the frame is
swapped, without a data-dependent branch, for a fixed point set whose singular values are
distinct. Other frames of the batch are solved exactly as if it were not there. Exactly
symmetric (repeated-singular-value) but non-degenerate configurations still have infinite SVD
gradients.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, overload

import numpy as np
from numpy.typing import ArrayLike

from shared.geometry._backend import Ops, is_tensor, ops_for
from shared.geometry._checks import FloatArray, check_finite, float_tail
from shared.geometry.errors import GeometryError

if TYPE_CHECKING:
    import torch

# Weight sums below this are treated as zero (numpy: error; torch: clamped, Kabsch: identity).
WEIGHT_EPS = 1e-12
# Relative size of the second weighted-covariance eigenvalue below which points are collinear.
COLLINEAR_TOL = 1e-10
# The point set a degenerate torch Kabsch frame is swapped for: it solves to the identity, and its
# distinct singular values keep the SVD gradient finite.
_PLACEHOLDER = ((1.0, 0.0, 0.0), (0.0, 2.0, 0.0), (0.0, 0.0, 3.0), (-1.0, -2.0, -3.0))


def _shape_check(src: Any, dst: Any, weights: Any, name: str) -> None:
    s, d = tuple(src.shape), tuple(dst.shape)
    if len(s) < 2 or s[-1] != 3:
        raise GeometryError(f"{name}: src must have shape (..., N, 3), got {s}")
    if s != d:
        raise GeometryError(f"{name}: src and dst shapes differ: {s} vs {d}")
    if s[-2] == 0:
        raise GeometryError(f"{name}: no points (N = 0)")
    if weights is not None:
        w = tuple(weights.shape)
        try:
            np.broadcast_shapes(w, s[:-1])
        except ValueError as err:
            raise GeometryError(f"{name}: weights shape {w} does not fit points {s[:-1]}") from err
        if len(w) == 0 or w[-1] != s[-2]:
            raise GeometryError(f"{name}: weights shape {w} does not fit points {s[:-1]}")


def _prepare(src: Any, dst: Any, weights: Any, name: str) -> tuple[Ops, Any, Any, Any]:
    """Convert to one backend, validate, and return ``(ops, src, dst, weights)``."""
    ops = ops_for(src, dst, weights)
    if ops.is_torch:
        like = next(x for x in (src, dst, weights) if is_tensor(x))
        src, dst = ops.asarray(src, like), ops.asarray(dst, like)
        w = None if weights is None else ops.asarray(weights, like)
        _shape_check(src, dst, w, name)
        if w is None:
            w = src.new_ones(src.shape[:-1])
        return ops, src, dst, w
    src = float_tail(src, (3,), f"{name}: src")
    dst = float_tail(dst, (3,), f"{name}: dst")
    w = None if weights is None else np.asarray(weights, dtype=np.float64)
    _shape_check(src, dst, w, name)
    check_finite(src, f"{name}: src")
    check_finite(dst, f"{name}: dst")
    if w is None:
        return ops, src, dst, np.ones(src.shape[:-1])
    check_finite(w, f"{name}: weights")
    if np.any(w < 0):
        raise GeometryError(f"{name}: weights must be non-negative")
    if np.any(np.sum(w, axis=-1) <= WEIGHT_EPS):
        raise GeometryError(f"{name}: weights sum to zero; at least one point needs weight > 0")
    return ops, src, dst, w


def _procrustes(ops: Ops, src: Any, dst: Any, w: Any, with_scale: bool) -> tuple[Any, Any, Any]:
    """The shared solver: returns ``(s, R, t)`` with shapes (...), (..., 3, 3), (..., 3)."""
    w = w / ops.clamp_min(ops.sum(w, axis=-1, keepdims=True), WEIGHT_EPS)  # (..., N), sums to 1
    mu_src = ops.sum(w[..., None] * src, axis=-2)  # (..., 3)
    mu_dst = ops.sum(w[..., None] * dst, axis=-2)
    x = src - mu_src[..., None, :]  # (..., N, 3)
    y = dst - mu_dst[..., None, :]
    H = ops.swap(x) @ (w[..., None] * y)  # (..., 3, 3)
    U, S, Vh = ops.svd(H)
    d = ops.sign_flip(ops.det(ops.swap(Vh) @ ops.swap(U)))  # (...)
    # Negate the last column of U (smallest singular value) where V Uᵀ would be a reflection.
    keep = ops.constant([1.0, 1.0, 0.0], like=U)
    last = ops.constant([0.0, 0.0, 1.0], like=U)
    flip = keep + d[..., None] * last  # (..., 3)
    U = U * flip[..., None, :]
    R = ops.swap(Vh) @ ops.swap(U)
    if with_scale:
        var_src = ops.sum(w * ops.sum(x * x, axis=-1), axis=-1)  # (...)
        scale = ops.sum(S * flip, axis=-1) / ops.clamp_min(var_src, WEIGHT_EPS)
    else:
        scale = S[..., 0] * 0.0 + 1.0  # ones of the batch shape, in the input's backend
    t = mu_dst - scale[..., None] * (R @ mu_src[..., None])[..., 0]
    return scale, R, t


@overload
def kabsch(
    src: torch.Tensor,
    dst: torch.Tensor | ArrayLike,
    weights: torch.Tensor | ArrayLike | None = None,
) -> tuple[torch.Tensor, torch.Tensor]: ...
@overload
def kabsch(
    src: ArrayLike, dst: ArrayLike, weights: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray]: ...
def kabsch(src: Any, dst: Any, weights: Any = None) -> tuple[Any, Any]:
    """Rotation and translation minimising ``Σ w_i |R src_i + t - dst_i|²``.

    Args:
        src: points (..., N, 3), numpy array (or array-like) or torch tensor. If any argument
            is a tensor, all are converted to tensors like it (pass a tensor as ``src`` for
            precise static typing).
        dst: corresponding points, same shape.
        weights: optional non-negative weights broadcastable to (..., N); default all 1.

    Returns:
        ``(R, t)`` of shapes (..., 3, 3) and (..., 3), of the input's kind (float64 numpy
        arrays, or tensors of the input's dtype and device, differentiable), so that
        ``dst ≈ src @ R.T + t``. torch: the identity, with zero gradients, for a frame whose
        weighted points do not span a plane (see the module docstring).
    """
    ops, s, d, w = _prepare(src, dst, weights, "kabsch")
    if not ops.is_torch:
        _, R, t = _procrustes(ops, s, d, w, with_scale=False)
        return R, t
    import torch

    shape = torch.broadcast_shapes(s.shape[:-1], w.shape)  # (..., N)
    s, d, w = s.expand(*shape, 3), d.expand(*shape, 3), w.expand(shape)
    empty = _degenerate(s, w)  # (...)
    n = shape[-1]
    m = min(n, len(_PLACEHOLDER))
    holder = s.new_zeros(n, 3)
    holder[:m] = torch.tensor(_PLACEHOLDER[:m], dtype=s.dtype, device=s.device)
    holder_w = w.new_zeros(n)
    holder_w[:m] = 1.0
    s = torch.where(empty[..., None, None], holder, s)
    d = torch.where(empty[..., None, None], holder, d)
    w = torch.where(empty[..., None], holder_w, w)
    _, R, t = _procrustes(ops, s, d, w, with_scale=False)
    # With fewer than four points the placeholder itself is degenerate: pin the identity.
    R = torch.where(empty[..., None, None], torch.eye(3, dtype=R.dtype, device=R.device), R)
    return R, torch.where(empty[..., None], torch.zeros_like(t), t)


def _degenerate(src: torch.Tensor, w: torch.Tensor) -> torch.Tensor:
    """(...) bool: frames whose weights sum to at most ``WEIGHT_EPS`` or whose points are collinear.

    Collinear: the second largest eigenvalue of the weighted covariance of ``src`` is under
    ``COLLINEAR_TOL`` of the largest. A data check in float64, without gradient.
    """
    import torch

    with torch.no_grad():
        s, w = src.detach().to(torch.float64), w.detach().to(torch.float64)
        total = w.sum(dim=-1, keepdim=True)  # (..., 1)
        wn = w / total.clamp_min(1e-300)  # (..., N)
        centred = s - (wn[..., None] * s).sum(dim=-2, keepdim=True)  # (..., N, 3)
        cov = centred.mT @ (wn[..., None] * centred)  # (..., 3, 3)
        ev = torch.linalg.eigvalsh(cov)  # (..., 3), ascending
        flat = ev[..., 1] <= COLLINEAR_TOL * ev[..., 2].clamp_min(1e-300)
        return (total[..., 0] <= WEIGHT_EPS) | flat


@overload
def umeyama(
    src: torch.Tensor,
    dst: torch.Tensor | ArrayLike,
    with_scale: bool = True,
    weights: torch.Tensor | ArrayLike | None = None,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]: ...
@overload
def umeyama(
    src: ArrayLike, dst: ArrayLike, with_scale: bool = True, weights: ArrayLike | None = None
) -> tuple[FloatArray, FloatArray, FloatArray]: ...
def umeyama(
    src: Any, dst: Any, with_scale: bool = True, weights: Any = None
) -> tuple[Any, Any, Any]:
    """Similarity ``(s, R, t)`` minimising ``Σ w_i |s R src_i + t - dst_i|²`` (Umeyama 1991).

    Same inputs and backends as :func:`kabsch`; ``s`` has shape (...) (0-d when unbatched) and is
    1 when ``with_scale`` is false. With scale, points that all coincide raise
    :class:`GeometryError` (numpy).
    """
    ops, s, d, w = _prepare(src, dst, weights, "umeyama")
    if with_scale and not ops.is_torch:
        spread = np.sum((s - np.mean(s, axis=-2, keepdims=True)) ** 2, axis=(-2, -1))
        if np.any(spread <= WEIGHT_EPS):
            raise GeometryError("umeyama: source points all coincide; scale is undefined")
    return _procrustes(ops, s, d, w, with_scale)


def align_trajectories(
    est_positions: ArrayLike, gt_positions: ArrayLike, with_scale: bool = False
) -> FloatArray:
    """The transform ``T_gt_est`` (4, 4) that best maps estimated positions onto ground truth.

    ``gt ≈ transform_points(T, est)`` in the least-squares sense (Umeyama, the ATE alignment).
    With ``with_scale`` the top-left block is ``s R`` (a similarity, for monocular estimates).
    Positions are (N, 3), or batched (..., N, 3) giving (..., 4, 4).
    """
    est = float_tail(est_positions, (3,), "align_trajectories: est_positions")
    gt = float_tail(gt_positions, (3,), "align_trajectories: gt_positions")
    scale, R, t = umeyama(est, gt, with_scale=with_scale)
    T = np.zeros((*R.shape[:-2], 4, 4))
    T[..., :3, :3] = np.asarray(scale)[..., None, None] * R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T
