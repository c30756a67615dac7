"""The shared optimiser step: fresh gradients each step, clipped to the configured norm."""

from __future__ import annotations

import torch

from trainer.training import optimizer_step


def _setup() -> tuple[torch.nn.Linear, torch.optim.SGD]:
    torch.manual_seed(0)
    layer = torch.nn.Linear(3, 1)
    return layer, torch.optim.SGD(layer.parameters(), lr=1.0)


def _loss(layer: torch.nn.Linear) -> torch.Tensor:
    return (layer(torch.full((4, 3), 100.0)) ** 2).sum()


def test_clipped_step_moves_the_parameters_by_at_most_the_clip_norm() -> None:
    layer, opt = _setup()
    before = torch.cat([p.detach().flatten().clone() for p in layer.parameters()])
    optimizer_step(opt, _loss(layer), layer.parameters(), grad_clip=0.5)
    after = torch.cat([p.detach().flatten() for p in layer.parameters()])
    assert torch.linalg.norm(after - before) <= 0.5 + 1e-5


def test_zero_clip_takes_the_full_gradient_step() -> None:
    layer, opt = _setup()
    loss = _loss(layer)
    grads = torch.autograd.grad(loss, list(layer.parameters()))
    pairs = zip(layer.parameters(), grads, strict=True)
    expected = torch.cat([(p - g).detach().flatten() for p, g in pairs])
    optimizer_step(opt, _loss(layer), layer.parameters(), grad_clip=0.0)
    after = torch.cat([p.detach().flatten() for p in layer.parameters()])
    assert torch.allclose(after, expected)


def test_gradients_do_not_accumulate_across_steps() -> None:
    layer, opt = _setup()
    opt.param_groups[0]["lr"] = 0.0
    optimizer_step(opt, _loss(layer), layer.parameters(), grad_clip=0.0)
    first = layer.weight.grad.clone()  # type: ignore[union-attr]
    optimizer_step(opt, _loss(layer), layer.parameters(), grad_clip=0.0)
    assert torch.equal(layer.weight.grad, first)  # type: ignore[arg-type]
