"""Radar-IMU offset: changes of the radar's Doppler ego-velocity against the IMU's own.

Each scan's RANSAC ego-velocity (:mod:`ego_velocity`, through the pipeline's
:func:`~odometry.pipeline.radar_inputs.radar_evidence`) is the radar's velocity in its frame;
with the lever arm ``ω × t_br`` taken off and the VIO's attitude at the candidate true time
``t − tr`` it is the body's world velocity. For scan pairs :data:`LAGS_S` apart, its change is
compared with the IMU's integrated velocity change over the same true interval
(:mod:`odometry.timing.inertial`), in the body frame of the pair's first scan. The VIO's
velocity is not used: on the development drives its error drifts by centimetres per second as
the vehicle accelerates and reads as 1–11 ms of lag. The IMU's velocity change has errors only
from the VIO's slowly varying tilt and accelerometer bias, which grow with the pair's interval;
they are profiled out at each candidate by least squares: a world-frame acceleration error
constant over blocks of :data:`DRIFT_BLOCK_S` and one body-frame accelerometer bias. What tells
``tr`` is how the radar's acceleration changes within a pair's interval: a log at constant
velocity cannot, and the estimate then says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from ego_velocity import EgoVelocity
from odometry.timing.errors import TimeOffsetInputError
from odometry.timing.inertial import InertialTrack, inertial_track
from odometry.timing.records import OffsetEstimate, unobservable
from odometry.timing.search import fit_shift
from odometry.vio.records import VioTrajectory
from shared.logs import ImuSeries

MIN_PAIRS = 40
#: seconds between the scans of a pair (chosen on development drives urban-car 32-35 and
#: campus-drone 42-46: 0.5-2 s and 0.5-3 s both put every estimate within 2 ms; 0.5 s alone
#: leaves too little change of acceleration)
LAGS_S = (0.5, 1.0, 1.5, 2.0)
#: seconds over which the VIO's world-frame acceleration error is held constant (2-3 s left
#: urban-car 34 6.6 ms off; 8-10 s left the VIO's tilt drift in: campus-drone 43 3.8 ms off)
DRIFT_BLOCK_S = 5.0
#: body axes compared: forward and up. The lateral axis is left out: against the simulator's
#: true motion it alone moved the car's estimates by −0.4 to −1 ms, and with the VIO's attitude
#: by up to +6.6 ms (urban-car 34)
AXES = (0, 2)
#: added in quadrature to the standard error: what the car's radar ego-velocity shows against
#: the true motion that no internal spread sees (urban-car 35: −1.65 ms at σ 0.52 ms)
SYSTEMATIC_STD_NS = 0.5e6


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
    gravity: float = 9.81,
) -> OffsetEstimate:
    """The radar-IMU offset (radar stamp − IMU time) from scans ``scan_t_ns`` with ego-velocities
    ``egos`` (None where a scan gave none), the attitude and biases of ``vio`` (in IMU time) and
    the IMU itself.

    ``sigma_floor`` (m/s) is added in quadrature to each ego-velocity's covariance, and
    ``elevation_sigma_floor`` along the radar's vertical axis, as in the odometry's velocity
    factors (the coarse elevation biases that component with speed).

    Raises:
        TimeOffsetInputError: ``scan_t_ns`` and ``egos`` differ in length, or the VIO has fewer
            than 2 keyframes.
    """
    t_scan = np.asarray(scan_t_ns, np.int64)
    if len(t_scan) != len(egos):
        raise TimeOffsetInputError(f"{len(t_scan)} scan stamps for {len(egos)} ego-velocities")
    track = inertial_track(imu, vio, gravity)
    margin = bound_ns * 1e-9 + 0.01
    s = (t_scan - track.t0_ns).astype(float) * 1e-9
    usable = np.array([e is not None for e in egos], bool)
    usable &= (s - margin >= track.t_s[0]) & (s + margin <= track.t_s[-1])
    idx = np.flatnonzero(usable)
    first, second = scan_pairs(s[idx], LAGS_S)
    if len(first) < MIN_PAIRS:
        return unobservable(f"{len(first)} scan pairs {LAGS_S} s apart inside the VIO's span")
    chosen = [e for k, e in enumerate(egos) if e is not None and usable[k]]
    R_br = np.asarray(T_body_radar, float)[:3, :3]
    t_br = np.asarray(T_body_radar, float)[:3, 3]
    floor = np.diag([sigma_floor**2, sigma_floor**2, elevation_sigma_floor**2])
    measured = np.array([e.v_radar for e in chosen]) @ R_br.T  # body axes
    cov = np.array([R_br @ (e.covariance + floor) @ R_br.T for e in chosen])
    s = s[idx]
    R_i = track.attitude(s)[first]  # the pair's frame (nominal stamps: it only weighs)
    whiten = _pair_whitener(track.attitude(s), cov, first, second)
    design = np.einsum("nkl,nlc->nkc", whiten, _drift_design(track, s, first, second, R_i))

    def residuals(shift_ns: float, keep: np.ndarray | None) -> np.ndarray:
        at = s - shift_ns * 1e-9
        body = measured - np.cross(track.rate_at(at), t_br)
        gap = np.einsum("nij,nj->ni", track.attitude(at), body) - track.velocity_at(at)
        r = np.einsum("nji,nj->ni", R_i, gap[second] - gap[first])
        out = np.einsum("nkl,nl->nk", whiten, r)
        sel = np.ones(len(out), bool) if keep is None else keep
        return _project_out(out[sel], design[sel])

    times = 0.5 * (s[first] + s[second])
    fit = fit_shift(residuals, bound_ns, nuisance=design.shape[2], times_s=times)
    fit = replace(fit, std_ns=float(np.hypot(fit.std_ns, SYSTEMATIC_STD_NS)))
    return fit.estimate(_excitation(track, s, first, second), max_std_ns)


def scan_pairs(s: np.ndarray, lags_s: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Index pairs ``(i, j)`` of sorted times ``s`` with ``s[j] − s[i]`` within 50 ms of a lag."""
    first: list[int] = []
    second: list[int] = []
    for lag in lags_s:
        j = np.clip(np.searchsorted(s, s + lag), 1, len(s) - 1)
        nearer = np.where(np.abs(s[j - 1] - s - lag) < np.abs(s[j] - s - lag), j - 1, j)
        ok = (np.abs(s[nearer] - s - lag) < 0.05) & (nearer > np.arange(len(s)))
        first.extend(np.flatnonzero(ok).tolist())
        second.extend(nearer[ok].tolist())
    return np.array(first, np.int64), np.array(second, np.int64)


def _pair_whitener(
    R: np.ndarray, cov: np.ndarray, first: np.ndarray, second: np.ndarray
) -> np.ndarray:
    """(n, len(AXES), 3): ``L⁻¹`` rows of the pair residual's covariance in the first scan's
    body frame, ``cov_i + R_ij cov_j R_ijᵀ``."""
    R_ij = np.einsum("nji,njk->nik", R[first], R[second])
    c = cov[first] + np.einsum("nij,njk,nlk->nil", R_ij, cov[second], R_ij)
    return np.asarray(np.linalg.inv(np.linalg.cholesky(c))[:, list(AXES), :])


def _drift_design(
    track: InertialTrack, s: np.ndarray, first: np.ndarray, second: np.ndarray, R_i: np.ndarray
) -> np.ndarray:
    """(n, 3, p) what the profiled errors add to a pair's residual: per block of DRIFT_BLOCK_S,
    a world acceleration times the pair's time in that block; and a body accelerometer bias
    through ``∫ R_wb dt`` over the pair."""
    edges = np.arange(s.min(), s.max() + DRIFT_BLOCK_S, DRIFT_BLOCK_S)
    lo = np.maximum(s[first][:, None], edges[None, :-1])
    hi = np.minimum(s[second][:, None], edges[None, 1:])
    overlap = np.clip(hi - lo, 0.0, None)  # (n, blocks)
    world = np.einsum("nb,nji->nibj", overlap, R_i).reshape(len(first), 3, -1)
    Q = track.rotation_integral_at(s)
    bias = np.einsum("nji,njk->nik", R_i, Q[second] - Q[first])
    return np.concatenate([world, bias], axis=2)


def _project_out(r: np.ndarray, design: np.ndarray) -> np.ndarray:
    """``r`` (n, d) less its least-squares fit by ``design`` (n, d, p)."""
    A = design.reshape(-1, design.shape[2])
    y = r.reshape(-1)
    coef = np.linalg.lstsq(A, y, rcond=None)[0]
    return np.asarray((y - A @ coef).reshape(r.shape))


def _excitation(
    track: InertialTrack, s: np.ndarray, first: np.ndarray, second: np.ndarray
) -> float:
    """RMS change of the world acceleration over the pairs (m/s²)."""
    h = 0.05
    accel = (track.velocity_at(s + h) - track.velocity_at(s - h)) / (2 * h)
    return float(np.sqrt(np.mean(((accel[second] - accel[first]) ** 2).sum(axis=1))))
