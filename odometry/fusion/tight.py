"""Stage (a), tightly coupled: positions (and velocities) from network translations and IMU
kinematics (paper §III-B.2, eq. 3), solved as one linear MAP problem with gtsam.

State per keyframe ``x_i = [p_i; v_i]`` (world). The attitude ``R_i`` comes from the VIO and is
held fixed, which makes every factor linear:

* network: ``p_{i+1} − p_i = t̂_i`` with covariance ``Γ_i`` (the odometer's output);
* IMU kinematics (preintegrated between keyframes, bias from the VIO):
  ``p_{i+1} − p_i − v_i Δt = ½ g Δt² + R_i Δp_i`` and ``v_{i+1} − v_i = g Δt + R_i Δv_i``, with the
  preintegration covariance rotated into the world frame;
* a prior on the first position and velocity (the VIO's).

Factors are whitened here (gtsam's linear factors take diagonal noise). The labeler works
after the drive, so the whole log is one window.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import S

from odometry.fusion.errors import FusionInputError
from odometry.vio import ImuNoise, ImuStream, preintegration_params
from shared.logs import ImuSeries

_PRIOR_SIGMAS = np.array([1e-3, 1e-3, 1e-3, 0.05, 0.05, 0.05])  # m, m/s


@dataclass(frozen=True)
class InertialTrack:
    """Stage (a) output at the keyframes: positions and velocities (world)."""

    t_ns: np.ndarray  # (K,)
    position: np.ndarray  # (K, 3)
    velocity: np.ndarray  # (K, 3)


def _whitened(
    terms: list[tuple[int, np.ndarray]], rhs: np.ndarray, cov: np.ndarray
) -> gtsam.JacobianFactor:
    """``Σ A_k x_k = rhs + n``, ``n ~ N(0, cov)``, whitened to unit noise."""
    W = np.linalg.cholesky(np.linalg.inv(cov)).T  # Wᵀ W = cov⁻¹
    unit = gtsam.noiseModel.Unit.Create(len(rhs))
    if len(terms) == 1:
        ((k1, A1),) = terms
        return gtsam.JacobianFactor(k1, W @ A1, W @ rhs, unit)
    (k1, A1), (k2, A2) = terms
    return gtsam.JacobianFactor(k1, W @ A1, k2, W @ A2, W @ rhs, unit)


def fuse_inertial(
    imu: ImuSeries,
    t_ns: np.ndarray,
    T_world_body: np.ndarray,
    velocity0: np.ndarray,
    accel_bias: np.ndarray,
    gyro_bias: np.ndarray,
    translation: np.ndarray,
    covariance: np.ndarray,
    usable: np.ndarray | None = None,
    noise: ImuNoise | None = None,
) -> InertialTrack:
    """Solve stage (a) over the keyframes ``t_ns`` (K,).

    Args:
        imu: the log's IMU.
        t_ns, T_world_body: keyframe times and VIO poses (the attitude is used; the position
            only at the start).
        velocity0: (3,) the VIO's first velocity.
        accel_bias, gyro_bias: (K, 3) the VIO's bias estimates.
        translation, covariance: (K - 1, 3) and (K - 1, 3, 3) the network's world-frame
            translations per segment.
        usable: (K - 1,) segments whose network output may be used.
        noise: the IMU noise model.

    Raises:
        FusionInputError: mismatched lengths or fewer than two keyframes.
    """
    K = len(t_ns)
    if K < 2 or translation.shape != (K - 1, 3) or covariance.shape != (K - 1, 3, 3):
        raise FusionInputError(
            f"stage (a): {K} keyframes need (K-1, 3) translations, got {translation.shape}"
        )
    usable = np.ones(K - 1, bool) if usable is None else np.asarray(usable, bool)
    dts, rhs, cov_pv = kinematic_terms(imu, t_ns, T_world_body, accel_bias, gyro_bias, noise)
    I3, Z3 = np.eye(3), np.zeros((3, 3))
    take_p = np.hstack([I3, Z3])  # p from x = [p; v]
    graph = gtsam.GaussianFactorGraph()
    x0 = np.concatenate([T_world_body[0, :3, 3], velocity0])
    graph.add(_whitened([(S(0), np.eye(6))], x0, np.diag(_PRIOR_SIGMAS**2)))
    for i in range(K - 1):
        dt = dts[i]
        A_i = -np.block([[I3, dt * I3], [Z3, I3]])  # -[p_i + v_i dt; v_i]
        graph.add(_whitened([(S(i), A_i), (S(i + 1), np.eye(6))], rhs[i], cov_pv[i]))
        if usable[i]:
            graph.add(
                _whitened([(S(i + 1), take_p), (S(i), -take_p)], translation[i], covariance[i])
            )
    solution = graph.optimize()
    x = np.array([solution.at(S(i)) for i in range(K)])
    return InertialTrack(np.asarray(t_ns, np.int64), x[:, :3], x[:, 3:])


def kinematic_terms(
    imu: ImuSeries,
    t_ns: np.ndarray,
    T_world_body: np.ndarray,
    accel_bias: np.ndarray,
    gyro_bias: np.ndarray,
    noise: ImuNoise | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The IMU's kinematics between consecutive keyframes, in the world frame.

    Per step ``i`` (attitude ``R_i`` and bias from keyframe ``i``): ``dt`` (K - 1,), the
    right-hand side ``[½ g dt² + R_i Δp_i; g dt + R_i Δv_i]`` (K - 1, 6) of
    ``p_{i+1} − p_i − v_i dt`` and ``v_{i+1} − v_i``, and its covariance (K - 1, 6, 6).
    """
    stream = ImuStream(imu)
    params = preintegration_params(noise or ImuNoise())
    g = np.asarray(params.n_gravity, float)
    K = len(t_ns)
    dts = np.zeros(K - 1)
    rhs = np.zeros((K - 1, 6))
    cov = np.zeros((K - 1, 6, 6))
    for i in range(K - 1):
        bias = gtsam.imuBias.ConstantBias(accel_bias[i], gyro_bias[i])
        pim = stream.preintegrate(params, int(t_ns[i]), int(t_ns[i + 1]), bias)
        dt = pim.deltaTij()
        R = T_world_body[i, :3, :3]
        cov9 = np.asarray(pim.preintMeasCov())[:9, :9]  # rotation, position, velocity (body i)
        Rb = np.kron(np.eye(2), R)
        cov[i] = Rb @ cov9[3:9, 3:9] @ Rb.T + np.eye(6) * 1e-12
        rhs[i] = np.concatenate(
            [
                0.5 * g * dt**2 + R @ np.asarray(pim.deltaPij()),
                g * dt + R @ np.asarray(pim.deltaVij()),
            ]
        )
        dts[i] = dt
    return dts, rhs, cov
