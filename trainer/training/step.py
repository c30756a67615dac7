"""One optimiser step, shared by every training loop (simulation and real fine-tuning)."""

from __future__ import annotations

from collections.abc import Iterable

import torch


def optimizer_step(
    optimizer: torch.optim.Optimizer,
    loss: torch.Tensor,
    parameters: Iterable[torch.nn.Parameter],
    grad_clip: float,
) -> None:
    """Clear the gradients, back-propagate ``loss``, clip their norm to ``grad_clip``, step.

    Args:
        optimizer: the optimiser over ``parameters``.
        loss: the scalar to minimise.
        parameters: whose gradient norm is clipped (the unwrapped model's under DDP).
        grad_clip: the largest total gradient norm; 0 clips nothing.
    """
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    if grad_clip > 0:
        torch.nn.utils.clip_grad_norm_(parameters, grad_clip)
    optimizer.step()
