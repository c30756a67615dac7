"""The rigid head's fit refined with the radar's Doppler (``ModelConfig.doppler_refine``).

The rigid head's weighted Kabsch fits ``(R, t)`` to the coarse flow of the points it scores
static; the coarse flow is a few centimetres off per point, and the fit inherits that (its
static EPE was 2–4× the pseudo-labels' on the realistic radar). The radar also measures each
static point's radial velocity, ``v_r = −d · v`` with ``v = −Rᵀt/Δt`` the radar's velocity
(:func:`~radarflow.model.choice.doppler_residual`), a far tighter constraint on ``t`` (a
simulated radar's Doppler fit gives the translation within 1–2 cm a frame) that says nothing
about the rotation. :func:`refine_rigid` minimises both together,

``Σ_i w_i ρ(|R p_i + t − q_i| / σ_f) + Σ_i w_i ρ((v_r,i + d_i · v) / σ_v)``,

``q_i = p_i + f_i`` the coarse flow's end points, ``w_i`` the Kabsch weights and ``ρ`` Cauchy's
(a mover left in the weights, or a ghost, is down-weighted by its residual): Gauss–Newton steps
on a rotation increment and ``t`` from the network's ``(R, t)``, in float64 numpy per pair,
without gradient. Replacing only the translation by the Doppler's made the static EPE no better:
the Kabsch rotation and translation are coupled, so both must move.

Cauchy's cost has more than one minimum. A weakly trained network's coarse flow at a near
standstill can be 2.7 m/s off, and the steps from its fit then stop 1.6 m/s off, where the
Doppler rows of the static world are all far out on Cauchy's flat tail (docs/training.md).
:func:`refine_best` therefore also starts from other motions (the classical Doppler one,
``ModelConfig.refine_classical_start``) and keeps the refined motion of lowest joint cost
(:func:`joint_cost`): no threshold to choose, and where both starts reach the same minimum the
network's start is kept.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from shared.geometry import hat, so3_exp

FloatArray = NDArray[np.float64]

#: Gauss–Newton steps (the increments are below 1e-6 rad and 1e-5 m after two on the
#: simulated validation drive).
ITERATIONS = 3
#: A pair needs this much total weight on its points to be refined (else the fit is kept).
MIN_WEIGHT = 3.0


def _lines_of_sight(xyz: FloatArray) -> FloatArray:
    """Unit vectors (N, 3) from the radar to each point (zero at the origin)."""
    rng = np.linalg.norm(xyz, axis=1, keepdims=True)
    return np.where(rng > 1e-6, xyz / np.maximum(rng, 1e-6), 0.0)


def _cauchy(r: FloatArray) -> FloatArray:
    """IRLS weights of Cauchy's ρ for residuals already divided by their scale."""
    return 1.0 / (1.0 + r * r)


def refine_rigid(
    xyz: FloatArray,
    target: FloatArray,
    v_r: FloatArray,
    weights: FloatArray,
    R: FloatArray,
    t: FloatArray,
    dt: float,
    sigma_m: float,
    sigma_mps: float,
) -> tuple[FloatArray, FloatArray]:
    """``(R, t)`` of ``T_21`` fitted to the flow's end points and the Doppler together.

    Args:
        xyz: frame-1 points (N, 3), real points only.
        target: where the coarse flow puts them in frame 2 (N, 3).
        v_r: their radial velocities (N,), m/s, positive receding.
        weights: non-negative weights (N,), the Kabsch's.
        R: the starting rotation (3, 3).
        t: the starting translation (3,).
        dt: the frame interval, seconds.
        sigma_m: scale of a point's flow residual, metres.
        sigma_mps: scale of a point's Doppler residual, m/s.

    Returns:
        The refined ``R`` (3, 3) and ``t`` (3,); the start where the weights are too small or
        a step is not finite.
    """
    w = np.asarray(weights, np.float64)
    if len(xyz) < 3 or not w.sum() >= MIN_WEIGHT or not dt > 0:
        return R, t
    d = _lines_of_sight(xyz)
    eye = np.broadcast_to(np.eye(3), (len(xyz), 3, 3))
    for _ in range(ITERATIONS):
        Rp = xyz @ R.T
        r_f = Rp + t - target  # (N, 3)
        J_f = np.concatenate([-hat(Rp), eye], axis=2)  # (N, 3, 6): d/d(δθ, δt)
        r_v = v_r - d @ (R.T @ t) / dt  # (N,): v_r + d · v with v = −Rᵀt/Δt
        J_v = np.concatenate([np.zeros_like(d), -(d @ R.T) / dt], axis=1)  # (N, 6)
        a_f = w * _cauchy(np.linalg.norm(r_f, axis=1) / sigma_m) / sigma_m**2
        a_v = w * _cauchy(r_v / sigma_mps) / sigma_mps**2
        A = np.einsum("n,nki,nkj->ij", a_f, J_f, J_f) + np.einsum("n,ni,nj->ij", a_v, J_v, J_v)
        b = np.einsum("n,nki,nk->i", a_f, J_f, r_f) + np.einsum("n,ni,n->i", a_v, J_v, r_v)
        try:
            step = -np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            return R, t
        if not np.isfinite(step).all():
            return R, t
        R, t = so3_exp(step[:3]) @ R, t + step[3:]
    return R, t


def _residuals(
    xyz: FloatArray, target: FloatArray, v_r: FloatArray, R: FloatArray, t: FloatArray, dt: float
) -> tuple[FloatArray, FloatArray]:
    """The flow residuals' norms (N,) in metres and the Doppler residuals (N,) in m/s."""
    d = _lines_of_sight(xyz)
    r_f = np.linalg.norm(xyz @ R.T + t - target, axis=1)
    return r_f, v_r - d @ (R.T @ t) / dt


def joint_cost(
    xyz: FloatArray,
    target: FloatArray,
    v_r: FloatArray,
    weights: FloatArray,
    R: FloatArray,
    t: FloatArray,
    dt: float,
    sigma_m: float,
    sigma_mps: float,
) -> float:
    """The objective :func:`refine_rigid` descends, ``Σ w ρ(r_f/σ_f) + Σ w ρ(r_v/σ_v)`` with
    Cauchy's ``ρ(r) = log(1 + r²)``, at ``(R, t)`` (arguments as :func:`refine_rigid`'s)."""
    r_f, r_v = _residuals(xyz, target, v_r, R, t, dt)
    w = np.asarray(weights, np.float64)
    cost = w * (np.log1p((r_f / sigma_m) ** 2) + np.log1p((r_v / sigma_mps) ** 2))
    return float(cost.sum())


def refine_best(
    xyz: FloatArray,
    target: FloatArray,
    v_r: FloatArray,
    weights: FloatArray,
    starts: Sequence[tuple[FloatArray, FloatArray]],
    dt: float,
    sigma_m: float,
    sigma_mps: float,
) -> tuple[FloatArray, FloatArray, int]:
    """:func:`refine_rigid` from each ``(R, t)`` of ``starts``; the lowest :func:`joint_cost`.

    Returns:
        The refined ``R`` and ``t`` of the best start and its index in ``starts`` (the first of
        equal costs, so list the network's own fit first). With one start: that start refined.
    """
    best: tuple[FloatArray, FloatArray, int] | None = None
    best_cost = np.inf
    for k, (R0, t0) in enumerate(starts):
        R, t = refine_rigid(xyz, target, v_r, weights, R0, t0, dt, sigma_m, sigma_mps)
        if len(starts) == 1:
            return R, t, 0
        cost = joint_cost(xyz, target, v_r, weights, R, t, dt, sigma_m, sigma_mps)
        if best is None or cost < best_cost:
            best, best_cost = (R, t, k), cost
    if best is None:
        raise ValueError("refine_best needs at least one start")
    return best
