"""Movers tracked across radar frames: velocities where one pair's Doppler leaves them unknown."""

from __future__ import annotations

import numpy as np

from shared.geometry import se3, static_flow
from shared.labels import LabelPair
from supervision import SupervisionConfig, evaluate_shard, label_log
from supervision.config import TrackConfig
from supervision.motion import radius_clusters
from supervision.tracking import MoverFrame, track_velocities, tracked_pairs
from tests.supervision.drives import Drive

DT = 0.1
V_EGO = np.array([10.0, 0.0, 0.0])  # world = radar axes at t = 0: x forward, y left
SHAPE = np.array([[0.0, 0, 0], [1.5, 0.1, 0], [-1.5, 0.1, 0], [0.8, -0.6, 0.3], [-0.8, -0.6, 0.3]])


def _car_points(k: int, start: np.ndarray, v: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """World points of a car at frame ``k``: a few of its surface points, each frame a subset
    with 0.2 m of scatter (the radar sees other parts of it from frame to frame)."""
    keep = rng.permutation(len(SHAPE))[:4]
    return start + v * k * DT + SHAPE[keep] + rng.normal(0, 0.2, (4, 3)) * [1, 1, 0.2]


def _frame(k: int, cars: list[tuple[np.ndarray, np.ndarray]], seed: int) -> MoverFrame:
    rng = np.random.default_rng(seed * 100 + k)
    ego = V_EGO * k * DT
    pts = np.vstack([_car_points(k, s, v, rng) for s, v in cars])
    vel = np.vstack([np.tile(v, (4, 1)) for _, v in cars])
    u = (pts - ego) / np.linalg.norm(pts - ego, axis=1)[:, None]
    v_r = np.einsum("ni,ni->n", u, vel - V_EGO)  # + = receding
    doppler = v_r + u @ V_EGO
    return MoverFrame(k * DT, pts, u, doppler, radius_clusters(pts, 2.5))


EXACT = TrackConfig(enabled=True, vr_sigma_mps=0.05)  # the synthetic Doppler is exact


def _exact(**fields: float) -> TrackConfig:
    return EXACT.model_copy(update=fields)


ONCOMING = (np.array([25.0, -4.0, 0.0]), np.array([-12.0, 0.0, 0.0]))
CROSSING = (np.array([30.0, 15.0, 0.0]), np.array([0.0, -8.0, 0.0]))


def test_a_car_passing_beside_the_ego_gets_its_velocity_from_the_track() -> None:
    frames = [_frame(k, [ONCOMING], seed=1) for k in range(12)]
    fits = track_velocities(frames, EXACT)
    for k in (2, 6, 9):
        assert fits[k].velocity.shape == (1, 3)
        np.testing.assert_allclose(fits[k].velocity[0], ONCOMING[1], atol=0.3)
        assert fits[k].std[0] < 0.5
        assert fits[k].residual[0] < 0.01  # exact Doppler


def test_two_movers_each_keep_their_own_velocity() -> None:
    frames = [_frame(k, [ONCOMING, CROSSING], seed=2) for k in range(10)]
    velocity = track_velocities(frames, EXACT)[5].velocity
    cents = frames[5].centroids()
    for start, v in (ONCOMING, CROSSING):
        mine = int(np.argmin(np.linalg.norm(cents - (start + v * 5 * DT), axis=1)))
        np.testing.assert_allclose(velocity[mine], v, atol=0.3)


def test_a_track_shorter_than_min_frames_or_cut_by_a_break_is_left_unsolved() -> None:
    frames = [_frame(k, [ONCOMING], seed=3) for k in range(2)]
    for fit in track_velocities(frames, _exact(min_frames=3)):
        assert np.isnan(fit.velocity).all()
        assert np.isinf(fit.std).all()
    linked = [_frame(k, [ONCOMING], seed=3) for k in range(6)]
    cut = [*linked[:3], MoverFrame(**{**linked[3].__dict__, "link": False}), *linked[4:]]
    fits = track_velocities(cut, _exact(min_frames=4, window=3))
    assert all(np.isinf(f.std).all() for f in fits)  # 3 frames on each side of the break
    fits = track_velocities(linked, _exact(min_frames=4, window=3))
    assert all(np.isfinite(f.std).all() for f in fits)


def _pair(k: int, optical_on_first: bool) -> tuple[LabelPair, np.ndarray, np.ndarray]:
    """A pair whose movers' labels are radial only (the Doppler's), with its poses."""
    frame = _frame(k, [ONCOMING], seed=4)
    T1, T2 = se3(np.eye(3), V_EGO * k * DT), se3(np.eye(3), V_EGO * (k + 1) * DT)
    static = np.array([[20.0, 8.0, 0.5], [35.0, -9.0, 1.0]]) - V_EGO * k * DT
    xyz = np.vstack([frame.points - V_EGO * k * DT, static])
    u = xyz / np.linalg.norm(xyz, axis=1)[:, None]
    v_r = np.append(frame.doppler - u[:4] @ V_EGO, -(u[4:] @ V_EGO))
    pc = np.column_stack([xyz, v_r, np.zeros(6)]).astype(np.float32)
    T_21 = np.linalg.inv(T2) @ T1
    rigid = static_flow(T_21, xyz)
    dynamic = np.arange(6) < 4
    radial = rigid.copy()
    radial[:4] += u[:4] * (v_r[:4] + u[:4] @ V_EGO)[:, None] * DT
    optical = np.zeros(6, bool)
    optical[0] = optical_on_first
    pair = LabelPair(
        t1_ns=round(k * DT * 1e9), t2_ns=round((k + 1) * DT * 1e9), pc1=pc, pc2=pc,
        T_21=T_21, K=np.eye(3), T_cam_radar=np.eye(4), confidence=1.0, flags=0,
        static_flow=rigid.astype(np.float32), dynamic=dynamic, dynamic_valid=np.ones(6, bool),
        dynamic_flow=np.where(dynamic[:, None], radial, np.nan).astype(np.float32),
        dynamic_flow_valid=dynamic.copy(), optical_flow=np.zeros((6, 2), np.float32),
        optical_flow_valid=optical, point_confidence=np.full(6, 0.3, np.float32),
    )  # fmt: skip
    return pair, T1, T2


def drive_pairs(
    optical_on_first: bool, n: int = 10
) -> tuple[list[LabelPair], np.ndarray, np.ndarray, np.ndarray]:
    """``n`` consecutive pairs of the test scene, their poses (T1, T2) and radar velocities."""
    built = [_pair(k, optical_on_first) for k in range(n)]
    T1 = np.array([b[1] for b in built])
    T2 = np.array([b[2] for b in built])
    return [b[0] for b in built], T1, T2, np.tile(V_EGO, (n, 1))


def test_tracked_pairs_give_movers_without_an_optical_target_their_true_flow() -> None:
    pairs, T1, T2, v = drive_pairs(optical_on_first=True)
    out = tracked_pairs(pairs, T1, T2, v, EXACT, radius_m=2.5)
    old, new = pairs[8], out[8]  # the car 7 m ahead, 4 m to the right: 28° off the ray
    xyz = old.pc1[:, :3].astype(np.float64)
    true = static_flow(old.T_21, xyz)[:4] + ONCOMING[1] * DT  # a translating car
    err_old = np.linalg.norm(old.dynamic_flow[1:4] - true[1:4], axis=1)
    err_new = np.linalg.norm(new.dynamic_flow[1:4] - true[1:4], axis=1)
    assert err_old.min() > 0.4
    assert err_new.max() < 0.06
    np.testing.assert_array_equal(new.dynamic_flow[0], old.dynamic_flow[0])  # optical target
    np.testing.assert_array_equal(new.static_flow, old.static_flow)
    assert np.isnan(new.dynamic_flow[4:]).all()  # static points untouched
    assert (new.point_confidence[1:4] > 0.5).all()
    assert new.point_confidence[0] == 0.3
    every = tracked_pairs(
        pairs,
        T1,
        T2,
        v,
        _exact(optical_min_speed_mps=5.0),
        radius_m=2.5,
    )
    assert np.linalg.norm(every[8].dynamic_flow[0] - true[0]) < 0.06


def test_label_log_with_tracks_changes_only_movers_without_an_optical_target(
    drive: Drive,
) -> None:
    on = SupervisionConfig(flow_preset="fast")  # tracks on by default
    off = SupervisionConfig(flow_preset="fast", track=TrackConfig(enabled=False))
    assert on.config_hash() != off.config_hash()
    base = label_log(drive.mcap, drive.trajectory(), off)
    tracked = label_log(drive.mcap, drive.trajectory(), on)
    a, b = base.arrays, tracked.arrays
    for key in ("static_flow", "dynamic", "optical_flow_valid", "pair_T_21"):
        np.testing.assert_array_equal(a[key], b[key])
    changed = ~np.all(np.nan_to_num(a["dynamic_flow"]) == np.nan_to_num(b["dynamic_flow"]), axis=1)
    assert changed.any()
    assert not (changed & ~a["dynamic"]).any()
    assert not (changed & a["optical_flow_valid"]).any()
    before, after = evaluate_shard(base, drive.truth), evaluate_shard(tracked, drive.truth)
    for key in ("static_epe_m", "mask_precision", "mask_recall", "optical_epe_px"):
        assert after[key] == before[key]
    # the walkers of this 2.5 s drone drive are not where tracks help (BENCHMARKS.md,
    # "Pseudo-labels of tracked movers"): their labels stay of the same order
    assert after["dynamic_epe_m"] <= 2 * before["dynamic_epe_m"]


def _reference_fit(
    U: np.ndarray, d: np.ndarray, tau: np.ndarray, M: np.ndarray, s: TrackConfig
) -> tuple[np.ndarray, float, float]:
    """The fit as e53f274 wrote it (every pass's normal equations built in full)."""
    from supervision.tracking import REWEIGHTS, _huber

    sv, sc, sz = s.vr_sigma_mps, s.centroid_sigma_m, s.vertical_sigma_mps
    wd, wc = np.full(len(d), sv**-2), np.full(M.shape, sc**-2)
    x, A = np.zeros(6), np.eye(6)
    rd = rc = np.zeros(0)
    for it in range(REWEIGHTS + 1):
        A = np.zeros((6, 6))
        A[3:, 3:] = (U * wd[:, None]).T @ U
        A[:3, :3] = np.diag(wc.sum(axis=0))
        A[:3, 3:] = A[3:, :3] = np.diag(tau @ wc)
        A[3:, 3:] += np.diag((tau**2) @ wc)
        A[5, 5] += sz**-2
        A += 1e-9 * np.eye(6)
        b = np.concatenate([(wc * M).sum(axis=0), U.T @ (wd * d) + tau @ (wc * M)])
        x = np.linalg.solve(A, b)
        rd = (U @ x[3:] - d) / sv
        rc = (x[:3] + tau[:, None] * x[3:] - M) / sc
        if it < REWEIGHTS:
            wd = sv**-2 * _huber(rd)
            if s.robust_centroids:
                wc = sc**-2 * _huber(rc)
    chi2 = float(np.sum(wd * sv**2 * rd**2) + np.sum(wc * sc**2 * rc**2) + (x[5] / sz) ** 2)
    cov = np.linalg.inv(A)[3:, 3:] * max(1.0, chi2 / max(len(d) + M.size + 1 - 6, 1))
    rms = float(np.sqrt(np.mean((rd * sv) ** 2)))
    return x[3:], float(np.sqrt(max(np.linalg.eigvalsh(cov).max(), 0.0))), rms


def _reference_velocities(frames: list[MoverFrame], s: TrackConfig) -> list[tuple[np.ndarray, ...]]:
    """track_velocities as e53f274 wrote it: every cluster solved afresh in both passes."""
    from supervision.tracking import _associate, _clusters, _members, _single_frame

    cents = [f.centroids() for f in frames]
    groups = [_clusters(f, len(c)) for f, c in zip(frames, cents, strict=True)]
    vel = [_single_frame(g, s) for g in groups]
    out: list[tuple[np.ndarray, ...]] = []
    for _ in range(2):
        nxt = [
            _associate(cents[k], cents[k + 1], vel[k], vel[k + 1],
                       frames[k + 1].t_s - frames[k].t_s, s.gate_m)
            if frames[k + 1].link else {}
            for k in range(len(frames) - 1)
        ]  # fmt: skip
        prv = [{j: i for i, j in m.items()} for m in nxt]
        out = []
        for k, frame in enumerate(frames):
            v = np.full((len(cents[k]), 3), np.nan)
            sd, r = np.full(len(cents[k]), np.inf), np.full(len(cents[k]), np.inf)
            for c in range(len(cents[k])):
                mem = _members(k, c, nxt, prv, s.window)
                if len(mem) < s.min_frames:
                    continue
                v[c], sd[c], r[c] = _reference_fit(
                    np.concatenate([groups[j][cj][0] for j, cj in mem]),
                    np.concatenate([groups[j][cj][1] for j, cj in mem]),
                    np.array([frames[j].t_s - frame.t_s for j, _ in mem]),
                    np.array([cents[j][cj] for j, cj in mem]),
                    s,
                )
            out.append((v, sd, r))
        vel = [o[0] for o in out]
    return out


def test_fits_not_solved_again_are_bit_for_bit_those_of_solving_every_cluster_each_pass() -> None:
    cars = [ONCOMING, CROSSING, (np.array([12.0, 6.0, 0.0]), np.array([4.0, 1.0, 0.0]))]
    frames = [_frame(k, cars, seed=5) for k in range(14)]
    frames[7] = MoverFrame(**{**frames[7].__dict__, "link": False})  # a break in the tracks
    noisy = TrackConfig(enabled=True, gate_m=1.0)  # loose Doppler, tight gate: links change
    for settings in (EXACT, noisy, noisy.model_copy(update={"robust_centroids": True})):
        fits = track_velocities(frames, settings)
        reference = _reference_velocities(frames, settings)
        assert any(np.isfinite(f.std).any() for f in fits)
        for fit, (v, sd, r) in zip(fits, reference, strict=True):
            np.testing.assert_array_equal(fit.velocity, v)
            np.testing.assert_array_equal(fit.std, sd)
            np.testing.assert_array_equal(fit.residual, r)
