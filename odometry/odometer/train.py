"""The odometer's training loop: MSE first, then the Gaussian NLL, with random yaw rotations.

Reads top to bottom: data → model and optimiser → epochs (MSE for ``mse_epochs``, NLL after) →
validation → checkpoint. CPU by default; ``device`` is the one switch.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from odometry.odometer.checkpoint import save_checkpoint
from odometry.odometer.errors import OdometerError
from odometry.odometer.inputs import Segments
from odometry.odometer.losses import gaussian_nll, mse_loss
from odometry.odometer.model import InertialOdometer, OdometerConfig


@dataclass(frozen=True)
class OdometerTrainConfig:
    """Optimisation settings; stored in the checkpoint."""

    epochs: int = 30
    mse_epochs: int = 10
    batch_size: int = 128
    lr: float = 1e-3
    weight_decay: float = 1e-5
    random_yaw: bool = True
    #: the perturbation's range, ± degrees. 180 (any yaw) hides the direction of travel: a car
    #: cruising straight has no horizontal acceleration, and its vibration marks the forward
    #: axis but not its sign, so the network could only learn a speed without a direction. A
    #: few degrees keeps the heading frame's "forward" meaningful and still perturbs it.
    yaw_range_deg: float = 180.0
    validation_share: float = 0.1
    seed: int = 0
    device: str = "cpu"


@dataclass
class EpochReport:
    """Losses of one epoch."""

    epoch: int
    loss: str
    train: float
    validation: float
    seconds: float


@dataclass
class OdometerTrainResult:
    """What training did."""

    epochs: list[EpochReport] = field(default_factory=list)
    samples: int = 0
    validation_samples: int = 0


def _rotate_z(x: torch.Tensor, yaw: torch.Tensor) -> torch.Tensor:
    """Rotate the last-axis 3-vectors of ``x`` (B, ..., 3) by ``yaw`` (B,) about z."""
    c, s = torch.cos(yaw), torch.sin(yaw)
    shape = (-1,) + (1,) * (x.ndim - 2)
    c, s = c.view(shape), s.view(shape)
    return torch.stack(
        [c * x[..., 0] - s * x[..., 1], s * x[..., 0] + c * x[..., 1], x[..., 2]], -1
    )


def input_scale(x: np.ndarray) -> tuple[float, ...]:
    """Per-channel spread of windows ``x`` (N, T, 6): RMS of x and y pooled (yaw-invariant),
    the standard deviation of z, for the accelerometer and the gyro alike."""
    flat = x.reshape(-1, x.shape[-1]).astype(np.float64)
    out: list[float] = []
    for base in (0, 3):
        horizontal = float(np.sqrt(np.mean(flat[:, base : base + 2] ** 2)))
        vertical = float(np.std(flat[:, base + 2]))
        out += [horizontal, horizontal, vertical]
    return tuple(max(v, 1e-6) for v in out)


def stack_segments(sets: Sequence[Segments]) -> tuple[np.ndarray, np.ndarray]:
    """The valid windows (N, T, 6) and targets (N, 3) of several logs."""
    xs = [s.imu[s.valid] for s in sets]
    ys = [s.target[s.valid] for s in sets]
    if not xs or sum(len(x) for x in xs) == 0:
        raise OdometerError("no valid training segments")
    return np.concatenate(xs), np.concatenate(ys).astype(np.float32)


def train(
    sets: Sequence[Segments],
    out_dir: Path,
    model_config: OdometerConfig | None = None,
    config: OdometerTrainConfig | None = None,
    data_summary: dict[str, Any] | None = None,
    progress: Callable[[EpochReport], None] | None = None,
) -> OdometerTrainResult:
    """Train a new odometer on ``sets`` and write its checkpoint to ``out_dir`` each epoch.

    Raises:
        OdometerError: fewer than 8 valid segments.
    """
    config = config or OdometerTrainConfig()
    model_config = model_config or OdometerConfig()
    torch.manual_seed(config.seed)
    rng = np.random.default_rng(config.seed)
    x, y = stack_segments(sets)
    if len(x) < 8:
        raise OdometerError(f"{len(x)} valid segments are too few to train on")
    order = rng.permutation(len(x))
    n_val = max(1, round(config.validation_share * len(x)))
    val, tr = order[:n_val], order[n_val:]
    dev = torch.device(config.device)
    X = torch.from_numpy(x).to(dev)  # (N, T, 6)
    Y = torch.from_numpy(y).to(dev)  # (N, 3)

    if all(v == 1.0 for v in model_config.input_scale):
        model_config = replace(model_config, input_scale=input_scale(x[tr]))
    model = InertialOdometer(model_config).to(dev)
    opt = torch.optim.AdamW(model.parameters(), lr=config.lr, weight_decay=config.weight_decay)
    result = OdometerTrainResult(samples=len(tr), validation_samples=len(val))
    step = 0
    for epoch in range(config.epochs):
        tic = time.perf_counter()
        use_nll = epoch >= config.mse_epochs
        model.train()
        perm = torch.from_numpy(rng.permutation(tr)).to(dev)
        total, count = 0.0, 0
        for start in range(0, len(perm), config.batch_size):
            idx = perm[start : start + config.batch_size]
            xb, yb = X[idx], Y[idx]
            if config.random_yaw:  # the "random perturbation": same yaw for inputs and target
                span = math.radians(config.yaw_range_deg)
                yaw = (torch.rand(len(idx), device=dev) * 2 - 1) * span
                xb = torch.cat([_rotate_z(xb[..., :3], yaw), _rotate_z(xb[..., 3:], yaw)], -1)
                yb = _rotate_z(yb, yaw)
            t_hat, c = model(xb)
            loss = gaussian_nll(yb, t_hat, c) if use_nll else mse_loss(yb, t_hat)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 5.0)
            opt.step()
            step += 1
            total += float(loss.detach()) * len(idx)
            count += len(idx)
        model.eval()
        with torch.no_grad():
            t_hat, c = model(X[val])
            v_loss = gaussian_nll(Y[val], t_hat, c) if use_nll else mse_loss(Y[val], t_hat)
        report = EpochReport(
            epoch + 1,
            "nll" if use_nll else "mse",
            total / max(count, 1),
            float(v_loss),
            time.perf_counter() - tic,
        )
        result.epochs.append(report)
        save_checkpoint(
            out_dir,
            model,
            opt,
            {
                "train_config": asdict(config),
                "epoch": epoch + 1,
                "step": step,
                "history": [asdict(e) for e in result.epochs],
                "data": {**(data_summary or {}), "samples": len(tr), "validation": len(val)},
            },
        )
        if progress is not None:
            progress(report)
    return result
