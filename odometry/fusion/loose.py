"""Stage (b), loosely coupled: a Kalman filter on position that propagates with the VIO's
increments and updates with the learned-inertial position (paper §III-B.2).

Prediction: ``x_{k+1} = x_k + (p^V_{k+1} − p^V_k)``, ``P ← P + W_k`` — the VIO has already
estimated the motion, so propagation is trivial; ``W_k`` is small where the camera saw and large
where it was blind. Update: ``z = p^I_{k+1}`` with ``H = I`` and covariance ``R_k``, the accumulated
uncertainty of the inertial dead reckoning (``Σ_{i≤k} Γ_i``). The filter runs forward and then
backward (Rauch–Tung–Striebel), since the labeler has the whole log.

That update treats the inertial position errors as independent from frame to frame. They are
not when the inertial position is itself dead reckoned (the learned odometer's translations
summed): its error is a random walk, and a filter that takes it for white noise leaks that
drift into every fused increment. ``errors="random_walk"`` is the same filter with the inertial
error as a state (``e_k = e_{k−1} + n_k``, ``n_k ~ R_k``, ``z_k = x_k + e_k``); solved
exactly, every fused increment is the information-weighted mean of the VIO's and the inertial
increment, ``(W⁻¹ + R⁻¹)⁻¹ (W⁻¹ Δp^V + R⁻¹ Δp^I)``. That needs both covariances honest:
:func:`match_covariances` checks them against the log's own increments first (the labeler's
default, with ``W`` from :mod:`odometry.pipeline.vio_steps`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from odometry.fusion.errors import FusionInputError

_GATE = 3.0
# Chosen on the 28 calibration rows of BENCHMARKS.md "Fifth measurement" (14 drives, with and
# without Doppler): 0.01 made 5 of them (all without Doppler) worse than the VIO by 1–45 %;
# 0.1 is the smallest value of the grid with none worse.
DEFAULT_MIN_SHARE = 0.1


@dataclass(frozen=True)
class FusedTrack:
    """Fused positions (K, 3) with their covariances (K, 3, 3)."""

    position: np.ndarray
    covariance: np.ndarray


def fuse_positions(
    vio_position: np.ndarray,
    inertial_position: np.ndarray,
    W: np.ndarray,
    R: np.ndarray,
    smooth: bool = True,
    errors: str = "independent",
) -> FusedTrack:
    """Fuse VIO increments with inertial positions.

    Args:
        vio_position: (K, 3) VIO positions (only their increments are used).
        inertial_position: (K, 3) learned-inertial positions, same world frame.
        W: (K - 1, 3, 3) covariance of each VIO increment.
        R: (K, 3, 3) covariance of each inertial position (R[0] is not used: the filter
            starts at the VIO's first position).
        smooth: run the backward (RTS) pass.
        errors: ``"independent"`` (R[k]: covariance of inertial position k) or
            ``"random_walk"`` (R[k]: covariance of the inertial increment into k, k ≥ 1).

    Raises:
        FusionInputError: mismatched shapes or an unknown ``errors``.
    """
    K = len(vio_position)
    if inertial_position.shape != (K, 3) or W.shape != (K - 1, 3, 3) or R.shape != (K, 3, 3):
        raise FusionInputError("stage (b): inputs of mismatched lengths")
    if errors == "random_walk":
        return _fuse_increments(vio_position, inertial_position, W, R[1:])
    if errors != "independent":
        raise FusionInputError(f"stage (b): errors={errors!r}; 'independent' or 'random_walk'")
    dp = np.diff(vio_position, axis=0)
    x = np.zeros((K, 3))
    P = np.zeros((K, 3, 3))
    x_pred = np.zeros((K, 3))
    P_pred = np.zeros((K, 3, 3))
    x[0] = vio_position[0]
    I3 = np.eye(3)
    for k in range(1, K):
        x_pred[k] = x[k - 1] + dp[k - 1]
        P_pred[k] = P[k - 1] + W[k - 1]
        S = P_pred[k] + R[k]
        gain = P_pred[k] @ np.linalg.inv(S)
        x[k] = x_pred[k] + gain @ (inertial_position[k] - x_pred[k])
        P[k] = (I3 - gain) @ P_pred[k]
    if smooth:
        for k in range(K - 2, -1, -1):
            C = P[k] @ np.linalg.pinv(P_pred[k + 1])  # the transition is identity
            x[k] = x[k] + C @ (x[k + 1] - x_pred[k + 1])
            P[k] = P[k] + C @ (P[k + 1] - P_pred[k + 1]) @ C.T
    return FusedTrack(x, P)


def match_covariances(
    vio_position: np.ndarray,
    inertial_position: np.ndarray,
    W: np.ndarray,
    R: np.ndarray,
    blind: np.ndarray,
    min_steps: int = 10,
    min_share: float = DEFAULT_MIN_SHARE,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Check ``W`` and ``R`` against this log's own increments, without ground truth.

    Per step the two increments differ by ``d = Δp^I − Δp^V``, of variance ``W + R`` when both
    are honest. The labeler sees the whole log, so (covariance matching, as in adaptive
    Kalman filters):

    * where the camera sees (``W`` ≪ ``R``), ``d`` is the inertial error: ``R`` is inflated per
      axis by ``k = mean(d² / (W + R))`` (at least 1: a network worse here than on its
      calibration drives is down-weighted; bad VIO steps can only inflate it further), and
      a step whose ``d`` exceeds 3 σ of ``W + k R`` on an axis, or where the inertial
      increment would carry under ``min_share`` of the weight, is left out there;
    * in each blind stretch of at least ``min_steps`` steps, the inertial error is taken to be
      as large as where the camera saw (the network does not know the camera is blind), so the
      VIO's share, the lower 95 % bound of ``mean(d² − k R)``, rescales that stretch's ``W`` per
      axis (by 0.01–100): a VIO is trusted less than its model says only where the evidence is
      clear.

    Args:
        vio_position, inertial_position: (K, 3).
        W: (K - 1, 3, 3) VIO increment covariances; R: (K - 1, 3, 3) inertial ones (a trace
            of 1 m² or more marks an unusable step).
        blind: (K - 1,) steps where the VIO's camera was blind at either end.
        min_steps: the fewest usable steps to estimate an inflation from.
        min_share: the smallest weight the inertial increment may carry on an axis (below it
            that axis of the step keeps the VIO's increment alone).

    Returns:
        ``W`` and ``R`` rescaled, and the (3,) inflation of ``R``.
    """
    d2 = (np.diff(inertial_position, axis=0) - np.diff(vio_position, axis=0)) ** 2
    w, r = np.einsum("kii->ki", W), np.einsum("kii->ki", R)
    usable = np.isfinite(d2).all(axis=1) & (r.sum(axis=1) < 1.0)
    seen = usable & ~blind
    k = np.ones(3)
    if seen.sum() >= min_steps:
        k = np.maximum(1.0, np.mean(d2[seen] / (w[seen] + r[seen]), axis=0))
    # a step whose inertial increment is off by more than 3 σ of W + kR (per axis) is left out:
    # the network's errors are heavy-tailed (a braking car misread for several steps)
    gate = d2 > _GATE**2 * (w + k * r)
    # and so is one where it would carry under min_share of the weight: its gain there is
    # small, while its heavy tails cost more (dev car seed 14, smoke 0.5)
    gate |= w < min_share * (w + k * r)
    inflate = np.sqrt(k) * np.where(gate, 1e3, 1.0)
    R_out = R * (inflate[:, :, None] * inflate[:, None, :])
    W_out = W.copy()
    for lo, hi in _stretches(blind):
        sel = np.zeros(len(blind), bool)
        sel[lo:hi] = True
        sel &= usable
        if sel.sum() < min_steps:
            continue
        excess = d2[sel] - k * r[sel]
        # its lower 95 % bound: the VIO gets the benefit of the doubt (a smaller W only moves
        # the fused track towards the VIO)
        low = excess.mean(axis=0) - 2.0 * excess.std(axis=0) / np.sqrt(len(excess))
        factor = np.clip(low / np.mean(w[sel], axis=0), 1e-2, 1e2)
        D = np.sqrt(factor)
        W_out[lo:hi] = W[lo:hi] * (D[:, None] * D[None, :])
    return W_out, R_out, k


def _stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    """``[lo, hi)`` index ranges of the True runs of ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _fuse_increments(
    vio_position: np.ndarray, inertial_position: np.ndarray, W: np.ndarray, R: np.ndarray
) -> FusedTrack:
    """The filter with a random-walk inertial error, in closed form: per-step weighted means."""
    W_inv, R_inv = np.linalg.inv(W), np.linalg.inv(R)
    step_cov = np.linalg.inv(W_inv + R_inv)
    dv, di = np.diff(vio_position, axis=0), np.diff(inertial_position, axis=0)
    step = np.einsum("kij,kj->ki", step_cov, np.einsum("kij,kj->ki", W_inv, dv))
    step += np.einsum("kij,kj->ki", step_cov, np.einsum("kij,kj->ki", R_inv, di))
    position = vio_position[0] + np.concatenate([np.zeros((1, 3)), np.cumsum(step, axis=0)])
    covariance = np.concatenate([np.zeros((1, 3, 3)), np.cumsum(step_cov, axis=0)])
    return FusedTrack(position, covariance)
