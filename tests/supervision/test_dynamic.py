"""The per-point 3D-flow solver and the cluster step, on synthetic cases with known answers."""

from __future__ import annotations

import numpy as np

from shared.geometry import se3, so3_exp
from supervision.dynamic import (
    PairGeometry,
    cluster_robust,
    doppler_cluster_solve,
    flow_from_displacement,
    predicted_pixels,
    radial_displacement,
    solve_displacement,
    with_own_radial,
)

# radar x forward, y left, z up; camera optical z forward, x right, y down
R_BODY_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])


def _geometry() -> PairGeometry:
    T_w_r1 = se3(np.eye(3), np.zeros(3))
    T_w_r2 = se3(so3_exp(np.array([0.0, 0.0, 0.02])), np.array([1.0, 0.05, 0.0]))
    T_w_c1 = se3(R_BODY_OPTICAL, np.array([-0.4, 0.0, 0.3]))
    T_w_c2 = T_w_r2 @ se3(R_BODY_OPTICAL, np.array([-0.4, 0.0, 0.3]))
    T_w_c1 = T_w_r1 @ T_w_c1
    # images 5 ms after the first radar frame and 5 ms before the second
    return PairGeometry(
        T_w_r1, T_w_r2, T_w_c1, T_w_c2, K, 0, 100_000_000, 5_000_000, 95_000_000,
        np.array([10.0, 0.5, 0.0]),
    )  # fmt: skip


def test_solver_recovers_a_known_displacement_from_exact_flow_vr_and_range() -> None:
    g = _geometry()
    rng = np.random.default_rng(0)
    xyz = np.column_stack([rng.uniform(8, 30, 20), rng.uniform(-6, 6, 20), rng.uniform(-1, 2, 20)])
    D_true = rng.normal(0, 0.8, (20, 3))  # world displacement over the pair
    uv1, uv2 = predicted_pixels(g, xyz, D_true)
    u_hat = xyz / np.linalg.norm(xyz, axis=1)[:, None]
    v_point = (g.T_w_r1[:3, :3].T @ D_true.T).T / g.dt  # radar-frame-1 velocity
    v_r = np.einsum("ni,ni->n", u_hat, v_point - g.v_radar)
    D, sigma = solve_displacement(g, xyz, v_r, uv2 - uv1, 1.0, 0.1)
    np.testing.assert_allclose(D, D_true, atol=1e-3)
    assert np.all(sigma < 0.5)
    flow = flow_from_displacement(g, xyz, D)
    true_flow = flow_from_displacement(g, xyz, D_true)
    np.testing.assert_allclose(flow, true_flow, atol=1e-3)


def test_static_point_gets_zero_displacement_and_rigid_flow() -> None:
    g = _geometry()
    xyz = np.array([[15.0, 2.0, 0.5], [20.0, -3.0, 1.0]])
    uv1, uv2 = predicted_pixels(g, xyz, np.zeros((2, 3)))
    u_hat = xyz / np.linalg.norm(xyz, axis=1)[:, None]
    v_r = -(u_hat @ g.v_radar)
    D, _ = solve_displacement(g, xyz, v_r, uv2 - uv1, 1.0, 0.1)
    np.testing.assert_allclose(D, 0.0, atol=1e-4)


def test_cluster_step_replaces_a_stray_point_with_the_cluster_median() -> None:
    D = np.array([[1.0, 0, 0], [1.02, 0, 0], [0.98, 0, 0], [0.0, 0, 0], [np.nan] * 3, [5.0, 0, 0]])
    labels = np.array([0, 0, 0, 0, 0, 1])
    out, own = cluster_robust(D, labels, 0.3)
    np.testing.assert_allclose(out[3], [1.0, 0, 0], atol=0.02)
    np.testing.assert_allclose(out[4], [1.0, 0, 0], atol=0.02)
    assert own.tolist() == [True, True, True, False, False, True]
    np.testing.assert_allclose(out[5], [5.0, 0, 0])  # a lone point keeps its own


def test_radial_only_displacement_is_the_line_of_sight_part_of_the_motion() -> None:
    g = _geometry()
    xyz = np.array([[20.0, 0.0, 0.0]])  # straight ahead of radar frame 1 (= world axes)
    D_true = np.array([[1.5, 0.7, 0.0]])  # receding 1.5 m, 0.7 m sideways (unseen by v_r)
    v_r = (D_true[0, 0] / g.dt) - g.v_radar[0]
    D = radial_displacement(g, xyz, np.array([v_r]))
    np.testing.assert_allclose(D, [[1.5, 0.0, 0.0]], atol=1e-9)


def test_own_radial_keeps_the_cross_motion_and_takes_the_line_of_sight_from_v_r() -> None:
    g = _geometry()
    xyz = np.array([[20.0, 0.0, 0.0]])
    v_r = 1.0 / g.dt - g.v_radar[0]  # receding 1 m over the pair
    D = with_own_radial(g, xyz, np.array([v_r]), np.array([[3.0, 0.5, 0.0]]))
    np.testing.assert_allclose(D, [[1.0, 0.5, 0.0]], atol=1e-9)


def test_a_wide_cluster_gets_its_full_motion_from_the_radial_velocities_of_its_points() -> None:
    g = _geometry()
    # a car-sized cluster 8 m ahead, moving sideways (world y) by 0.8 m and 0.3 m forward
    xyz = np.array([[8.0, y, 0.0] for y in (-1.5, -0.5, 0.5, 1.5)])
    D_true = np.array([0.3, 0.8, 0.0])
    u_hat = xyz / np.linalg.norm(xyz, axis=1)[:, None]
    v_r = u_hat @ (D_true / g.dt - g.v_radar)  # radar frame 1 = world axes here
    D, _ = doppler_cluster_solve(g, xyz, v_r, np.zeros(4, np.int64), 0.1, 0.5)
    np.testing.assert_allclose(D, np.tile(D_true, (4, 1)), atol=0.02)
    lone, _ = doppler_cluster_solve(g, xyz[:1], v_r[:1], np.zeros(1, np.int64), 0.1, 0.5)
    np.testing.assert_allclose(lone, radial_displacement(g, xyz[:1], v_r[:1]))


def test_a_cluster_no_single_rigid_motion_explains_is_left_unsolved() -> None:
    g = _geometry()
    xyz = np.array([[8.0, y, 0.0] for y in (-1.5, -0.5, 0.5, 1.5)])
    D_true = np.array([0.3, 0.8, 0.0])
    u_hat = xyz / np.linalg.norm(xyz, axis=1)[:, None]
    v_r = u_hat @ (D_true / g.dt - g.v_radar)
    labels = np.zeros(4, np.int64)
    _, rigid = doppler_cluster_solve(g, xyz, v_r, labels, 0.1, 0.5, max_residual_mps=0.25)
    assert rigid.all()
    swinging = v_r + np.array([1.0, -1.0, 1.0, -1.0])  # limbs at other speeds than the body
    D, solved = doppler_cluster_solve(g, xyz, swinging, labels, 0.1, 0.5, max_residual_mps=0.25)
    assert not solved.any()
    np.testing.assert_allclose(D, radial_displacement(g, xyz, swinging))
