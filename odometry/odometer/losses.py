"""Training losses of the odometer (paper eqs. 1–2)."""

from __future__ import annotations

import torch


def mse_loss(t: torch.Tensor, t_hat: torch.Tensor) -> torch.Tensor:
    """``1/N Σ ‖t − t̂‖²`` over (N, 3) translations."""
    return ((t - t_hat) ** 2).sum(dim=-1).mean()


def gaussian_nll(t: torch.Tensor, t_hat: torch.Tensor, c: torch.Tensor) -> torch.Tensor:
    """``1/N Σ ½(log det Γ + ‖t − t̂‖²_Γ⁻¹)`` with ``Γ = diag(exp(2c))`` (TLIO)."""
    log_det = 2.0 * c.sum(dim=-1)
    maha = (((t - t_hat) * torch.exp(-c)) ** 2).sum(dim=-1)
    return (0.5 * (log_det + maha)).mean()
