"""L_trans, L_dyn, L_opt and the segmentation loss: known answers, masks, empty selections."""

from __future__ import annotations

import math

import pytest
import torch

from radarflow.losses import (
    DynamicFlowLoss,
    LossInputError,
    OpticalFlowLoss,
    StaticSegmentationLoss,
    TransformLoss,
    project,
)
from tests.radarflow.model.scenes import T_CAM_RADAR, K, make_scene, yaw_rotation


def _finite_grad(x: torch.Tensor) -> bool:
    return x.grad is not None and bool(torch.isfinite(x.grad).all())


# --- L_trans --------------------------------------------------------------------------------


def test_l_trans_is_zero_at_the_true_transform_with_finite_gradients() -> None:
    scene = make_scene(batch=2)
    R = scene.R.clone().requires_grad_(True)
    t = scene.t.clone().requires_grad_(True)
    loss = TransformLoss()(R, t, scene.R, scene.t, scene.pc1[..., :3])
    assert loss.item() == pytest.approx(0.0, abs=1e-6)
    loss.backward()
    assert _finite_grad(R)
    assert _finite_grad(t)


def test_l_trans_of_a_translation_error_is_its_length() -> None:
    scene = make_scene(batch=2)
    err = torch.tensor([0.3, -0.4, 0.0])
    loss = TransformLoss()(scene.R, scene.t + err, scene.R, scene.t, scene.pc1[..., :3])
    assert loss.item() == pytest.approx(0.5, rel=1e-5)


def test_l_trans_follows_equation_6_for_a_rotation_error() -> None:
    pts = torch.tensor([[[10.0, 0.0, 0.0], [0.0, 5.0, 1.0]]])
    R_gt, t_gt = yaw_rotation(0.05)[None], torch.tensor([[-1.0, 0.0, 0.0]])
    R_hat, t_hat = yaw_rotation(0.03)[None], torch.tensor([[-1.0, 0.1, 0.0]])
    A = R_gt[0] @ R_hat[0].T - torch.eye(3)
    expected = torch.stack([(A @ p + t_gt[0] - t_hat[0]).norm() for p in pts[0]]).mean()
    loss = TransformLoss()(R_hat, t_hat, R_gt, t_gt, pts)
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)


def test_l_trans_ignores_padded_points_and_unlabelled_frames() -> None:
    pts = torch.tensor([[[10.0, 0.0, 0.0], [99.0, 99.0, 99.0]], [[1.0, 0.0, 0.0], [2.0, 0.0, 0.0]]])
    eye = torch.eye(3).expand(2, 3, 3)
    t_hat = torch.tensor([[0.0, 0.0, 0.0], [5.0, 0.0, 0.0]])
    R_hat = torch.stack([yaw_rotation(0.1), torch.eye(3)])
    mask = torch.tensor([[True, False], [True, True]])
    only_first = torch.tensor([1.0, 0.0])
    loss = TransformLoss()(R_hat, t_hat, eye, torch.zeros(2, 3), pts, mask, only_first)
    expected = ((eye[0] @ R_hat[0].T - torch.eye(3)) @ pts[0, 0]).norm()
    assert loss.item() == pytest.approx(expected.item(), rel=1e-5)
    none = TransformLoss()(R_hat, t_hat, eye, torch.zeros(2, 3), pts, mask, torch.zeros(2))
    assert none.item() == 0.0


def test_l_trans_refuses_misshaped_transforms() -> None:
    with pytest.raises(LossInputError):
        TransformLoss()(
            torch.eye(3), torch.zeros(3), torch.eye(3), torch.zeros(3), torch.ones(1, 4, 3)
        )


# --- L_dyn ----------------------------------------------------------------------------------


def test_l_dyn_is_the_mean_squared_error_over_selected_points_only() -> None:
    pred = torch.zeros(1, 3, 3, requires_grad=True)
    target = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 2.0, 0.0], [50.0, 50.0, 50.0]]])
    selected = torch.tensor([[True, True, False]])
    loss = DynamicFlowLoss()(pred, target, selected)
    assert loss.item() == pytest.approx((1.0 + 4.0) / 2)
    loss.backward()
    assert _finite_grad(pred)
    assert pred.grad is not None
    assert torch.all(pred.grad[0, 2] == 0)
    weighted = DynamicFlowLoss()(pred, target, selected, torch.tensor([[3.0, 1.0, 1.0]]))
    assert weighted.item() == pytest.approx((3.0 * 1.0 + 1.0 * 4.0) / 4.0)


def test_l_dyn_is_zero_at_the_truth_and_when_nothing_is_selected() -> None:
    scene = make_scene(batch=2)
    assert DynamicFlowLoss()(scene.flow, scene.flow, scene.dynamic).item() == 0.0
    pred = torch.zeros_like(scene.flow, requires_grad=True)
    loss = DynamicFlowLoss()(pred, scene.flow, torch.zeros_like(scene.dynamic))
    loss.backward()
    assert loss.item() == 0.0
    assert _finite_grad(pred)


# --- L_opt ----------------------------------------------------------------------------------


def _optical_targets(xyz: torch.Tensor, flow: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    uv1, ok1 = project(xyz, K[None], T_CAM_RADAR[None], 0.1)
    uv2, ok2 = project(xyz + flow, K[None], T_CAM_RADAR[None], 0.1)
    return uv2 - uv1, ok1 & ok2


def test_projection_puts_a_point_straight_ahead_at_the_principal_point() -> None:
    uv, ahead = project(torch.tensor([[[10.0, 0.0, 0.2]]]), K[None], T_CAM_RADAR[None], 0.1)
    assert torch.allclose(uv, torch.tensor([[[320.0, 240.0]]]))
    assert bool(ahead.all())
    left_up = project(torch.tensor([[[10.0, 1.0, 1.2]]]), K[None], T_CAM_RADAR[None], 0.1)[0]
    assert torch.allclose(left_up, torch.tensor([[[280.0, 200.0]]]))  # u left, v up


def test_l_opt_is_zero_when_the_projected_flow_matches_the_optical_flow() -> None:
    scene = make_scene(batch=2)
    xyz = scene.pc1[..., :3]
    target, ok = _optical_targets(xyz, scene.flow)
    selected = scene.dynamic & ok
    assert bool(selected.any())
    flow = scene.flow.clone().requires_grad_(True)
    loss = OpticalFlowLoss()(flow, xyz, target, selected, K, T_CAM_RADAR)
    assert loss.item() == pytest.approx(0.0, abs=1e-6)
    loss.backward()
    assert _finite_grad(flow)


def test_l_opt_is_the_mean_squared_pixel_error() -> None:
    xyz = torch.tensor([[[10.0, 0.0, 0.2], [20.0, 2.0, 0.2]]])
    flow = torch.tensor([[[0.0, -1.0, 0.0], [0.0, 0.0, 0.0]]])  # point 0 moves 1 m right
    target = torch.zeros(1, 2, 2)
    target[0, 0, 0] = 30.0  # the camera saw 30 px; projection gives 400 * 1 / 10 = 40 px
    pixels = OpticalFlowLoss(normalisation="pixels")
    loss = pixels(flow, xyz, target, torch.tensor([[True, True]]), K, T_CAM_RADAR)
    assert loss.item() == pytest.approx((10.0**2 + 0.0) / 2, rel=1e-5)


def test_metric_l_opt_is_the_pixel_error_carried_to_the_points_depth_in_metres() -> None:
    xyz = torch.tensor([[[10.0, 0.0, 0.2], [20.0, 2.0, 0.2]]])  # camera depths 10 m and 20 m
    flow = torch.zeros(1, 2, 3)
    target = torch.tensor([[[40.0, 0.0], [0.0, 20.0]]])  # 40 px at 10 m, 20 px at 20 m
    selected = torch.tensor([[True, True]])
    metric = OpticalFlowLoss()(flow, xyz, target, selected, K, T_CAM_RADAR)
    # 40 px * 10 m / 400 px = 1 m; 20 px * 20 m / 400 px = 1 m: both points are 1 m off.
    assert metric.item() == pytest.approx(1.0, rel=1e-5)
    focal = OpticalFlowLoss(normalisation="focal")(flow, xyz, target, selected, K, T_CAM_RADAR)
    assert focal.item() == pytest.approx(((40 / 400) ** 2 + (20 / 400) ** 2) / 2, rel=1e-5)


def test_metric_l_opt_gives_a_moving_point_the_same_loss_as_its_3d_flow_error() -> None:
    # a point 12 m ahead whose flow misses the truth by 0.3 m across the ray: L_opt ≈ 0.09 m²,
    # the L_dyn of the same error (first order in the error).
    xyz = torch.tensor([[[12.0, 1.0, 0.5]]])
    true_flow = torch.tensor([[[0.0, 0.5, 0.0]]])
    target, ok = _optical_targets(xyz, true_flow)
    assert bool(ok.all())
    guess = true_flow + torch.tensor([[[0.0, 0.3, 0.0]]])
    loss = OpticalFlowLoss()(guess, xyz, target, ok, K, T_CAM_RADAR)
    assert loss.item() == pytest.approx(0.09, rel=0.1)


def test_l_opt_refuses_an_unknown_normalisation() -> None:
    with pytest.raises(LossInputError, match="normalisation"):
        OpticalFlowLoss(normalisation="inches")  # type: ignore[arg-type]


def test_l_opt_leaves_out_points_behind_the_camera_and_empty_selections() -> None:
    xyz = torch.tensor([[[10.0, 0.0, 0.2], [-5.0, 0.0, 0.2]]])  # second point is behind
    flow = torch.zeros(1, 2, 3, requires_grad=True)
    target = torch.tensor([[[3.0, 4.0], [1000.0, 1000.0]]])
    pixels = OpticalFlowLoss(normalisation="pixels")
    loss = pixels(flow, xyz, target, torch.tensor([[True, True]]), K, T_CAM_RADAR)
    assert loss.item() == pytest.approx(25.0)
    loss.backward()
    assert _finite_grad(flow)
    none = OpticalFlowLoss()(flow, xyz, target, torch.tensor([[False, False]]), K, T_CAM_RADAR)
    assert none.item() == 0.0


def test_l_opt_accepts_per_frame_intrinsics_and_extrinsics() -> None:
    scene = make_scene(batch=2)
    xyz = scene.pc1[..., :3]
    target, ok = _optical_targets(xyz, scene.flow)
    Ks, Ts = K.expand(2, 3, 3), T_CAM_RADAR.expand(2, 4, 4)
    loss = OpticalFlowLoss()(scene.flow, xyz, target, ok, Ks, Ts)
    assert loss.item() == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(LossInputError):
        OpticalFlowLoss()(scene.flow, xyz, target, ok, K[:2], T_CAM_RADAR)


# --- segmentation ---------------------------------------------------------------------------


def test_segmentation_loss_is_log_2_for_an_undecided_score_whatever_the_class_ratio() -> None:
    dynamic = torch.zeros(1, 100, dtype=torch.bool)
    dynamic[0, :3] = True
    loss = StaticSegmentationLoss()(torch.zeros(1, 100), dynamic)
    assert loss.item() == pytest.approx(math.log(2.0), rel=1e-6)


def test_segmentation_loss_balances_the_two_classes() -> None:
    # 97 static points scored right, 3 dynamic points scored wrong: the dynamic class counts half.
    dynamic = torch.zeros(1, 100, dtype=torch.bool)
    dynamic[0, :3] = True
    logits = torch.full((1, 100), 4.0)  # everything "static"
    loss = StaticSegmentationLoss()(logits, dynamic)
    bce_right, bce_wrong = math.log1p(math.exp(-4.0)), math.log1p(math.exp(4.0))
    assert loss.item() == pytest.approx((bce_right + bce_wrong) / 2, rel=1e-5)


def test_segmentation_loss_is_near_zero_when_confidently_right() -> None:
    dynamic = torch.tensor([[True, False, False, True]])
    logits = torch.tensor([[-20.0, 20.0, 20.0, -20.0]])
    assert StaticSegmentationLoss()(logits, dynamic).item() < 1e-6


def test_segmentation_loss_handles_a_missing_class_and_an_empty_mask() -> None:
    logits = torch.tensor([[1.0, -1.0]], requires_grad=True)
    only_static = StaticSegmentationLoss()(logits, torch.tensor([[False, False]]))
    expected = (math.log1p(math.exp(-1.0)) + math.log1p(math.exp(1.0))) / 2
    assert only_static.item() == pytest.approx(expected, rel=1e-6)
    empty = StaticSegmentationLoss()(
        logits, torch.tensor([[True, False]]), torch.zeros(1, 2).bool()
    )
    empty.backward()
    assert empty.item() == 0.0
    assert _finite_grad(logits)


def test_segmentation_loss_ignores_padded_points() -> None:
    logits = torch.tensor([[2.0, -1.0, 50.0]])
    dynamic = torch.tensor([[False, True, True]])
    mask = torch.tensor([[True, True, False]])
    ref = StaticSegmentationLoss()(logits[:, :2], dynamic[:, :2])
    assert StaticSegmentationLoss()(logits, dynamic, mask).item() == pytest.approx(ref.item())
