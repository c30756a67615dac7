"""The rigid head: weighted Kabsch on masked points recovers known transforms."""

from __future__ import annotations

import math

import pytest
import torch

from radarflow.model import rigid_fit, rigid_flow
from shared.geometry import static_flow
from tests.radarflow.model.scenes import yaw_rotation


def _rotation(axis: tuple[float, float, float], angle: float) -> torch.Tensor:
    a = torch.tensor(axis, dtype=torch.float64)
    a = a / a.norm()
    K = torch.tensor([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return torch.eye(3, dtype=torch.float64) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _is_rotation(R: torch.Tensor) -> bool:
    eye = torch.eye(3, dtype=R.dtype).expand_as(R)
    return bool(
        torch.allclose(R @ R.mT, eye, atol=1e-5)
        and torch.allclose(torch.linalg.det(R), torch.ones(R.shape[0], dtype=R.dtype), atol=1e-5)
    )


def test_recovers_a_known_transform_ignoring_padding_and_zero_weight_outliers() -> None:
    g = torch.Generator().manual_seed(1)
    R = _rotation((0.2, -0.3, 1.0), 0.2)
    t = torch.tensor([1.5, -0.4, 0.2], dtype=torch.float64)
    src = torch.randn(1, 40, 3, generator=g, dtype=torch.float64) * 10
    dst = src @ R.T + t
    weights = torch.rand(1, 40, generator=g, dtype=torch.float64) + 0.1
    dst[:, 30:35] += 5.0  # moving points, weight 0
    weights[:, 30:35] = 0.0
    dst[:, 35:] = 1e3  # padding garbage, masked out (and heavily weighted)
    weights[:, 35:] = 10.0
    mask = torch.ones(1, 40, dtype=torch.bool)
    mask[:, 35:] = False
    R_hat, t_hat = rigid_fit(src, dst, weights, mask)
    assert torch.allclose(R_hat[0], R, atol=1e-10)
    assert torch.allclose(t_hat[0], t, atol=1e-9)


def test_coplanar_points_give_the_rotation_not_its_mirror_image() -> None:
    # Flat scenes (radar's poor elevation resolution): the rotation and its reflection through
    # the plane fit equally well; the reflection fix must pick the proper rotation.
    g = torch.Generator().manual_seed(2)
    xy = torch.randn(1, 30, 2, generator=g, dtype=torch.float64) * 10
    src = torch.cat([xy, torch.zeros(1, 30, 1, dtype=torch.float64)], dim=-1)  # z = 0
    R = _rotation((0.3, 0.1, 1.0), 0.5)
    t = torch.tensor([0.3, 0.2, -0.1], dtype=torch.float64)
    R_hat, t_hat = rigid_fit(src, src @ R.T + t, torch.ones(1, 30, dtype=torch.float64))
    assert _is_rotation(R_hat)
    assert torch.allclose(R_hat[0], R, atol=1e-9)
    assert torch.allclose(t_hat[0], t, atol=1e-9)


def test_a_mirrored_target_gives_the_best_proper_rotation_not_the_mirror() -> None:
    # Points at ±a e_x, ±b e_y, ±c e_z (c smallest) mirrored through z = 0: the best orthogonal
    # map is the mirror itself (det -1); the best rotation keeps x and y and is the identity.
    a, b, c = 5.0, 3.0, 1.0
    axes = torch.tensor([[a, 0, 0], [-a, 0, 0], [0, b, 0], [0, -b, 0], [0, 0, c], [0, 0, -c]])
    src = axes[None].expand(2, 6, 3).contiguous()
    mirror = torch.diag(torch.tensor([1.0, 1.0, -1.0]))
    R_hat, t_hat = rigid_fit(src, src @ mirror, torch.ones(2, 6))
    assert _is_rotation(R_hat)
    assert torch.allclose(R_hat, torch.eye(3).expand(2, 3, 3), atol=1e-6)
    assert torch.allclose(t_hat, torch.zeros(2, 3), atol=1e-6)


def test_a_frame_without_real_points_gets_the_identity_with_finite_gradients() -> None:
    src = torch.randn(2, 10, 3, requires_grad=True)
    dst = (src.detach() + torch.tensor([1.0, 0.0, 0.0])).requires_grad_(True)
    weights = torch.rand(2, 10, requires_grad=True)
    mask = torch.ones(2, 10, dtype=torch.bool)
    mask[1] = False
    R, t = rigid_fit(src, dst, weights, mask)
    assert torch.allclose(R[1], torch.eye(3), atol=1e-6)
    assert torch.allclose(t[1], torch.zeros(3), atol=1e-6)
    assert torch.allclose(t[0], torch.tensor([1.0, 0.0, 0.0]), atol=1e-4)
    (R.sum() + t.sum()).backward()
    for x in (src, dst, weights):
        assert x.grad is not None
        assert torch.isfinite(x.grad).all()
        assert torch.all(x.grad[1] == 0)


@pytest.mark.parametrize(
    "real",
    [
        [[3.0, 1.0, 0.0]],  # a single point
        [[3.0, 1.0, 0.0], [3.0, 1.0, 0.0], [3.0, 1.0, 0.0]],  # coincident points
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0], [4.0, 0.0, 0.0]],  # on one line
    ],
)
def test_frames_that_span_no_plane_get_the_identity_with_finite_gradients(
    real: list[list[float]],
) -> None:
    # Such frames make the SVD gradient NaN; one of them would poison a whole training batch.
    n = len(real)
    base = torch.cat([torch.tensor([real]), torch.full((1, 2, 3), 7.0)], dim=1)  # + 2 padded
    good = torch.randn(1, n + 2, 3, generator=torch.Generator().manual_seed(4)) * 5
    src = torch.cat([base, good]).requires_grad_(True)
    dst = (src.detach() @ yaw_rotation(0.3).T + 1.0).requires_grad_(True)
    mask = torch.ones(2, n + 2, dtype=torch.bool)
    mask[0, n:] = False
    R, t = rigid_fit(src, dst, torch.ones(2, n + 2), mask)
    assert torch.allclose(R[0], torch.eye(3), atol=1e-6)
    assert torch.allclose(R[1], yaw_rotation(0.3), atol=1e-5)
    (R.sum() + t.sum()).backward()
    assert src.grad is not None
    assert dst.grad is not None
    assert torch.isfinite(src.grad).all()
    assert torch.isfinite(dst.grad).all()


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_result_keeps_the_input_dtype(dtype: torch.dtype) -> None:
    src = torch.randn(1, 8, 3, dtype=dtype)
    R, t = rigid_fit(src, src, torch.ones(1, 8, dtype=dtype))
    assert R.dtype == dtype
    assert t.dtype == dtype


def test_rigid_flow_is_the_static_flow_of_shared_geometry() -> None:
    R = yaw_rotation(0.1)
    t = torch.tensor([-1.0, 0.2, 0.0])
    pts = torch.randn(1, 12, 3) * 10
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3], T[:3, 3] = R.double(), t.double()
    expected = torch.from_numpy(static_flow(T.numpy(), pts[0].double().numpy())).float()
    assert torch.allclose(rigid_flow(pts, R[None], t[None])[0], expected, atol=1e-5)
