"""Kabsch and Umeyama alignment, numpy and torch, and trajectory alignment."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.geometry import (
    GeometryError,
    align_trajectories,
    is_rotation,
    kabsch,
    rotation_angle,
    se3,
    so3_exp,
    transform_points,
    umeyama,
)


def random_rotation(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    shape = (3,) if n is None else (n, 3)
    w = rng.normal(size=shape)
    w *= rng.uniform(0, np.pi, (*shape[:-1], 1)) / np.linalg.norm(w, axis=-1, keepdims=True)
    return so3_exp(w)


def apply(R: np.ndarray, t: np.ndarray, p: np.ndarray) -> np.ndarray:
    return p @ np.swapaxes(R, -1, -2) + t[..., None, :]


def cost(R: np.ndarray, t: np.ndarray, src: np.ndarray, dst: np.ndarray) -> float:
    return float(np.sum((src @ R.T + t - dst) ** 2))


def test_recovers_known_transform_from_noise_free_points() -> None:
    rng = np.random.default_rng(40)
    R, t = random_rotation(rng), rng.normal(size=3)
    src = rng.normal(scale=5.0, size=(40, 3))
    R_est, t_est = kabsch(src, apply(R, t, src))
    np.testing.assert_allclose(R_est, R, atol=1e-12)
    np.testing.assert_allclose(t_est, t, atol=1e-12)


def test_recovers_transform_from_noisy_points_within_noise_level() -> None:
    rng = np.random.default_rng(41)
    R, t = random_rotation(rng), np.array([2.0, -1.0, 0.5])
    src = rng.uniform(-20, 20, size=(2000, 3))
    dst = apply(R, t, src) + rng.normal(scale=0.01, size=src.shape)
    R_est, t_est = kabsch(src, dst)
    assert is_rotation(R_est, atol=1e-12)
    assert rotation_angle(R_est.T @ R) < 1e-4
    assert np.linalg.norm(t_est - t) < 2e-3


def test_batched_over_leading_dimension() -> None:
    rng = np.random.default_rng(42)
    R, t = random_rotation(rng, 8), rng.normal(size=(8, 3))
    src = rng.normal(size=(8, 30, 3))
    R_est, t_est = kabsch(src, apply(R, t, src))
    assert R_est.shape == (8, 3, 3)
    assert t_est.shape == (8, 3)
    np.testing.assert_allclose(R_est, R, atol=1e-12)
    np.testing.assert_allclose(t_est, t, atol=1e-12)


def test_one_point_set_against_a_batch_of_weightings() -> None:
    rng = np.random.default_rng(54)
    R, t = random_rotation(rng), rng.normal(size=3)
    src = rng.normal(size=(20, 3))
    w = rng.uniform(0.1, 1.0, size=(5, 20))
    R_est, t_est = kabsch(src, apply(R, t, src), w)
    assert R_est.shape == (5, 3, 3)
    np.testing.assert_allclose(R_est, np.broadcast_to(R, (5, 3, 3)), atol=1e-12)
    np.testing.assert_allclose(t_est, np.broadcast_to(t, (5, 3)), atol=1e-12)
    w[2] = 0.0
    with pytest.raises(GeometryError, match="sum to zero"):
        kabsch(src, apply(R, t, src), w)


def test_zero_weight_outliers_are_ignored() -> None:
    rng = np.random.default_rng(43)
    R, t = random_rotation(rng), rng.normal(size=3)
    src = rng.normal(scale=3.0, size=(50, 3))
    dst = apply(R, t, src)
    dst[:10] += rng.normal(scale=50.0, size=(10, 3))  # gross outliers
    w = np.ones(50)
    w[:10] = 0.0
    R_est, t_est = kabsch(src, dst, w)
    np.testing.assert_allclose(R_est, R, atol=1e-12)
    np.testing.assert_allclose(t_est, t, atol=1e-12)
    R_bad, _ = kabsch(src, dst)
    assert rotation_angle(R_bad.T @ R) > 1e-2  # the outliers do matter without weights


def test_weighted_centroid_divides_by_the_weight_sum() -> None:
    rng = np.random.default_rng(44)
    R, t = random_rotation(rng), np.array([10.0, 20.0, 30.0])
    src = rng.normal(size=(20, 3))
    dst = apply(R, t, src)
    for scale in (0.3, 1e-3, 1e3):
        R_est, t_est = kabsch(src, dst, np.full(20, scale))
        np.testing.assert_allclose(t_est, t, atol=1e-10)
        np.testing.assert_allclose(R_est, R, atol=1e-12)


def test_weights_minimise_the_weighted_cost() -> None:
    rng = np.random.default_rng(45)
    src = rng.normal(size=(30, 3))
    dst = apply(random_rotation(rng), rng.normal(size=3), src) + rng.normal(size=(30, 3))
    w = rng.uniform(0.1, 3.0, 30)
    R, t = kabsch(src, dst, w)
    R_ref, _ = kabsch(src, dst, w * 7.0)  # only relative weights matter
    np.testing.assert_allclose(R, R_ref, atol=1e-12)

    def wcost(Rm: np.ndarray, tv: np.ndarray) -> float:
        return float(np.sum(w * np.sum((src @ Rm.T + tv - dst) ** 2, axis=1)))

    best = wcost(R, t)
    for _ in range(200):
        dR = so3_exp(rng.normal(scale=1e-3, size=3))
        assert wcost(dR @ R, t + rng.normal(scale=1e-3, size=3)) >= best


def test_mirrored_points_give_the_best_proper_rotation_not_a_reflection() -> None:
    rng = np.random.default_rng(46)
    raw = rng.normal(size=(100, 3))
    raw -= raw.mean(axis=0)
    white = raw @ np.linalg.inv(np.linalg.cholesky(raw.T @ raw)).T  # white.T @ white = I
    src = white * np.array([3.0, 2.0, 0.5])  # principal axes x, y, z; z has the least spread
    dst = src * np.array([1.0, 1.0, -1.0])  # a mirror image: the best orthogonal map is det -1
    H = src.T @ dst
    U, _, Vt = np.linalg.svd(H)
    assert np.linalg.det(Vt.T @ U.T) < 0  # the naive SVD answer is a reflection
    R, t = kabsch(src, dst)
    assert is_rotation(R, atol=1e-12)
    # Flipping the smallest-singular-value direction keeps x and y: R is the identity.
    np.testing.assert_allclose(R, np.eye(3), atol=1e-9)
    np.testing.assert_allclose(t, 0.0, atol=1e-12)
    best = cost(R, t, src, dst)
    for _ in range(500):
        other = random_rotation(rng)
        assert cost(other, t, src, dst) >= best
        assert cost(so3_exp(rng.normal(scale=1e-3, size=3)) @ R, t, src, dst) >= best


def test_planar_points_still_yield_the_true_rotation() -> None:
    rng = np.random.default_rng(47)
    src = np.concatenate([rng.normal(size=(25, 2)), np.zeros((25, 1))], axis=1)
    for _ in range(20):
        R, t = random_rotation(rng), rng.normal(size=3)
        R_est, t_est = kabsch(src, apply(R, t, src))
        assert np.linalg.det(R_est) > 0
        np.testing.assert_allclose(R_est, R, atol=1e-10)
        np.testing.assert_allclose(t_est, t, atol=1e-10)


def test_invalid_inputs_raise_clear_errors() -> None:
    pts = np.zeros((5, 3)) + np.arange(5)[:, None] * np.array([1.0, 2.0, 0.5])
    with pytest.raises(GeometryError, match="sum to zero"):
        kabsch(pts, pts, np.zeros(5))
    with pytest.raises(GeometryError, match="non-negative"):
        kabsch(pts, pts, -np.ones(5))
    bad = pts.copy()
    bad[2, 1] = np.nan
    with pytest.raises(GeometryError, match="non-finite"):
        kabsch(pts, bad)
    with pytest.raises(GeometryError, match="non-finite"):
        kabsch(pts, pts, np.array([1.0, np.inf, 1.0, 1.0, 1.0]))
    with pytest.raises(GeometryError, match="shapes differ"):
        kabsch(pts, pts[:4])
    with pytest.raises(GeometryError, match=r"\(\.\.\., 3\)"):
        kabsch(np.zeros((5, 2)), np.zeros((5, 2)))
    with pytest.raises(GeometryError, match="weights shape"):
        kabsch(pts, pts, np.ones(4))
    with pytest.raises(GeometryError, match="no points"):
        kabsch(np.zeros((0, 3)), np.zeros((0, 3)))
    with pytest.raises(GeometryError, match="coincide"):
        umeyama(np.ones((4, 3)), np.zeros((4, 3)))


def test_umeyama_recovers_scale_rotation_and_translation() -> None:
    rng = np.random.default_rng(48)
    R, t = random_rotation(rng), rng.normal(size=3)
    src = rng.normal(size=(60, 3))
    dst = 2.5 * src @ R.T + t
    s, R_est, t_est = umeyama(src, dst)
    assert np.isclose(s, 2.5, atol=1e-12)
    np.testing.assert_allclose(R_est, R, atol=1e-12)
    np.testing.assert_allclose(t_est, t, atol=1e-12)
    s1, R1, _ = umeyama(src, dst, with_scale=False)
    assert s1 == 1.0
    np.testing.assert_allclose(R1, R, atol=1e-12)


def test_umeyama_is_reflection_safe() -> None:
    rng = np.random.default_rng(49)
    src = rng.normal(size=(80, 3)) * np.array([3.0, 2.0, 0.5])
    s, R, _ = umeyama(src, 2.0 * src * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(R) > 0
    assert s > 0


def test_align_trajectories_maps_estimate_onto_ground_truth() -> None:
    rng = np.random.default_rng(50)
    gt = np.cumsum(rng.normal(size=(100, 3)), axis=0)
    T_est_gt = se3(random_rotation(rng), [5.0, -3.0, 1.0])
    est = transform_points(T_est_gt, gt)
    T = align_trajectories(est, gt)
    np.testing.assert_allclose(transform_points(T, est), gt, atol=1e-10)
    np.testing.assert_allclose(T @ T_est_gt, np.eye(4), atol=1e-12)
    T_s = align_trajectories(0.5 * est, gt, with_scale=True)
    np.testing.assert_allclose(transform_points(T_s, 0.5 * est), gt, atol=1e-10)


# ---- torch: the same function, differentiable ----


def test_torch_and_numpy_give_the_same_result() -> None:
    rng = np.random.default_rng(51)
    R, t = random_rotation(rng, 4), rng.normal(size=(4, 3))
    src = rng.normal(size=(4, 64, 3))
    dst = apply(R, t, src) + rng.normal(scale=0.05, size=src.shape)
    w = rng.uniform(0, 1, size=(4, 64))
    R_np, t_np = kabsch(src, dst, w)
    R_th, t_th = kabsch(torch.from_numpy(src), torch.from_numpy(dst), torch.from_numpy(w))
    assert isinstance(R_th, torch.Tensor)
    assert R_th.dtype == torch.float64
    np.testing.assert_allclose(R_th.numpy(), R_np, atol=1e-12)
    np.testing.assert_allclose(t_th.numpy(), t_np, atol=1e-12)
    src32 = torch.from_numpy(src).float()
    R32, _ = kabsch(src32, torch.from_numpy(dst).float())
    assert R32.dtype == torch.float32
    R_ref, _ = kabsch(src, dst)
    np.testing.assert_allclose(R32.numpy(), R_ref, atol=1e-5)


def test_torch_reflection_case_returns_a_proper_rotation() -> None:
    rng = np.random.default_rng(52)
    src = rng.normal(size=(100, 3)) * np.array([3.0, 2.0, 0.5])
    dst = src * np.array([1.0, 1.0, -1.0])
    R, _ = kabsch(torch.from_numpy(src), torch.from_numpy(dst))
    assert float(torch.linalg.det(R)) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(R.numpy(), kabsch(src, dst)[0], atol=1e-12)


def test_torch_gradients_are_finite_and_match_finite_differences() -> None:
    rng = np.random.default_rng(53)
    R, t = random_rotation(rng), rng.normal(size=3)
    src = torch.tensor(rng.normal(size=(12, 3)), requires_grad=True)
    dst = torch.tensor(apply(R, t, src.detach().numpy()) + rng.normal(scale=0.1, size=(12, 3)))
    w = torch.tensor(rng.uniform(0.5, 1.5, 12), requires_grad=True)

    def f(s: torch.Tensor, wt: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return kabsch(s, dst, wt)

    R_est, t_est = f(src, w)
    (R_est.sum() + t_est.square().sum()).backward()
    assert src.grad is not None
    assert torch.isfinite(src.grad).all()
    assert w.grad is not None
    assert torch.isfinite(w.grad).all()
    assert float(src.grad.abs().max()) > 0
    assert torch.autograd.gradcheck(f, (src, w), eps=1e-6, atol=1e-6)


def test_torch_mixed_numpy_weights_follow_the_tensor() -> None:
    src = torch.randn(10, 3, dtype=torch.float64)
    R, t = kabsch(src, src + 1.0, np.ones(10))
    assert isinstance(t, torch.Tensor)
    np.testing.assert_allclose(t.numpy(), [1.0, 1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(R.numpy(), np.eye(3), atol=1e-12)


DEGENERATE = {
    "zero weights": ([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 1.0, 1.0]], 0.0),
    "one point": ([[3.0, 1.0, 0.0]], 1.0),
    "two points": ([[3.0, 1.0, 0.0], [0.0, 2.0, 1.0]], 1.0),
    "coincident": ([[3.0, 1.0, 0.0]] * 5, 1.0),
    "collinear": ([[0.0, 0.0, 0.0], [1.0, 1.0, 0.0], [2.0, 2.0, 0.0], [4.0, 4.0, 0.0]], 1.0),
}


@pytest.mark.parametrize("case", sorted(DEGENERATE))
def test_torch_degenerate_frame_gets_the_identity_with_finite_zero_gradients(case: str) -> None:
    points, weight = DEGENERATE[case]
    src = torch.tensor([points], dtype=torch.float64, requires_grad=True)
    dst = (src.detach() * 2.0 + 1.0).requires_grad_(True)
    w = torch.full(src.shape[:-1], weight, dtype=torch.float64, requires_grad=True)
    R, t = kabsch(src, dst, w)
    assert torch.equal(R[0], torch.eye(3, dtype=torch.float64))
    assert torch.equal(t[0], torch.zeros(3, dtype=torch.float64))
    (R.sum() + t.sum()).backward()
    for x in (src, dst, w):
        assert x.grad is not None
        assert torch.all(x.grad == 0)


def test_torch_degenerate_frame_leaves_the_rest_of_the_batch_exact() -> None:
    rng = np.random.default_rng(11)
    R_true, t_true = random_rotation(rng), rng.normal(size=3)
    good = rng.normal(size=(8, 3))
    src = torch.tensor(np.stack([good, np.zeros((8, 3))]), requires_grad=True)
    dst = torch.tensor(np.stack([apply(R_true, t_true, good), np.ones((8, 3))]))
    w = torch.tensor(np.stack([rng.uniform(0.5, 1.5, 8), np.zeros(8)]))
    R, t = kabsch(src, dst, w)
    R_alone, t_alone = kabsch(src[:1], dst[:1], w[:1])
    assert torch.equal(R[0], R_alone[0])
    assert torch.equal(t[0], t_alone[0])
    np.testing.assert_allclose(R[0].detach().numpy(), R_true, atol=1e-10)
    assert torch.equal(R[1].detach(), torch.eye(3, dtype=torch.float64))
    (R.sum() + t.sum()).backward()
    assert src.grad is not None
    assert torch.isfinite(src.grad).all()
    assert torch.all(src.grad[1] == 0)


def test_numpy_collinear_points_still_give_a_cost_minimising_rotation() -> None:
    src = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    dst = src[:, [1, 0, 2]]  # the line turned onto the y axis
    R, t = kabsch(src, dst)
    assert cost(R, t, src, dst) == pytest.approx(0.0, abs=1e-20)
    assert is_rotation(R)


def test_torch_shape_errors_are_geometry_errors() -> None:
    with pytest.raises(GeometryError, match="shapes differ"):
        kabsch(torch.zeros(5, 3), torch.zeros(4, 3))


def test_numpy_use_does_not_import_torch() -> None:
    code = (
        "import sys, numpy as np\n"
        "from shared.geometry import kabsch\n"
        "kabsch(np.eye(3), np.eye(3))\n"
        "print('torch' in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.floats(-1, 1), min_size=4, max_size=4).filter(
        lambda q: float(np.linalg.norm(q)) > 1e-2
    ),
    st.lists(st.floats(-100, 100), min_size=3, max_size=3),
    st.integers(0, 2**32 - 1),
)
def test_property_kabsch_inverts_any_rigid_motion(
    q: list[float], t: list[float], seed: int
) -> None:
    from shared.geometry import quat_to_rot

    R = quat_to_rot(q)
    src = np.random.default_rng(seed).normal(scale=4.0, size=(10, 3))
    R_est, t_est = kabsch(src, src @ R.T + np.asarray(t))
    np.testing.assert_allclose(R_est, R, atol=1e-9)
    np.testing.assert_allclose(t_est, t, atol=1e-8)
