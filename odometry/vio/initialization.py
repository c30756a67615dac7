"""The initial state: a static start (gravity from the accelerometer, zero velocity) or a moving
start (vision aligned with the preintegrated IMU, then refined by a window bundle adjustment).

Static start: a quiet IMU, or (``odometry.vio.standstill``) a still camera over a steady IMU
that vibrates, whose mean rate is then the gyro bias.

Hover start (:func:`hover_state`), where no moving start is found: a drone that holds its place
turns, so its camera is not still, but less the gyro's turn its features barely move; it
starts level on the mean specific force with a loose zero velocity, and the window finds the
scale once it accelerates.

Moving start, VINS-style. The gyro bias comes first (``window_rotations``): up-to-scale
structure from vision alone (``odometry.vio.sfm``) and the bias that makes the gyro's rotations
agree with its rotations (``odometry.vio.gyro_bias``). With the bias-corrected gyro rotations
trusted, the camera path follows up to scale from the bearings alone: with ``d_kj`` the unit
bearing of landmark ``j`` in keyframe ``k`` (body-0 frame), ``d_kj × (L_j − ĉ_k) = 0`` is linear
in the centres ``ĉ`` and landmarks ``L``; the landmarks are eliminated and the centres are the
null vector (reweighted by 1/depth² so the residuals are angles). Where that solve refuses (a
second path nearly as cheap: a slow drone under far points, or rotations the gyro gets wrong),
the path and rotations are the structure's own (its PnP poses, VINS-Mono's start). The IMU then
ties scale ``s``, the first velocity ``v0`` and gravity ``g0`` to it:
``s ĉ_k = v0 t_k + ½ g0 t_k² + Δp_k + (ΔR_k − I) t_bc``, with body-velocity measurements (radar
Doppler) adding ``v0 + g0 t_k = ΔR_k v_k − Δv_k``. When the vehicle accelerates little, the
scale from this closed form is weak (a constant acceleration is indistinguishable from a tilt of
gravity), so the window is re-solved by a visual-inertial bundle adjustment from several
starting scales; a start needs two of them to agree on a solution at which a fifth of the
tracks triangulate (:func:`moving_state`), and the smoother takes it only where the start from
the middle of its window agrees with it (:func:`velocity_disagreement`).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import gtsam
import numpy as np

from odometry.vio.gyro_bias import gyro_bias_from_rotations
from odometry.vio.imu import ImuStream, gravity_aligned_rotation
from odometry.vio.params import VioParams
from odometry.vio.records import FeatureFrame, InitMode, VelocityMeasurement
from odometry.vio.sfm import window_structure
from odometry.vio.standstill import feature_motion, velocity_at_rest
from odometry.vio.window import refine_window

if TYPE_CHECKING:
    from odometry.vio.prior import PriorSigmas

__all__ = [
    "InitialState",
    "WindowRotations",
    "feature_motion",
    "hover_state",
    "moving_state",
    "static_start",
    "static_state",
    "velocity_disagreement",
    "velocity_state",
    "window_rotations",
]

_MAX_INIT_LANDMARKS = 60
#: starting speeds (m/s) of the window refinement when the closed-form scale is unreliable
_SPEED_HYPOTHESES_MS = (2.0, 6.0, 15.0, 0.7)
#: rad, RMS disagreement of visual and bias-corrected gyro rotations per keyframe interval
#: beyond which the window's structure is wrong (a good one agrees to about a milliradian)
_MAX_ROTATION_RMS = 0.01
#: share of a window's tracks that must triangulate at a refined start: a collapsed scale
#: leaves almost none (development drones: 0.00-0.17 there, 0.19-0.99 at right starts). A
#: higher share does not separate right from wrong across drives (drone 24's right structure
#: starts 0.35-0.54, drone 23 sparse's wrong one 0.60): the smoother checks a start against the
#: start from the middle of its window instead
_MIN_TRIANGULATED = 0.2


@dataclass(frozen=True)
class InitialState:
    """State of the first keyframe in the gravity-aligned world (yaw 0, origin 0).

    ``window`` lists keyframe indices whose poses the alignment also estimated
    (``T_world_body`` and ``velocity`` rows in the same order).
    """

    mode: InitMode
    index: int  # the first keyframe used
    T_world_body: np.ndarray  # (W, 4, 4)
    velocity: np.ndarray  # (W, 3)
    gyro_bias: np.ndarray  # (3,)
    window: tuple[int, ...]
    gyro_bias_sigma: float | None = None  # rad/s, the bias prior's; None: the default
    vibrating: bool = False  # a standstill the camera found under an IMU that vibrates at rest
    accel_bias: np.ndarray | None = None  # (3,); None: zero (every start but a carried one)
    carried: PriorSigmas | None = None  # a carried start's sigmas (odometry.vio.prior)


def static_start(
    stream: ImuStream,
    t0_ns: int,
    t1_ns: int,
    params: VioParams,
    frames: Sequence[FeatureFrame] = (),
    velocities: Sequence[VelocityMeasurement] = (),
) -> np.ndarray | None:
    """Mean (accel, gyro) (2, 3) if the vehicle stands still over ``[t0, t1]``, else None.

    Still means a quiet IMU and near-zero measured velocities where there are any, else a
    camera whose tracks do not move.
    """
    if not stream.is_still(
        t0_ns, t1_ns, params.static_gyro_std, params.static_accel_std, gravity=params.imu.gravity
    ):
        return None
    near = [m for m in velocities if t0_ns <= m.t_ns <= t1_ns]
    if near:
        if not all(velocity_at_rest(m, params.rest_velocity_sigmas) for m in near):
            return None
    elif len(frames) >= 2:
        motion = feature_motion(frames[0], frames[-1], params.static_min_tracks)
        if motion > params.static_feature_motion:
            return None
    acc, gyr = stream.window(t0_ns, t1_ns)
    return np.stack([acc.mean(axis=0), gyr.mean(axis=0)])


def static_state(
    index: int, means: np.ndarray, gyro_bias_sigma: float | None = None
) -> InitialState:
    """The state of a vehicle at rest whose mean (accel, gyro) readings are ``means``; a
    ``gyro_bias_sigma`` marks a vibrating standstill (the bias prior measured at the start)."""
    T = np.eye(4)
    T[:3, :3] = gravity_aligned_rotation(means[0])
    vibrating = gyro_bias_sigma is not None
    zero = np.zeros((1, 3))
    return InitialState(
        "static", index, T[None], zero, means[1].copy(), (index,), gyro_bias_sigma, vibrating
    )


#: m/s, the velocity prior of a hover start (``hover_state``): a slow drift, not a standstill
HOVER_VELOCITY_SIGMA = 0.5


def hover_state(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    index: int,
    T_body_camera: np.ndarray,
    params: VioParams,
) -> InitialState | None:
    """A start at a hover, where a drone drifts too slowly for vision to give a path (the
    moving start's lot) but neither stands still: over ``init_window_s`` from keyframe
    ``index`` the features, less the turn the gyro measured, move less than
    ``moving_init_min_parallax`` (90th percentile, first frame to last, at least
    ``still_min_tracks`` of them) and the mean specific force is about ``g``. Gravity is the
    mean specific force (in the first body's axes), the velocity zero within
    :data:`HOVER_VELOCITY_SIGMA`. A gyro bias shows as a turn the features do not make, so a
    biased gyro leaves no hover start. None otherwise."""
    t0 = keyframes[index].t_ns
    window = [f for f in keyframes[index:] if f.t_ns <= t0 + params.init_window_s * 1e9]
    t1 = window[-1].t_ns
    if len(window) < 2 or t1 - t0 < 0.5 * params.init_window_s * 1e9:
        return None
    # the gyro's turn over the window and its mean specific force in the first body's axes
    pim = stream.preintegrate(pim_params, t0, t1, gtsam.imuBias.ConstantBias())
    R = pim.deltaRij().matrix()
    force = pim.deltaVij() / max(pim.deltaTij(), 1e-9)
    g = params.imu.gravity
    if abs(float(np.linalg.norm(force)) - g) > 0.1 * g:
        return None
    R_bc = T_body_camera[:3, :3]
    first, last = window[0], window[-1]
    _, ia, ib = np.intersect1d(first.track_ids, last.track_ids, return_indices=True)
    if len(ia) < params.still_min_tracks:
        return None
    rays = np.column_stack([last.xy[ib], np.ones(len(ib))]) @ (R_bc.T @ R @ R_bc).T
    if np.any(rays[:, 2] <= 0):
        return None
    moved = np.linalg.norm(rays[:, :2] / rays[:, 2:3] - first.xy[ia], axis=1)
    if float(np.percentile(moved, 90)) >= params.moving_init_min_parallax:
        return None
    T = np.eye(4)
    T[:3, :3] = gravity_aligned_rotation(force)
    zero = np.zeros((1, 3))
    return InitialState("hover", index, T[None], zero, np.zeros(3), (index,))


def velocity_state(
    stream: ImuStream,
    keyframes: Sequence[FeatureFrame],
    index: int,
    window_s: float,
    velocities: Sequence[VelocityMeasurement],
) -> InitialState | None:
    """A start from measured body velocities (radar Doppler): ``v0`` is measured and gravity is
    the mean specific force less the body acceleration the velocities imply
    (``a_b ≈ Δv_b/T + ω × v_b``). Works where vision cannot: hovering while turning, a blind
    camera. None without at least three measurements in the window."""
    t0 = keyframes[index].t_ns
    t1 = t0 + int(window_s * 1e9)
    near = [m for m in velocities if t0 - 50_000_000 <= m.t_ns <= t1]
    if len(near) < 3 or t1 > stream.end_ns:
        return None
    acc, gyr = stream.window(t0, t1)
    if len(acc) < 3:
        return None
    span = (near[-1].t_ns - near[0].t_ns) / 1e9
    v = np.array([m.v_body for m in near])
    a_body = (v[-1] - v[0]) / max(span, 1e-3) + np.cross(gyr.mean(axis=0), v.mean(axis=0))
    up = acc.mean(axis=0) - a_body  # specific force minus acceleration = -g in the body frame
    T = np.eye(4)
    T[:3, :3] = gravity_aligned_rotation(up)
    first = min(near, key=lambda m: abs(m.t_ns - t0))
    v_world = T[:3, :3] @ first.v_body
    return InitialState("velocity", index, T[None], v_world[None], np.zeros(3), (index,))


def moving_state(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    indices: Sequence[int],
    T_body_camera: np.ndarray,
    params: VioParams,
    velocities: Sequence[VelocityMeasurement] = (),
    gyro_bias: np.ndarray | None = None,
    structure: WindowRotations | None = None,
) -> InitialState | None:
    """Align the keyframes ``indices`` (a window) with the IMU, preintegrated about
    ``gyro_bias`` (None: zero); None when ill-conditioned.

    The up-to-scale camera path comes from the bearings with the gyro's rotations, or, with a
    ``structure`` (:func:`window_rotations`), is that structure's: its PnP centres and
    rotations, VINS-Mono's start, which holds where the bearing solve is ambiguous (a slow
    drone under far points: a second path nearly as cheap) or the gyro's rotations are off
    (rotor lines folded to a few hertz).

    A start needs two of the refinement's starting scales to reach the same solution, one at
    which a fifth of the window's tracks triangulate: a scale the IMU cannot pin down (a wrong
    start) shows as solutions that disagree, or as a collapsed one whose tracks degenerate."""
    if len(indices) < 4:
        return None
    frames = [keyframes[i] for i in indices]
    bg = np.zeros(3) if gyro_bias is None else np.asarray(gyro_bias, float)
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), bg)
    R, dp, dv, tk = [np.eye(3)], [np.zeros(3)], [np.zeros(3)], [0.0]
    pim = gtsam.PreintegratedCombinedMeasurements(pim_params, bias)
    for a, b in itertools.pairwise(frames):
        dt, acc, gyr = stream.pieces(a.t_ns, b.t_ns)
        for k in range(len(dt)):
            pim.integrateMeasurement(acc[k], gyr[k], dt[k])
        R.append(pim.deltaRij().matrix())
        dp.append(np.asarray(pim.deltaPij()))
        dv.append(np.asarray(pim.deltaVij()))
        tk.append(pim.deltaTij())
    Rk, dpk, dvk, t = np.array(R), np.array(dp), np.array(dv), np.array(tk)
    R_bc, t_bc = T_body_camera[:3, :3], T_body_camera[:3, 3]

    if structure is None:
        R_body = Rk  # body k in body 0
        centres = _camera_centres(frames, Rk @ R_bc, params.min_track_length)
    else:
        R_body = np.einsum("ij,kjl,ml->kim", R_bc, structure.R_c0_ck, R_bc)
        centres = _structure_centres(structure.c_k, R_bc)
    if centres is None:
        return None
    # IMU: s ĉ_k = v0 t_k + ½ g0 t_k² + Δp_k + (ΔR_k − I) t_bc  (camera centre, body-0 frame)
    lever = np.einsum("kij,j->ki", Rk - np.eye(3), t_bc)
    known = dpk + lever
    meas = _velocity_rows(velocities, frames, Rk, dvk)
    path = float(np.linalg.norm(np.diff(centres, axis=0), axis=1).sum())
    scales = [speed * t[-1] / path for speed in _SPEED_HYPOTHESES_MS]
    free = _align(centres, t, known, meas, params.imu.gravity, None)
    if free is not None:
        scales.insert(0, free[0])
    found: list[tuple[float, float, np.ndarray, np.ndarray]] = []  # (speed, error, T, v)
    for scale in scales:
        fit = _align(centres, t, known, meas, params.imu.gravity, scale)
        if fit is None:
            continue
        _, v0, g0 = fit
        R_w0 = gravity_aligned_rotation(-g0)  # world: gravity along -z, yaw of body 0 is 0
        T = np.tile(np.eye(4), (len(frames), 1, 1))
        T[:, :3, :3] = R_w0 @ R_body
        T[:, :3, 3] = (t_bc + scale * centres - R_body @ t_bc) @ R_w0.T
        vel = (v0 + g0 * t[:, None] + dvk) @ R_w0.T
        refined = refine_window(stream, pim_params, frames, T_body_camera, params, T, vel, bias)
        if refined is None:
            continue
        speed = float(np.linalg.norm(refined.velocity, axis=1).mean())
        if refined.triangulated < _MIN_TRIANGULATED:
            continue
        here = (speed, refined.error, refined.T_world_body, refined.velocity)
        same = [f for f in found if abs(speed - f[0]) < 0.02 * max(speed, 0.1)]
        if same:  # two starting points agree: that minimum is the one
            _, _, T_best, v_best = min([*same, here], key=lambda f: f[1])
            return InitialState("moving", indices[0], T_best, v_best, bg.copy(), tuple(indices))
        found.append(here)
    return None


def velocity_disagreement(a: InitialState, b: InitialState) -> float | None:
    """How far two moving starts disagree on the body velocities of the keyframes both windows
    hold: the median difference over the median speed of ``a`` (at least 0.1 m/s). Body axes,
    since each start has its own yaw. None with fewer than four keyframes in common."""
    common = sorted(set(a.window) & set(b.window))
    if len(common) < 4:
        return None
    ia = [a.window.index(k) for k in common]
    ib = [b.window.index(k) for k in common]
    va = np.einsum("kji,kj->ki", a.T_world_body[ia, :3, :3], a.velocity[ia])
    vb = np.einsum("kji,kj->ki", b.T_world_body[ib, :3, :3], b.velocity[ib])
    speed = max(float(np.median(np.linalg.norm(va, axis=1))), 0.1)
    return float(np.median(np.linalg.norm(va - vb, axis=1))) / speed


@dataclass(frozen=True)
class WindowRotations:
    """A window's structure by vision alone: camera rotations ``R_c0_ck`` (W, 3, 3) and centres
    ``c_k`` (W, 3, up to scale) in the first camera's frame, and the gyro bias that reconciles
    the gyro with its rotations (None where no constant bias does)."""

    gyro_bias: np.ndarray | None
    R_c0_ck: np.ndarray
    c_k: np.ndarray


def window_rotations(
    stream: ImuStream,
    keyframes: Sequence[FeatureFrame],
    indices: Sequence[int],
    T_body_camera: np.ndarray,
    params: VioParams,
) -> WindowRotations | None:
    """The first step of a VINS-style start of the window ``indices``: up-to-scale structure
    by vision alone and the gyro bias that reconciles its rotations with the gyro's. None when
    the structure fails; its bias None when the bias cannot reconcile them or is no bias (too
    large): a wrong structure, or a gyro whose error is no constant, such as rotor lines
    folded to a few hertz."""
    if len(indices) < 4:
        return None
    frames = [keyframes[i] for i in indices]
    structure = window_structure(frames, params.moving_init_min_parallax)
    if structure is None:
        return None
    bias, rms = gyro_bias_from_rotations(stream, frames, structure.R_c0_ck, T_body_camera[:3, :3])
    if rms > _MAX_ROTATION_RMS or np.linalg.norm(bias) > params.still_max_gyro_bias:
        return WindowRotations(None, structure.R_c0_ck, structure.c_k)
    return WindowRotations(bias, structure.R_c0_ck, structure.c_k)


def _align(
    centres: np.ndarray,
    t: np.ndarray,
    known: np.ndarray,
    meas: list[tuple[int, np.ndarray]],
    gravity: float,
    scale: float | None,
) -> tuple[float, np.ndarray, np.ndarray] | None:
    """(scale, v0, g0) from ``s ĉ_k − v0 t_k − ½ g0 t_k² = known_k``, ``s`` given or free;
    None when gravity comes out more than 25 % off its known magnitude or the scale ≤ 0."""
    K = len(t)
    n = 6 if scale is not None else 7
    A = np.zeros((3 * (K - 1) + 3 * len(meas), n))
    b = np.zeros(A.shape[0])
    for k in range(1, K):
        r = 3 * (k - 1)
        A[r : r + 3, 0:3] = t[k] * np.eye(3)
        A[r : r + 3, 3:6] = 0.5 * t[k] ** 2 * np.eye(3)
        b[r : r + 3] = -known[k]
        if scale is None:
            A[r : r + 3, 6] = -centres[k]
        else:
            b[r : r + 3] += scale * centres[k]
    for m, (k, target) in enumerate(meas):
        r = 3 * (K - 1) + 3 * m
        A[r : r + 3, 0:3] = np.eye(3)
        A[r : r + 3, 3:6] = t[k] * np.eye(3)
        b[r : r + 3] = target
    x, *_ = np.linalg.lstsq(A, b, rcond=None)
    s = float(x[6]) if scale is None else scale
    g0 = x[3:6]
    if s <= 0 or abs(np.linalg.norm(g0) - gravity) > 0.25 * gravity:
        return None
    return s, x[0:3], gravity * g0 / np.linalg.norm(g0)


def _camera_centres(
    frames: Sequence[FeatureFrame], R_world_camera: np.ndarray, min_length: int
) -> np.ndarray | None:
    """Camera centres (K, 3) up to scale (``ĉ_0 = 0``, ``|ĉ| = 1``) from bearings with known
    rotations: the null vector of ``d_kj × (L_j − ĉ_k) = 0`` with the landmarks eliminated.
    None when there are too few tracks or too little translation."""
    obs = _observations(frames, min_length)
    if obs is None:
        return None
    frame_idx, landmark_idx, xy, n_landmarks = obs
    K = len(frames)
    rays = np.column_stack([xy, np.ones(len(xy))])
    d = np.einsum("nij,nj->ni", R_world_camera[frame_idx], rays)
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    P0 = np.eye(3)[None] - d[:, :, None] * d[:, None, :]  # (n, 3, 3) = Sᵀ S, projector ⟂ d
    weight = np.ones(len(d))
    c = np.zeros((K, 3))
    # iteratively reweighted by 1/depth², so the residuals are angles and the scale-shrinking
    # bias of the plain algebraic error goes away
    for _ in range(4):
        P = P0 * weight[:, None, None]
        reduced = _reduced_system(P, frame_idx, landmark_idx, n_landmarks, K)
        w, vecs = np.linalg.eigh(reduced)
        if w[1] < 1e-12 or w[0] > 0.05 * w[1]:
            return None  # no unique translation direction: too little parallax
        c = np.vstack([np.zeros(3), vecs[:, 0].reshape(K - 1, 3)])
        L = _triangulate(P, c, frame_idx, landmark_idx, n_landmarks)
        depth = np.einsum("ni,ni->n", L[landmark_idx] - c[frame_idx], d)
        if np.median(depth) < 0:
            c, depth = -c, -depth
        scale = np.median(np.abs(depth))
        weight = 1.0 / np.maximum(np.abs(depth) / scale, 0.05) ** 2
    return c


def _structure_centres(c_k: np.ndarray, R_body_camera: np.ndarray) -> np.ndarray | None:
    """A structure's camera centres (first camera's frame, up to scale) in body-0 axes, as
    :func:`_camera_centres` gives them (``ĉ_0 = 0``, ``|ĉ| = 1``); None without a path."""
    c = (c_k - c_k[0]) @ R_body_camera.T
    norm = float(np.linalg.norm(c))
    if not np.isfinite(norm) or norm < 1e-9:
        return None
    return c / norm


def _reduced_system(
    P: np.ndarray, frame_idx: np.ndarray, landmark_idx: np.ndarray, n_landmarks: int, K: int
) -> np.ndarray:
    """Normal matrix over ``ĉ_1..ĉ_{K-1}`` after eliminating the landmarks (Schur)."""
    reduced = np.zeros((3 * K, 3 * K))
    H = np.zeros((3 * K, 3))
    for j in range(n_landmarks):
        sel = np.flatnonzero(landmark_idx == j)
        H[:] = 0.0
        for n in sel:
            k = frame_idx[n]
            reduced[3 * k : 3 * k + 3, 3 * k : 3 * k + 3] += P[n]
            H[3 * k : 3 * k + 3] -= P[n]
        reduced -= H @ np.linalg.solve(P[sel].sum(axis=0) + 1e-12 * np.eye(3), H.T)
    return reduced[3:, 3:]  # gauge: ĉ_0 = 0


def _triangulate(
    P: np.ndarray, c: np.ndarray, frame_idx: np.ndarray, landmark_idx: np.ndarray, n: int
) -> np.ndarray:
    """Least-squares landmark positions (n, 3) given camera centres."""
    L = np.zeros((n, 3))
    for j in range(n):
        sel = np.flatnonzero(landmark_idx == j)
        rhs = np.einsum("nij,nj->i", P[sel], c[frame_idx[sel]])
        L[j] = np.linalg.solve(P[sel].sum(axis=0) + 1e-12 * np.eye(3), rhs)
    return L


def _observations(
    frames: Sequence[FeatureFrame], min_length: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int] | None:
    """Observations of tracks seen at least ``min_length`` times in the window."""
    ids = np.concatenate([f.track_ids for f in frames])
    which = np.concatenate([np.full(len(f), i) for i, f in enumerate(frames)])
    xy = np.concatenate([f.xy for f in frames])
    uniq, inverse, counts = np.unique(ids, return_inverse=True, return_counts=True)
    # the longest tracks carry the most parallax; a few dozen pin the unknowns down
    enough = counts >= max(min_length, 3)
    longest = np.argsort(-counts, kind="stable")[:_MAX_INIT_LANDMARKS]
    chosen = np.zeros(len(uniq), bool)
    chosen[longest] = True
    keep = (enough & chosen)[inverse]
    if not keep.any():
        return None
    used, landmark = np.unique(inverse[keep], return_inverse=True)
    if len(used) < 8:
        return None
    return which[keep], landmark, xy[keep], len(used)


def _velocity_rows(
    velocities: Sequence[VelocityMeasurement],
    frames: Sequence[FeatureFrame],
    Rk: np.ndarray,
    dvk: np.ndarray,
) -> list[tuple[int, np.ndarray]]:
    """(keyframe, ``ΔR_k v − Δv_k``) for velocity measurements within 25 ms of a keyframe."""
    out: list[tuple[int, np.ndarray]] = []
    if not velocities:
        return out
    times = np.array([v.t_ns for v in velocities])
    for k, f in enumerate(frames):
        j = int(np.argmin(np.abs(times - f.t_ns)))
        if abs(times[j] - f.t_ns) < 25_000_000:
            out.append((k, Rk[k] @ velocities[j].v_body - dvk[k]))
    return out
