"""3D flow of dynamic points from optical flow + radial velocity + range (paper §III-C).

Each dynamic point ``p`` of radar frame 1 (its range fixes where it is at ``t1``) moves by an
unknown world displacement ``D`` over the pair, uniformly in time. Two constraints come from
its optical flow (the pixel it projects to in the camera at ``tc1`` and at ``tc2``), one from
its radial velocity (``v_r = û · (R_r1_w D / dt - v_radar)``); a weak prior keeps the 3×3
normal equations regular. Gauss-Newton on the three unknowns, vectorised over points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from shared.geometry import se3_inv, solve_each, transform_points

PRIOR_SIGMA_M = 20.0
ITERATIONS = 4
#: metres: a solved displacement's std at which its label's confidence falls to 1/e
CONFIDENCE_SCALE_M = 0.5


def displacement_confidence(sigma_m: np.ndarray) -> np.ndarray:
    """A dynamic-flow label's confidence from its displacement's std over the pair, metres."""
    return np.exp(-sigma_m / CONFIDENCE_SCALE_M)


@dataclass(frozen=True, eq=False)
class PairGeometry:
    """Poses and times of one pair: radar at t1, t2 and camera at tc1, tc2 (world frame)."""

    T_w_r1: np.ndarray
    T_w_r2: np.ndarray
    T_w_c1: np.ndarray
    T_w_c2: np.ndarray
    K: np.ndarray
    t1_ns: int
    t2_ns: int
    tc1_ns: int
    tc2_ns: int
    v_radar: np.ndarray  # (3,) radar velocity at t1, radar-frame-1 coordinates

    @property
    def dt(self) -> float:
        return (self.t2_ns - self.t1_ns) * 1e-9

    def alphas(self) -> tuple[float, float]:
        """Fractions of the pair interval at which the two images were taken."""
        span = self.t2_ns - self.t1_ns
        return (self.tc1_ns - self.t1_ns) / span, (self.tc2_ns - self.t1_ns) / span


def _pixel_and_jacobian(K: np.ndarray, Y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixels (N, 2) of camera points Y (N, 3) and dπ/dY (N, 2, 3)."""
    z = np.maximum(Y[:, 2], 1e-3)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    uv = np.column_stack([fx * Y[:, 0] / z + cx, fy * Y[:, 1] / z + cy])
    J = np.zeros((len(Y), 2, 3))
    J[:, 0, 0] = fx / z
    J[:, 0, 2] = -fx * Y[:, 0] / z**2
    J[:, 1, 1] = fy / z
    J[:, 1, 2] = -fy * Y[:, 1] / z**2
    return uv, J


def predicted_pixels(g: PairGeometry, xyz: np.ndarray, D: np.ndarray) -> tuple[np.ndarray, ...]:
    """Pixels of the points in image 1 and image 2 for world displacements ``D`` (N, 3)."""
    X1 = transform_points(g.T_w_r1, xyz)
    a1, a2 = g.alphas()
    uv1, _ = _pixel_and_jacobian(g.K, transform_points(se3_inv(g.T_w_c1), X1 + a1 * D))
    uv2, _ = _pixel_and_jacobian(g.K, transform_points(se3_inv(g.T_w_c2), X1 + a2 * D))
    return uv1, uv2


def solve_displacement(
    g: PairGeometry,
    xyz: np.ndarray,
    v_r: np.ndarray,
    optical: np.ndarray,
    sigma_px: float,
    sigma_vr: float,
) -> tuple[np.ndarray, np.ndarray]:
    """World displacements (N, 3) over the pair and their std (N,), from exact constraints.

    A point whose normal equations are non-finite or singular (LAPACK's own verdict: a diverged
    trajectory's poses give 1e300-scale, rank-deficient systems) is left unsolved, NaN with an
    infinite std; every other point is solved exactly as alone (each 3×3 system on its own).

    Args:
        g: the pair's geometry.
        xyz: (N, 3) points in radar frame 1.
        v_r: (N,) measured radial velocities (m/s, + = receding).
        optical: (N, 2) measured pixel displacement from image 1 to image 2.
        sigma_px: std of the optical flow (px).
        sigma_vr: std of the radial velocity (m/s).
    """
    n = len(xyz)
    X1 = transform_points(g.T_w_r1, xyz)  # (N, 3) world
    a1, a2 = g.alphas()
    T_c1_w, T_c2_w = se3_inv(g.T_w_c1), se3_inv(g.T_w_c2)
    u_hat = xyz / np.maximum(np.linalg.norm(xyz, axis=1), 1e-6)[:, None]
    # radial row: v_r = û · R_r1_w D / dt − û · v_radar  (linear in D)
    h_vr = (u_hat @ g.T_w_r1[:3, :3].T) / g.dt  # (N, 3): û R_r1_w = (R_w_r1 û)ᵀ
    c_vr = v_r + u_hat @ g.v_radar
    D = np.zeros((n, 3))
    A = np.eye(3)[None].repeat(n, 0)
    solved = np.ones(n, bool)
    for _ in range(ITERATIONS):
        Y1 = transform_points(T_c1_w, X1 + a1 * D)
        Y2 = transform_points(T_c2_w, X1 + a2 * D)
        uv1, J1 = _pixel_and_jacobian(g.K, Y1)
        uv2, J2 = _pixel_and_jacobian(g.K, Y2)
        r_opt = (uv2 - uv1) - optical  # (N, 2)
        J_opt = a2 * J2 @ T_c2_w[:3, :3] - a1 * J1 @ T_c1_w[:3, :3]  # (N, 2, 3)
        r_vr = np.einsum("ni,ni->n", h_vr, D) - c_vr  # (N,)
        w_o, w_v, w_p = sigma_px**-2, sigma_vr**-2, PRIOR_SIGMA_M**-2
        A = (
            w_o * np.einsum("nki,nkj->nij", J_opt, J_opt)
            + w_v * h_vr[:, :, None] * h_vr[:, None, :]
            + w_p * np.eye(3)[None]
        )
        b = w_o * np.einsum("nki,nk->ni", J_opt, r_opt) + w_v * h_vr * r_vr[:, None] + w_p * D
        step, solved = _solve_each(A, b, solved)
        D = D - step
    sigma = np.full(n, np.inf)
    if solved.any():
        with np.errstate(invalid="ignore"):  # a negative trace: singular to rounding
            sigma[solved] = np.sqrt(np.trace(np.linalg.inv(A[solved]), axis1=1, axis2=2))
    solved &= np.isfinite(sigma)
    sigma[~solved] = np.inf
    D[~solved] = np.nan
    return D, sigma


def _solve_each(A: np.ndarray, b: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Steps ``A⁻¹ b`` (N, 3) of the systems still ``ok`` (N,) and which of them were solvable
    (finite, non-singular, a finite step): :func:`shared.geometry.solve_each` on those."""
    ok = ok & np.isfinite(A).all(axis=(1, 2)) & np.isfinite(b).all(axis=1)
    step = np.full(b.shape, np.nan)
    step[ok], ok[ok] = solve_each(A[ok], b[ok])
    ok &= np.isfinite(step).all(axis=1)
    return step, ok


def radial_displacement(g: PairGeometry, xyz: np.ndarray, v_r: np.ndarray) -> np.ndarray:
    """World displacements (N, 3) from the radial velocity alone (minimum norm: along the ray).

    For points the camera does not see; the tangential motion is unknown and taken as zero.
    """
    u_hat = xyz / np.maximum(np.linalg.norm(xyz, axis=1), 1e-6)[:, None]
    radial = (v_r + u_hat @ g.v_radar) * g.dt  # (N,) m along the ray, + = receding
    return (u_hat * radial[:, None]) @ g.T_w_r1[:3, :3].T


def doppler_cluster_solve(
    g: PairGeometry,
    xyz: np.ndarray,
    v_r: np.ndarray,
    labels: np.ndarray,
    sigma_vr: float,
    max_sigma_m: float,
    prior_m: float = 1.0,
    vertical_m: float = 0.05,
    max_residual_mps: float = np.inf,
) -> tuple[np.ndarray, np.ndarray]:
    """One world displacement per cluster from its points' radial velocities, and which it solved.

    A rigid object seen from several directions fixes more than its line-of-sight motion: the
    rows ``û_i · D / dt = v_r,i + û_i · v_radar`` of its points, with a prior toward no vertical
    motion and a weak one toward rest, are solved together. A cluster is solved when well
    conditioned (a std of at most ``max_sigma_m`` in every direction: a wide enough spread of
    directions) and when one rigid motion explains its points' ``v_r`` (RMS residual at most
    ``max_residual_mps``; walking people, whose limbs move at other speeds than the body, or a
    cluster that merged a mover with the wall behind it, do not). Lone points and unsolved
    clusters get their ray's motion.

    Returns:
        The displacements (N, 3) and the mask (N,) of the points whose cluster was solved.
    """
    u_hat = xyz / np.maximum(np.linalg.norm(xyz, axis=1), 1e-6)[:, None]
    H = (u_hat @ g.T_w_r1[:3, :3].T) / g.dt  # (N, 3) rows in world coordinates
    c = v_r + u_hat @ g.v_radar
    out = radial_displacement(g, xyz, v_r)
    solved = np.zeros(len(xyz), bool)
    prior = np.diag([prior_m**-2, prior_m**-2, vertical_m**-2])
    for k in np.unique(labels):
        m = labels == k
        if m.sum() < 3:
            continue
        A = H[m].T @ H[m] / sigma_vr**2 + prior
        b = H[m].T @ c[m] / sigma_vr**2
        if np.sqrt(np.linalg.eigvalsh(np.linalg.inv(A)).max()) > max_sigma_m:
            continue
        D = np.linalg.solve(A, b)
        if np.sqrt(np.mean((H[m] @ D - c[m]) ** 2)) <= max_residual_mps:
            out[m] = D
            solved[m] = True
    return out, solved


def with_own_radial(g: PairGeometry, xyz: np.ndarray, v_r: np.ndarray, D: np.ndarray) -> np.ndarray:
    """``D`` (N, 3) with its line-of-sight part replaced by the one each point's ``v_r`` gives."""
    u_w = (xyz / np.maximum(np.linalg.norm(xyz, axis=1), 1e-6)[:, None]) @ g.T_w_r1[:3, :3].T
    radial = radial_displacement(g, xyz, v_r)
    along = np.einsum("ni,ni->n", u_w, D)
    return D - u_w * along[:, None] + radial


def flow_from_displacement(g: PairGeometry, xyz: np.ndarray, D: np.ndarray) -> np.ndarray:
    """Scene flow (N, 3) in the DESIGN convention for world displacements ``D``."""
    X2 = transform_points(g.T_w_r1, xyz) + D
    return transform_points(se3_inv(g.T_w_r2), X2) - xyz


def cluster_robust(D: np.ndarray, labels: np.ndarray, outlier_m: float) -> tuple[np.ndarray, ...]:
    """Per-cluster median displacement where a point strays from it (and for its NaN rows).

    Returns the robust displacements (N, 3) and a mask (N,) of the points that kept their own.
    """
    out = D.copy()
    own = np.isfinite(D).all(axis=1)
    for c in np.unique(labels):
        members = labels == c
        solved = members & np.isfinite(D).all(axis=1)
        if solved.sum() < 2:
            continue
        med = np.median(D[solved], axis=0)
        far = ~(np.linalg.norm(D - med, axis=1) <= outlier_m)
        replace = members & far
        out[replace] = med
        own[replace] = False
    return out, own
