"""kNN and neighbour gathering in plain torch, for the model's layers and the flow losses.

Neighbourhoods are found with ``torch.cdist`` + ``topk`` (no custom ops). A neighbour that must
be ignored (padding, beyond a radius, or filler when a cloud has fewer than ``k`` real points) has
its index replaced by the nearest real neighbour's (:func:`fill_invalid`).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor


def knn(
    query: Tensor, ref: Tensor, ref_mask: Tensor | None, k: int, exclude_self: bool = False
) -> tuple[Tensor, Tensor, Tensor]:
    """The ``k`` nearest ``ref`` points of every ``query`` point, nearest first.

    Args:
        query: positions (B, N, 3).
        ref: positions (B, M, 3).
        ref_mask: (B, M) bool, True for real points; None when all are real.
        k: neighbours wanted; at most M are returned.
        exclude_self: ``query`` is ``ref``; a point is never its own neighbour.

    Returns:
        ``(sq_dist, idx, valid)``, each (B, N, min(k, M)): squared distances (0 where invalid),
        indices into ``ref``, and whether the neighbour is a real point. The search is not
        differentiated (neighbourhoods are data, not parameters).
    """
    k = min(k, ref.shape[1])
    with torch.no_grad():
        sq = torch.cdist(query, ref).square()  # (B, N, M)
        if ref_mask is not None:
            sq = sq.masked_fill(~ref_mask[:, None, :], float("inf"))
        if exclude_self:
            sq = sq.diagonal_scatter(
                torch.full_like(sq.diagonal(dim1=1, dim2=2), torch.inf), 0, 1, 2
            )
        sq_k, idx = _smallest(sq, k)  # (B, N, k)
    valid = torch.isfinite(sq_k)
    return torch.where(valid, sq_k, torch.zeros_like(sq_k)), idx, valid


def _smallest(sq: Tensor, k: int) -> tuple[Tensor, Tensor]:
    """The ``k`` smallest entries of each row of ``sq`` (B, N, M) and their indices, ascending.

    On the CPU, numpy's introselect (``argpartition``) is about twice as fast as ``torch.topk``
    for radar-sized rows (k = 16 of 512), which is most of the model's latency budget.
    """
    if sq.device.type != "cpu" or k == sq.shape[-1]:
        return torch.topk(sq, k, dim=-1, largest=False, sorted=True)
    a = sq.numpy()
    part = np.argpartition(a, k - 1, axis=-1)[..., :k]  # (B, N, k), unordered
    vals = np.take_along_axis(a, part, axis=-1)  # (B, N, k)
    order = np.argsort(vals, axis=-1, kind="stable")
    idx = np.take_along_axis(part, order, axis=-1)
    return torch.from_numpy(np.take_along_axis(vals, order, axis=-1)), torch.from_numpy(idx)


def fill_invalid(idx: Tensor, valid: Tensor) -> Tensor:
    """``idx`` (B, N, k) with every invalid entry replaced by the nearest neighbour's index."""
    return torch.where(valid, idx, idx[..., :1])


def gather(values: Tensor, idx: Tensor) -> Tensor:
    """``values[b, idx[b, n, j]]`` for every batch b: (B, M, C) and (B, N, k) to (B, N, k, C)."""
    B, M, C = values.shape
    _, N, k = idx.shape
    offset = torch.arange(B, device=idx.device).view(B, 1, 1) * M
    flat = values.reshape(B * M, C)  # (B*M, C)
    rows = (idx + offset).reshape(-1)  # (B*N*k,)
    return flat.index_select(0, rows).reshape(B, N, k, C)  # (B, N, k, C)
