"""Radar-IMU offset: the radar's Doppler ego-velocity against the VIO's velocity at the radar.

Each scan's RANSAC ego-velocity (:mod:`ego_velocity`, through the pipeline's
:func:`~odometry.pipeline.radar_inputs.radar_evidence`) is the radar's own velocity in its frame.
The VIO (run without Doppler, so that the stamps under test do not pull it) gives the body's
velocity at its keyframes; at a candidate offset ``tr`` it is interpolated at the scan's true
time ``t − tr``, the lever arm ``ω × t_br`` added with the bias-corrected gyro, and rotated into
the radar frame. What tells ``tr`` is the radar's acceleration: a log at constant velocity
cannot, and the estimate then says so.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ego_velocity import EgoVelocity
from odometry.timing.errors import TimeOffsetInputError
from odometry.timing.records import OffsetEstimate, unobservable
from odometry.timing.search import fit_shift
from odometry.vio.records import VioTrajectory
from shared.logs import ImuSeries

MIN_SCANS = 20


def estimate_radar_offset(
    scan_t_ns: np.ndarray,
    egos: Sequence[EgoVelocity | None],
    vio: VioTrajectory,
    imu: ImuSeries,
    T_body_radar: np.ndarray,
    bound_ns: float = 60e6,
    max_std_ns: float = 1e6,
    sigma_floor: float = 0.05,
    elevation_sigma_floor: float = 0.2,
) -> OffsetEstimate:
    """The radar-IMU offset (radar stamp − IMU time) from scans ``scan_t_ns`` with ego-velocities
    ``egos`` (None where a scan gave none) and a trajectory ``vio`` in IMU time.

    ``sigma_floor`` (m/s) is added in quadrature to each ego-velocity's covariance, and
    ``elevation_sigma_floor`` along the radar's vertical axis, as in the odometry's velocity
    factors (the coarse elevation biases that component with speed). Without
    that floor the vertical bias moved the estimate of development drive urban-car 31 from 29.2
    to 38.6 ms (truth 30).

    Raises:
        TimeOffsetInputError: ``scan_t_ns`` and ``egos`` differ in length, or the VIO has fewer
            than 2 keyframes.
    """
    t_scan = np.asarray(scan_t_ns, np.int64)
    if len(t_scan) != len(egos):
        raise TimeOffsetInputError(f"{len(t_scan)} scan stamps for {len(egos)} ego-velocities")
    if len(vio) < 2:
        raise TimeOffsetInputError(f"the VIO has {len(vio)} keyframes; need at least 2")
    t0 = int(vio.t_ns[0])
    key_s = (vio.t_ns - t0).astype(float) * 1e-9
    R_wb = vio.T_world_body[:, :3, :3]
    v_body = np.einsum("kji,kj->ki", R_wb, vio.velocity)  # R_wbᵀ v_w
    imu_s = (np.asarray(imu.t_ns, np.int64) - t0).astype(float) * 1e-9
    gyro = np.asarray(imu.gyro, float)
    R_br, t_br = np.asarray(T_body_radar, float)[:3, :3], np.asarray(T_body_radar, float)[:3, 3]
    margin = bound_ns * 1e-9
    s = (t_scan - t0).astype(float) * 1e-9
    usable = np.array([e is not None for e in egos]) & (s - margin >= key_s[0])
    usable &= s + margin <= key_s[-1]
    idx = np.flatnonzero(usable)
    if len(idx) < MIN_SCANS:
        return unobservable(f"{len(idx)} scans with an ego-velocity inside the VIO's span")
    chosen = [e for k, e in enumerate(egos) if e is not None and usable[k]]
    measured = np.array([e.v_radar for e in chosen])
    floor = np.diag([sigma_floor**2, sigma_floor**2, elevation_sigma_floor**2])
    whiten = np.array([_whitener(e.covariance, floor) for e in chosen])
    s = s[idx]

    def predicted(at_s: np.ndarray) -> np.ndarray:
        v = np.column_stack([np.interp(at_s, key_s, v_body[:, i]) for i in range(3)])
        bias = np.column_stack([np.interp(at_s, key_s, vio.gyro_bias[:, i]) for i in range(3)])
        w = np.column_stack([np.interp(at_s, imu_s, gyro[:, i]) for i in range(3)]) - bias
        return np.asarray((v + np.cross(w, t_br)) @ R_br)  # R_brᵀ (v + ω × t_br)

    def residuals(shift_ns: float, keep: np.ndarray | None) -> np.ndarray:
        sel = slice(None) if keep is None else keep
        r = measured[sel] - predicted(s[sel] - shift_ns * 1e-9)
        return np.asarray(np.einsum("kij,kj->ki", whiten[sel], r))

    fit = fit_shift(residuals, bound_ns, times_s=s)  # blocks of BLOCK_S seconds
    h = 0.05
    accel = (predicted(s + h) - predicted(s - h)) / (2 * h)
    excitation = float(np.sqrt(np.mean((accel**2).sum(axis=1))))
    return fit.estimate(excitation, max_std_ns)


def _whitener(covariance: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """``L⁻¹`` of ``cov + floor = L Lᵀ``: residuals times it have unit covariance."""
    cov = np.asarray(covariance, float) + floor
    return np.asarray(np.linalg.inv(np.linalg.cholesky(cov)))
