"""RaFlow's self-supervised losses: known answers, masks, empty selections, finite gradients."""

from __future__ import annotations

import math

import pytest
import torch

from radarflow.losses import (
    LossInputError,
    RadialDisplacementLoss,
    SelfSupervisedConfig,
    SelfSupervisedLoss,
    SmoothKernel,
    SoftChamferLoss,
    SpatialSmoothnessLoss,
)
from tests.radarflow.model.scenes import make_scene, pad


def _finite_grad(x: torch.Tensor) -> bool:
    return x.grad is not None and bool(torch.isfinite(x.grad).all())


def _cluster(n: int = 40, seed: int = 0) -> torch.Tensor:
    """A dense cluster (every point an inlier of the kernel density test)."""
    g = torch.Generator().manual_seed(seed)
    return torch.rand(1, n, 3, generator=g) * 2.0 + torch.tensor([10.0, 0.0, 0.0])


# --- soft Chamfer ---------------------------------------------------------------------------


def test_soft_chamfer_is_zero_at_the_true_flow_in_any_point_order() -> None:
    scene = make_scene(batch=2)
    flow = scene.flow.clone().requires_grad_(True)
    perm = torch.randperm(scene.pc2.shape[1], generator=torch.Generator().manual_seed(0))
    loss = SoftChamferLoss()(scene.pc1[..., :3], scene.pc2[:, perm, :3], flow)
    assert loss.item() == 0.0
    loss.backward()
    assert _finite_grad(flow)


def test_soft_chamfer_counts_squared_distance_beyond_the_margin() -> None:
    pc1 = _cluster()
    flow = torch.zeros_like(pc1)
    flow[0, 0] = torch.tensor([0.0, 0.0, 5.0])  # lifted well clear of the cluster
    pc2 = pc1.clone()
    pc2[0, 0] = pc1[0, 0] + flow[0, 0]  # ... and the cloud agrees, so both terms vanish
    assert SoftChamferLoss()(pc1, pc2, flow).item() == pytest.approx(0.0, abs=1e-6)
    # Now frame 2 did not move the point: warped point 0 and original point 0 are both orphans.
    loss = SoftChamferLoss()(pc1, pc1.clone(), flow)
    d1 = ((pc1[0, 0] + flow[0, 0] - pc1[0]) ** 2).sum(-1).min()
    d2 = ((pc1[0, 0] - (pc1[0] + flow[0])) ** 2).sum(-1).min()
    expected = (max(d1.item() - 0.01, 0.0) + max(d2.item() - 0.01, 0.0)) / pc1.shape[1]
    assert loss.item() == pytest.approx(expected, rel=1e-5)


def test_soft_chamfer_tolerates_displacements_within_the_margin() -> None:
    pc1 = _cluster()
    flow = torch.full_like(pc1, 0.05)  # |0.05 (1,1,1)|² = 0.0075 < ε = 0.01
    assert SoftChamferLoss()(pc1, pc1 + 0.1, flow).item() == pytest.approx(0.0, abs=1e-7)


def test_soft_chamfer_ignores_isolated_outliers() -> None:
    pc1 = _cluster()
    pc2 = pc1.clone()
    ghost = torch.tensor([[[18.0, 1.0, 1.0]]])  # a multipath ghost 6 m from the cluster
    pc1_out = torch.cat([pc1, ghost], dim=1)
    flow = torch.zeros_like(pc1_out)
    assert SoftChamferLoss()(pc1_out, pc2, flow).item() == 0.0
    # With the density test off (ζ = 0) the ghost counts: (d² - ε) / N with d >= 6 m.
    strict = SoftChamferLoss(SelfSupervisedConfig(inlier_density=0.0))
    assert strict(pc1_out, pc2, flow).item() > (36.0 - 0.01) / pc1_out.shape[1]


def test_soft_chamfer_ignores_padding_and_is_zero_for_empty_clouds() -> None:
    scene = make_scene(batch=2, seed=3)
    noisy = scene.flow + 0.3 * torch.randn_like(scene.flow)
    xyz1, xyz2 = scene.pc1[..., :3], scene.pc2[..., :3]
    ref = SoftChamferLoss()(xyz1, xyz2, noisy)
    n, m = xyz1.shape[1], xyz2.shape[1]
    m1 = pad(torch.ones(2, n, dtype=torch.bool), n + 6, value=False)
    m2 = pad(torch.ones(2, m, dtype=torch.bool), m + 4, value=False)
    got = SoftChamferLoss()(pad(xyz1, n + 6, 1.0), pad(xyz2, m + 4, 1.0), pad(noisy, n + 6), m1, m2)
    assert got.item() == pytest.approx(ref.item(), rel=1e-5)
    flow = noisy.clone().requires_grad_(True)
    empty = SoftChamferLoss()(xyz1, xyz2, flow, torch.zeros_like(m1[:, :n]), None)
    empty.backward()
    assert torch.isfinite(empty)
    assert _finite_grad(flow)


# --- spatial smoothness ---------------------------------------------------------------------


@pytest.mark.parametrize("kernel", ["raflow", "gaussian"])
def test_smoothness_is_zero_for_a_uniform_flow(kernel: SmoothKernel) -> None:
    scene = make_scene(batch=2)
    flow = torch.ones_like(scene.flow).requires_grad_(True)
    loss = SpatialSmoothnessLoss(SelfSupervisedConfig(smooth_kernel=kernel))(
        scene.pc1[..., :3], flow
    )
    assert loss.item() == pytest.approx(0.0, abs=1e-5)
    loss.backward()
    assert _finite_grad(flow)


@pytest.mark.parametrize("kernel", ["raflow", "gaussian"])
def test_smoothness_of_two_points_is_their_flow_difference(kernel: SmoothKernel) -> None:
    # Two points are each other's only neighbour: equal weights, so the loss is |f0 - f1|.
    pc = torch.tensor([[[10.0, 0.0, 0.0], [10.5, 0.0, 0.0]]])
    flow = torch.tensor([[[0.0, 0.0, 0.0], [0.3, 0.4, 0.0]]])
    loss = SpatialSmoothnessLoss(SelfSupervisedConfig(smooth_kernel=kernel))(pc, flow)
    assert loss.item() == pytest.approx(0.5, rel=1e-5)


def test_smoothness_weights_near_pairs_more_than_far_ones() -> None:
    # Points 0-1 are close, 2 is far: a flow jump between the close pair costs more.
    pc = torch.tensor([[[10.0, 0.0, 0.0], [10.2, 0.0, 0.0], [12.0, 0.0, 0.0]]])
    jump_near = torch.tensor([[[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    jump_far = torch.tensor([[[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]])
    kernels: tuple[SmoothKernel, ...] = ("raflow", "gaussian")
    for kernel in kernels:
        loss = SpatialSmoothnessLoss(
            SelfSupervisedConfig(smooth_kernel=kernel, smooth_neighbours=2)
        )
        assert loss(pc, jump_near).item() > loss(pc, jump_far).item()


def test_smoothness_ignores_padding_and_is_zero_without_pairs() -> None:
    scene = make_scene(batch=2, seed=5)
    xyz, flow = scene.pc1[..., :3], scene.flow
    ref = SpatialSmoothnessLoss()(xyz, flow)
    n = xyz.shape[1]
    mask = pad(torch.ones(2, n, dtype=torch.bool), n + 5, value=False)
    got = SpatialSmoothnessLoss()(pad(xyz, n + 5, 10.0), pad(flow, n + 5, 9.0), mask)
    assert got.item() == pytest.approx(ref.item(), rel=1e-5)
    single = torch.zeros(2, n, dtype=torch.bool)
    single[:, 0] = True  # one real point per frame: no pairs at all
    f = flow.clone().requires_grad_(True)
    loss = SpatialSmoothnessLoss()(xyz, f, single)
    loss.backward()
    assert loss.item() == 0.0
    assert _finite_grad(f)


# --- radial displacement --------------------------------------------------------------------


def test_radial_displacement_is_zero_at_the_truth_and_blind_to_tangential_motion() -> None:
    scene = make_scene(batch=2)
    xyz = scene.pc1[..., :3]
    flow = scene.flow.clone().requires_grad_(True)
    loss = RadialDisplacementLoss()(xyz, flow, scene.pc1[..., 3], scene.dt)
    assert loss.item() == pytest.approx(0.0, abs=1e-5)
    loss.backward()
    assert _finite_grad(flow)
    tangential = torch.cross(xyz, torch.tensor([0.0, 0.0, 1.0]).expand_as(xyz), dim=-1)
    moved = scene.flow + 0.01 * tangential
    assert RadialDisplacementLoss()(xyz, moved, scene.pc1[..., 3], scene.dt).item() < 1e-5


def test_radial_displacement_is_the_mean_absolute_radial_error() -> None:
    xyz = torch.tensor([[[10.0, 0.0, 0.0], [0.0, 20.0, 0.0], [3.0, 4.0, 0.0]]])
    flow = torch.tensor([[[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, 0.0]]])
    v_r = torch.tensor([[5.0, 0.0, 2.0]])  # m/s, + = receding
    dt = torch.tensor([0.1])
    # radial flow (1, -1, 0) against v_r dt (0.5, 0, 0.2): errors 0.5, 1.0, 0.2
    loss = RadialDisplacementLoss()(xyz, flow, v_r, dt)
    assert loss.item() == pytest.approx((0.5 + 1.0 + 0.2) / 3, rel=1e-6)
    mask = torch.tensor([[True, False, True]])
    assert RadialDisplacementLoss()(xyz, flow, v_r, dt, mask).item() == pytest.approx(0.35)
    assert RadialDisplacementLoss()(xyz, flow, v_r, 0.1, ~mask & mask).item() == 0.0


def test_radial_displacement_uses_each_frames_interval() -> None:
    xyz = torch.tensor([[[10.0, 0.0, 0.0]], [[10.0, 0.0, 0.0]]])
    flow = torch.tensor([[[1.0, 0.0, 0.0]], [[1.0, 0.0, 0.0]]])
    v_r = torch.tensor([[10.0], [5.0]])
    loss = RadialDisplacementLoss()(xyz, flow, v_r, torch.tensor([0.1, 0.2]))
    assert loss.item() == pytest.approx(0.0, abs=1e-6)


def test_radial_displacement_refuses_a_misshaped_velocity() -> None:
    with pytest.raises(LossInputError):
        RadialDisplacementLoss()(torch.ones(1, 4, 3), torch.ones(1, 4, 3), torch.ones(4), 0.1)


# --- L_self ---------------------------------------------------------------------------------


def test_l_self_is_the_weighted_sum_of_its_three_terms() -> None:
    scene = make_scene(batch=2, seed=9)
    args = (scene.pc1[..., :3], scene.pc2[..., :3])
    truth = SelfSupervisedLoss()(*args, scene.flow, scene.pc1[..., 3], scene.dt)
    # At the truth only smoothness remains (the true flow varies: rotation and a moving box).
    assert truth.terms["chamfer"].item() == 0.0
    assert truth.terms["radial"].item() == pytest.approx(0.0, abs=1e-5)
    assert truth.total.item() == pytest.approx(truth.terms["smooth"].item(), abs=1e-5)
    noisy = scene.flow + 0.2 * torch.randn_like(scene.flow)
    config = SelfSupervisedConfig(chamfer_weight=2.0, smooth_weight=0.5, radial_weight=3.0)
    result = SelfSupervisedLoss(config)(*args, noisy, scene.pc1[..., 3], scene.dt)
    t = result.terms
    expected = 2.0 * t["chamfer"] + 0.5 * t["smooth"] + 3.0 * t["radial"]
    assert result.total.item() == pytest.approx(expected.item(), rel=1e-6)
    assert all(math.isfinite(v.item()) and v.item() > 0 for v in t.values())
