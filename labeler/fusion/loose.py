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
increment, ``(W⁻¹ + R⁻¹)⁻¹ (W⁻¹ Δp^V + R⁻¹ Δp^I)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from labeler.fusion.errors import FusionInputError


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
