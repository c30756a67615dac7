"""Movers tracked across radar frames: a velocity for the points the camera gives no flow.

A mover outside the camera's view has only its radial velocity in one pair, so its tangential
motion is unknown there. Over several frames it is not: the object's cluster moves, and the
directions from which the radar sees it turn (a car passing beside the ego sweeps tens of
degrees of azimuth in a few frames). The labeler is offline, so each frame may use later frames.

Per frame the dynamic points are clustered (radius clusters in the world frame); clusters are
associated frame to frame by their predicted centroids; then each cluster's world velocity is
fitted over the frames of its track within ``window`` frames either side, assuming constant
velocity: every point's Doppler row ``û_w · v = v_r + û_w · v_radar_w`` and every frame's
centroid row ``m_j = p + v (t_j - t_k)``, with a prior toward no vertical motion, reweighted
twice against outliers (a centroid that jumps when the radar sees another face of the object).
The fit's velocity std, scaled by its residuals, is each label's uncertainty.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from shared.labels import LabelPair
from supervision.config import TrackConfig
from supervision.dynamic import (
    PairGeometry,
    displacement_confidence,
    flow_from_displacement,
    with_own_radial,
)
from supervision.motion import radius_clusters

REWEIGHTS = 2  # robust passes after the first solve
HUBER_K = 2.0  # residuals beyond k sigma get weight k sigma / |r|


@dataclass(frozen=True, eq=False)
class MoverFrame:
    """One radar frame's dynamic points in the world frame.

    ``rays`` are unit directions from the radar (world), ``doppler`` each point's
    ``v_r + û · v_radar`` (m/s: the object's world velocity along the ray, + = receding),
    ``labels`` the cluster of each point, ``t_s`` the frame's time and ``link`` whether the
    frame directly follows the previous one (tracks never cross a break).
    """

    t_s: float
    points: np.ndarray
    rays: np.ndarray
    doppler: np.ndarray
    labels: np.ndarray
    link: bool = True

    def centroids(self) -> np.ndarray:
        """(C, 3) mean point of each cluster."""
        n = int(self.labels.max()) + 1 if len(self.labels) else 0
        out = np.zeros((n, 3))
        np.add.at(out, self.labels, self.points)
        return out / np.maximum(np.bincount(self.labels, minlength=n), 1)[:, None]


def _huber(r: np.ndarray) -> np.ndarray:
    """Huber weights of normalised residuals ``r``."""
    a = np.abs(r)
    return np.where(a > HUBER_K, HUBER_K / np.maximum(a, 1e-12), 1.0)


def _fit(
    U: np.ndarray, d: np.ndarray, tau: np.ndarray, M: np.ndarray, settings: TrackConfig
) -> _Solved | None:
    """Robust weighted least squares of the object's position at the reference time and its
    velocity from the Doppler rows ``U v = d`` (rays (n, 3), values (n,)) and the centroid rows
    ``p + tau_j v = M_j`` ((f,), (f, 3)), with the vertical prior (None: singular).

    Only the Doppler rows are reweighted (unless ``robust_centroids``): a centroid that
    contradicts the Doppler is the evidence against a velocity the Doppler of a walker's
    limbs, seen from a moving radar, would otherwise invent. The centroid rows' sums do not
    change between passes unless they are reweighted too, so they are taken once (the same
    arithmetic, in the same order, as taking them each pass).
    """
    sv, sc, sz = settings.vr_sigma_mps, settings.centroid_sigma_m, settings.vertical_sigma_mps
    robust = settings.robust_centroids
    wd = np.full(len(d), sv**-2)
    wc = np.full(M.shape, sc**-2)
    eps = 1e-9 * np.eye(6)
    cent = _centroid_terms(tau, M, wc)
    x = np.zeros(6)
    A = np.eye(6)
    rd = rc = np.zeros(0)
    for it in range(REWEIGHTS + 1):
        if robust and it:
            cent = _centroid_terms(tau, M, wc)
        diag_c, diag_t, diag_t2, sum_c, sum_t = cent
        A = np.zeros((6, 6))
        A[3:, 3:] = (U * wd[:, None]).T @ U
        A[:3, :3] = diag_c
        A[:3, 3:] = A[3:, :3] = diag_t
        A[3:, 3:] += diag_t2
        A[5, 5] += sz**-2
        A += eps
        b = np.concatenate([sum_c, U.T @ (wd * d) + sum_t])
        try:
            x = np.linalg.solve(A, b)
        except np.linalg.LinAlgError:
            return None
        rd = (U @ x[3:] - d) / sv
        if it < REWEIGHTS:
            wd = sv**-2 * _huber(rd)
            if robust:
                rc = (x[:3] + tau[:, None] * x[3:] - M) / sc
                wc = sc**-2 * _huber(rc)
    rc = (x[:3] + tau[:, None] * x[3:] - M) / sc
    return _Solved(x, A, rd, rc, wd, wc, len(d), M.size)


def _centroid_terms(tau: np.ndarray, M: np.ndarray, wc: np.ndarray) -> tuple[np.ndarray, ...]:
    """The centroid rows' parts of the normal equations (diagonals and right-hand sides)."""
    return (
        np.diag(wc.sum(axis=0)),
        np.diag(tau @ wc),
        np.diag((tau**2) @ wc),
        (wc * M).sum(axis=0),
        tau @ (wc * M),
    )


@dataclass(frozen=True, eq=False)
class _Solved:
    """What one fit's last pass left: the solution, its normal matrix, the normalised
    residuals and the weights; :meth:`stats` turns them into the fit's velocity, its std and
    the Doppler RMS (taken only for the fits that are kept)."""

    x: np.ndarray
    A: np.ndarray
    rd: np.ndarray
    rc: np.ndarray
    wd: np.ndarray
    wc: np.ndarray
    n_doppler: int
    n_centroid: int

    def stats(self, settings: TrackConfig) -> tuple[np.ndarray, float, float]:
        """(v, std of v, Doppler RMS)."""
        sv, sc, sz = settings.vr_sigma_mps, settings.centroid_sigma_m, settings.vertical_sigma_mps
        x, rd, rc = self.x, self.rd, self.rc
        chi2 = float(
            np.sum(self.wd * sv**2 * rd**2) + np.sum(self.wc * sc**2 * rc**2) + (x[5] / sz) ** 2
        )
        dof = max(self.n_doppler + self.n_centroid + 1 - 6, 1)
        cov = np.linalg.inv(self.A)[3:, 3:] * max(1.0, chi2 / dof)
        rms = float(np.sqrt(np.mean((rd * sv) ** 2))) if self.n_doppler else np.inf
        std = float(np.sqrt(max(np.linalg.eigvalsh(cov).max(), 0.0)))
        return x[3:], std, rms if np.isfinite(rms) else np.inf


def _associate(
    a: np.ndarray, b: np.ndarray, va: np.ndarray, vb: np.ndarray, dt: float, gate: float
) -> dict[int, int]:
    """Greedy one-to-one matches of centroids ``a`` → ``b`` by the mean of the forward and
    backward prediction errors (velocities ``va``, ``vb``; NaN taken as rest), within ``gate``."""
    if not len(a) or not len(b):
        return {}
    fa = a + np.nan_to_num(va) * dt
    bb = b - np.nan_to_num(vb) * dt
    cost = 0.5 * (
        np.linalg.norm(fa[:, None] - b[None], axis=-1)
        + np.linalg.norm(a[:, None] - bb[None], axis=-1)
    )
    out: dict[int, int] = {}
    for flat in np.argsort(cost, axis=None):
        i, j = np.unravel_index(flat, cost.shape)
        if cost[i, j] > gate:
            break
        if i not in out and j not in out.values():
            out[int(i)] = int(j)
    return out


@dataclass(frozen=True, eq=False)
class TrackFit:
    """One frame's cluster velocities (C, 3, world, m/s), their std (C,) and the RMS (C,) of
    their points' Doppler residuals over the fit (m/s); NaN, inf, inf where unsolved."""

    velocity: np.ndarray
    std: np.ndarray
    residual: np.ndarray


def track_velocities(frames: Sequence[MoverFrame], settings: TrackConfig) -> list[TrackFit]:
    """Per frame, each cluster's world velocity fitted over its track.

    A cluster whose track holds fewer than ``min_frames`` frames in its window is unsolved.
    Two passes: the first associates by each cluster's own Doppler velocity, the second by the
    track fits of the first. A fit of the second pass over the same frames' clusters as the
    first's is the first's (the same rows): it is not solved again, and only the second pass's
    fits are turned into stds and residuals.
    """
    cents = [f.centroids() for f in frames]
    groups = [_clusters(f, len(c)) for f, c in zip(frames, cents, strict=True)]
    vel = [_single_frame(g, settings) for g in groups]
    solved: list[dict[tuple[tuple[int, int], ...], _Solved | None]] = [{} for _ in frames]
    final: list[list[_Solved | bool | None]] = []
    for _ in range(2):
        nxt = [
            _associate(cents[k], cents[k + 1], vel[k], vel[k + 1],
                       frames[k + 1].t_s - frames[k].t_s, settings.gate_m)
            if frames[k + 1].link else {}
            for k in range(len(frames) - 1)
        ]  # fmt: skip
        prv = [{j: i for i, j in m.items()} for m in nxt]
        final = []
        for k, frame in enumerate(frames):
            fits_k: list[_Solved | bool | None] = []
            for c in range(len(cents[k])):
                members = tuple(_members(k, c, nxt, prv, settings.window))
                if len(members) < settings.min_frames:
                    fits_k.append(False)
                    continue
                if members not in solved[k]:
                    U = np.concatenate([groups[j][cj][0] for j, cj in members])
                    d = np.concatenate([groups[j][cj][1] for j, cj in members])
                    tau = np.array([frames[j].t_s - frame.t_s for j, _ in members])
                    M = np.array([cents[j][cj] for j, cj in members])
                    solved[k][members] = _fit(U, d, tau, M, settings)
                fits_k.append(solved[k][members])
            final.append(fits_k)
        vel = [_velocities(fits_k) for fits_k in final]
    return [_track_fit(fits_k, settings) for fits_k in final]


def _velocities(fits: list[_Solved | bool | None]) -> np.ndarray:
    """(C, 3) each cluster's fitted velocity (NaN where unsolved)."""
    v = np.full((len(fits), 3), np.nan)
    for c, fit in enumerate(fits):
        if isinstance(fit, _Solved):
            v[c] = fit.x[3:]
    return v


def _track_fit(fits: list[_Solved | bool | None], settings: TrackConfig) -> TrackFit:
    """One frame's :class:`TrackFit` (False: too short a track; None: a singular fit)."""
    v = np.full((len(fits), 3), np.nan)
    s = np.full(len(fits), np.inf)
    r = np.full(len(fits), np.inf)
    for c, fit in enumerate(fits):
        if isinstance(fit, _Solved):
            v[c], s[c], r[c] = fit.stats(settings)
    return TrackFit(v, s, r)


def _clusters(frame: MoverFrame, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Each cluster's rays (m, 3) and Doppler values (m,), grouped once."""
    order = np.argsort(frame.labels, kind="stable")
    cuts = np.searchsorted(frame.labels[order], np.arange(1, n))
    rays = np.split(frame.rays[order], cuts)
    doppler = np.split(frame.doppler[order], cuts)
    return list(zip(rays, doppler, strict=True))


def _members(
    k: int, c: int, nxt: list[dict[int, int]], prv: list[dict[int, int]], window: int
) -> list[tuple[int, int]]:
    """(frame, cluster) of the track through cluster ``c`` of frame ``k``, ``window`` each side."""
    out = [(k, c)]
    j, cj = k, c
    while j < k + window and j < len(nxt) and cj in nxt[j]:
        cj = nxt[j][cj]
        j += 1
        out.append((j, cj))
    j, cj = k, c
    while j > k - window and j > 0 and cj in prv[j - 1]:
        cj = prv[j - 1][cj]
        j -= 1
        out.append((j, cj))
    return out


def _single_frame(groups: list[tuple[np.ndarray, np.ndarray]], settings: TrackConfig) -> np.ndarray:
    """(C, 3) each cluster's velocity from its own Doppler alone (weak prior: rest sideways)."""
    out = np.zeros((len(groups), 3))
    prior = np.diag([0.2, 0.2, settings.vertical_sigma_mps**-2])  # 0.2 = (2.2 m/s)^-2
    for c, (U, d) in enumerate(groups):
        A = U.T @ U / settings.vr_sigma_mps**2 + prior
        out[c] = np.linalg.solve(A, U.T @ d / settings.vr_sigma_mps**2)
    return out


def mover_frame(
    pair: LabelPair,
    T_w_r1: np.ndarray,
    v_radar: np.ndarray,
    radius_m: float,
    link: bool,
    t0_ns: int = 0,
) -> tuple[MoverFrame, np.ndarray]:
    """The dynamic points of a pair's first frame as a :class:`MoverFrame`, and their indices.

    Its time is in seconds since ``t0_ns`` (the log's first pair): taken from integer
    nanoseconds, so the tracks do not depend on where the clock stood (seconds since the epoch
    in a float64 keep only about 0.24 us).
    """
    idx = np.flatnonzero(pair.dynamic)
    xyz = pair.pc1[idx, :3].astype(np.float64)
    u = xyz / np.maximum(np.linalg.norm(xyz, axis=1), 1e-6)[:, None]
    R = T_w_r1[:3, :3]
    doppler = pair.pc1[idx, 3].astype(np.float64) + u @ v_radar
    points = xyz @ R.T + T_w_r1[:3, 3]
    labels = radius_clusters(points, radius_m)
    return MoverFrame((pair.t1_ns - t0_ns) * 1e-9, points, u @ R.T, doppler, labels, link), idx


def tracked_pairs(
    pairs: Sequence[LabelPair],
    T_w_r1: np.ndarray,
    T_w_r2: np.ndarray,
    v_radar: np.ndarray,
    settings: TrackConfig,
    radius_m: float,
) -> list[LabelPair]:
    """The pairs with the dynamic flow of their tracked movers from the track fit.

    Replaced: the dynamic points without an optical-flow target (and those with one whose
    track is at least ``optical_min_speed_mps`` fast, when set: large image motion) whose
    cluster's fitted displacement over the pair has a std of at most ``max_sigma_m`` (and
    whose points' Doppler it fits to ``max_residual_mps`` RMS, when set). Each keeps its own
    line-of-sight motion (its ``v_r``); its confidence is the camera's own solves' rule
    (:func:`~supervision.dynamic.displacement_confidence` of the std).

    Args:
        pairs: one log's pairs in time order.
        T_w_r1, T_w_r2: (P, 4, 4) world poses of each pair's radar frames.
        v_radar: (P, 3) the radar's velocity at each pair's first frame (own frame).
        settings: the fit's constants.
        radius_m: the cluster radius (the mask's).
    """
    frames, index = [], []
    t0_ns = pairs[0].t1_ns if pairs else 0
    for p, pair in enumerate(pairs):
        link = p > 0 and pairs[p - 1].t2_ns == pair.t1_ns
        f, idx = mover_frame(pair, T_w_r1[p], v_radar[p], radius_m, link, t0_ns)
        frames.append(f)
        index.append(idx)
    fits = track_velocities(frames, settings)
    out = []
    for p, pair in enumerate(pairs):
        fit = fits[p]
        vel = fit.velocity
        idx, labels = index[p], frames[p].labels
        dt = pair.dt
        sigma = fit.std[labels] * dt
        speed = np.linalg.norm(vel[labels], axis=1)
        take = np.isfinite(sigma) & (sigma <= settings.max_sigma_m)
        if settings.max_residual_mps is not None:  # one rigid motion explains the Doppler
            take &= fit.residual[labels] <= settings.max_residual_mps
        camera = pair.optical_flow_valid[idx]
        if settings.optical_min_speed_mps is not None:
            camera &= speed < settings.optical_min_speed_mps
        take &= ~camera
        if not take.any():
            out.append(pair)
            continue
        g = PairGeometry(
            T_w_r1[p], T_w_r2[p], T_w_r1[p], T_w_r2[p], np.eye(3),
            pair.t1_ns, pair.t2_ns, pair.t1_ns, pair.t2_ns, v_radar[p],
        )  # fmt: skip
        xyz = pair.pc1[idx, :3].astype(np.float64)
        D = with_own_radial(g, xyz, pair.pc1[idx, 3].astype(np.float64), vel[labels] * dt)
        tracked = flow_from_displacement(g, xyz, np.nan_to_num(D))
        s = idx[take]
        flow = pair.dynamic_flow.copy()
        flow[s] = tracked[take]
        valid = pair.dynamic_flow_valid.copy()
        valid[s] = True
        conf = pair.point_confidence.copy()
        conf[s] = displacement_confidence(sigma[take])
        out.append(
            replace(pair, dynamic_flow=flow, dynamic_flow_valid=valid, point_confidence=conf)
        )
    return out
