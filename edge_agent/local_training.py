"""Local fine-tuning of the vehicle's model in federated rounds: the loop and the L_self objective.

:func:`train_locally` trains a *copy* of the running network (rebuilt from its config, weights
cloned), so inference keeps using the live model untouched. The loss is RaFlow's radar-only
self-supervised L_self (:mod:`radarflow.losses`, the very loss the trainer uses), which needs no
label: two consecutive radar frames, their radial velocities and the frame interval. Adam runs
``steps`` steps on batches of ``batch_pairs`` pairs drawn from a seeded shuffle, on the CPU, with
torch limited to ``threads`` intra-op threads meanwhile. :mod:`edge_agent.local_visc` trains with
the full VISC objective on the vehicle's label shards through the same loop (:func:`fit`).

With ``proximal_mu`` > 0 (FedProx) each step's loss also carries ``mu/2 ||w - w_base||^2`` over
the network's parameters, ``w_base`` the running model's, which holds the update near the base.

``loss_before`` / ``loss_after`` are the mean loss (without the proximal term) over the training
pairs, one pair at a time (so the figure does not depend on how pairs were batched), before and
after training.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor

from edge_agent.errors import LocalTrainingError, StoppedError, TooFewLocalPairsError
from edge_agent.radar_frames import RadarPair
from radarflow.losses import SelfSupervisedConfig, SelfSupervisedLoss
from radarflow.model import ModelInputError, RadarFlowNet, build_model
from shared.federated import LabelQuality, ShardUse


@dataclass(frozen=True)
class TrainingPlan:
    """How to train: a round's local steps, learning rate, batch, minimum pairs and FedProx mu."""

    steps: int
    learning_rate: float
    batch_pairs: int
    min_pairs: int = 1
    seed: int = 0
    threads: int = 1
    proximal_mu: float = 0.0

    def __post_init__(self) -> None:
        if self.steps < 1 or self.batch_pairs < 1 or self.min_pairs < 1 or self.threads < 1:
            raise LocalTrainingError(
                f"{self!r}: steps, batch_pairs, min_pairs, threads must be >= 1"
            )
        if not 0 < self.learning_rate <= 1:
            raise LocalTrainingError(f"{self!r}: learning_rate must be in (0, 1]")
        if not (math.isfinite(self.proximal_mu) and self.proximal_mu >= 0):
            raise LocalTrainingError(f"{self!r}: proximal_mu must be a finite number >= 0")


@dataclass(frozen=True)
class LocalUpdate:
    """The trained copy's whole state dict and what training did.

    ``objective`` is ``"self"`` (L_self) or ``"visc"``; ``terms`` the mean of each named loss
    term after training (VISC only); ``shards`` the label shards trained on (``sum(pairs) ==
    n_pairs``) and ``quality`` their label-quality figures (VISC only).
    """

    state: dict[str, Tensor]
    n_pairs: int
    steps: int
    loss_before: float
    loss_after: float
    seconds: float
    objective: str = "self"
    terms: Mapping[str, float] = field(default_factory=dict)
    shards: tuple[ShardUse, ...] = ()
    quality: LabelQuality | None = None


@contextmanager
def limited_threads(threads: int) -> Iterator[None]:
    """Run the block with torch's intra-op threads lowered to ``threads`` (never raised).

    torch's thread count is process-wide: inference running meanwhile gets the same bound.
    """
    before = torch.get_num_threads()
    if threads < before:
        torch.set_num_threads(threads)
    try:
        yield
    finally:
        if torch.get_num_threads() != before:
            torch.set_num_threads(before)


def copy_network(network: RadarFlowNet) -> RadarFlowNet:
    """A new network of the same config with cloned weights (reads ``network`` only)."""
    copy = build_model(network.config)
    state = {k: v.detach().clone() for k, v in network.state_dict().items()}
    copy.load_state_dict(state, strict=True)
    return copy


def collate(pairs: Sequence[RadarPair]) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    """``pc1`` (B, N, 5), ``pc2`` (B, M, 5) zero-padded, their masks, and ``dt`` (B,) seconds."""
    n = max(len(p.pc1) for p in pairs)
    m = max(len(p.pc2) for p in pairs)
    pc1 = torch.zeros(len(pairs), n, 5)
    pc2 = torch.zeros(len(pairs), m, 5)
    mask1 = torch.zeros(len(pairs), n, dtype=torch.bool)
    mask2 = torch.zeros(len(pairs), m, dtype=torch.bool)
    for i, p in enumerate(pairs):
        pc1[i, : len(p.pc1)] = torch.from_numpy(p.pc1)
        pc2[i, : len(p.pc2)] = torch.from_numpy(p.pc2)
        mask1[i, : len(p.pc1)] = True
        mask2[i, : len(p.pc2)] = True
    dt = torch.tensor([p.dt_s for p in pairs], dtype=torch.float32)
    return pc1, pc2, mask1, mask2, dt


def pair_loss(
    network: RadarFlowNet, loss: SelfSupervisedLoss, pairs: Sequence[RadarPair]
) -> Tensor:
    """L_self of ``network``'s flow on a batch of pairs (differentiable)."""
    pc1, pc2, mask1, mask2, dt = collate(pairs)
    out = network(pc1, pc2, mask1, mask2, interval=dt)
    result = loss(pc1[..., :3], pc2[..., :3], out.flow, pc1[..., 3], dt, mask1, mask2)
    return result.total


def mean_loss(network: RadarFlowNet, loss: SelfSupervisedLoss, pairs: Sequence[RadarPair]) -> float:
    """The mean L_self over ``pairs``, one pair at a time, without gradients."""
    with torch.no_grad():
        values = [float(pair_loss(network, loss, [p])) for p in pairs]
    return float(np.mean(values)) if values else 0.0


def _batches(n: int, size: int, rng: np.random.Generator) -> Iterator[np.ndarray]:
    """Endless batches of indices in ``range(n)``: a fresh shuffle whenever one runs out."""
    size = min(size, n)
    while True:
        order = rng.permutation(n)
        for start in range(0, n - size + 1, size):
            yield order[start : start + size]


def proximal_term(model: torch.nn.Module, base: Sequence[Tensor], mu: float) -> Tensor:
    """FedProx's ``mu/2 ||w - w_base||^2`` over ``model``'s parameters (differentiable)."""
    total = sum(((p - b) ** 2).sum() for p, b in zip(model.parameters(), base, strict=True))
    return 0.5 * mu * torch.as_tensor(total)


def fit(
    model: torch.nn.Module,
    n_items: int,
    batch_loss: Callable[[list[int]], Tensor],
    plan: TrainingPlan,
    stop: threading.Event | None,
    name: str,
) -> None:
    """``plan.steps`` Adam steps of ``batch_loss`` (of item indices) on ``model``, in place.

    Batches come from a shuffle seeded by ``plan.seed``; with ``plan.proximal_mu`` > 0 the loss
    of each step gets the proximal term towards ``model``'s weights at the start.
    """
    optimizer = torch.optim.Adam(model.parameters(), lr=plan.learning_rate)
    batches = _batches(n_items, plan.batch_pairs, np.random.default_rng(plan.seed))
    mu = plan.proximal_mu
    base = [p.detach().clone() for p in model.parameters()] if mu > 0 else None
    for step in range(plan.steps):
        if stop is not None and stop.is_set():
            raise StoppedError(f"local training stopped at step {step}/{plan.steps}")
        value = batch_loss([int(i) for i in next(batches)])
        if not torch.isfinite(value):
            raise LocalTrainingError(f"{name} went non-finite ({float(value)}) at step {step}")
        if base is not None:
            value = value + proximal_term(model, base, mu)
        optimizer.zero_grad(set_to_none=True)
        value.backward()
        optimizer.step()


def trained_state(model: torch.nn.Module) -> dict[str, Tensor]:
    """``model``'s state dict (detached, contiguous copies), refused if any weight is not finite."""
    state = {k: v.detach().clone().contiguous() for k, v in model.state_dict().items()}
    bad = [k for k, v in state.items() if v.is_floating_point() and not torch.isfinite(v).all()]
    if bad:
        raise LocalTrainingError(f"local training left non-finite weights in {bad[0]}")
    return state


def check_pairs(found: int, plan: TrainingPlan, what: str = "radar frame pairs") -> None:
    """Raise TooFewLocalPairsError when ``found`` is under ``plan.min_pairs``."""
    if found < plan.min_pairs:
        raise TooFewLocalPairsError(
            f"{found} {what} to train on, fewer than the {plan.min_pairs} needed"
        )


def train_locally(
    network: RadarFlowNet,
    pairs: Sequence[RadarPair],
    plan: TrainingPlan,
    *,
    loss_config: SelfSupervisedConfig | None = None,
    stop: threading.Event | None = None,
) -> LocalUpdate:
    """Fine-tune a copy of ``network`` on ``pairs`` with L_self; ``network`` is never modified.

    Raises:
        TooFewLocalPairsError: fewer than ``plan.min_pairs`` pairs.
        LocalTrainingError: the loss or a weight became non-finite.
        StoppedError: ``stop`` was set (checked between steps).
    """
    check_pairs(len(pairs), plan)
    started = time.perf_counter()
    loss = SelfSupervisedLoss(loss_config)
    with limited_threads(plan.threads):
        try:
            state, before, after = _train(network, pairs, plan, loss, stop)
        except (RuntimeError, ValueError, ModelInputError) as err:  # e.g. the rigid fit's eigh
            raise LocalTrainingError(f"local training failed: {err}") from err
    return LocalUpdate(state, len(pairs), plan.steps, before, after, time.perf_counter() - started)


def _train(
    network: RadarFlowNet,
    pairs: Sequence[RadarPair],
    plan: TrainingPlan,
    loss: SelfSupervisedLoss,
    stop: threading.Event | None,
) -> tuple[dict[str, Tensor], float, float]:
    """The trained copy's state dict and the mean L_self before and after."""
    model = copy_network(network)
    model.train()
    before = mean_loss(model, loss, pairs)
    if not math.isfinite(before):
        raise LocalTrainingError(f"L_self of the running model is {before} on these pairs")
    fit(model, len(pairs), lambda idx: pair_loss(model, loss, [pairs[i] for i in idx]), plan,
        stop, "L_self")  # fmt: skip
    state = trained_state(model)
    after = mean_loss(model, loss, pairs)
    if not math.isfinite(after):
        raise LocalTrainingError(f"L_self after local training is {after}")
    return state, before, after
