"""The growing factor graph of the smoother, with explicit landmarks, and its causal solver.

Each feature track becomes a landmark variable ``L(j)`` once it has been seen from enough
keyframes with enough parallax to triangulate well; from then on every observation adds one
robust (Huber) projection factor, so the graph only ever grows (no factor is replaced). Tracks
longer than ``max_track_length`` are split into a new landmark, which bounds the cliques a long
track would create. A track that never triangulates (far away, or seen while standing still) is
not used.

The causal pass is a fixed-lag smoother solved by Levenberg–Marquardt (gtsam's
``BatchFixedLagSmoother``): its damping copes with the weak scale of the first seconds, where
an undamped incremental solver (ISAM2) can run away. Every factor is also kept, and the
estimate of every variable as it leaves the window, for the hindsight solve of the whole log.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, L, V, X

from odometry.vio.anchor import ANCHOR_AFTER_S, past_solve, velocity_prior
from odometry.vio.divergence import MAX_SPEED_MS, runaway
from odometry.vio.params import VioParams
from odometry.vio.records import FeatureFrame
from odometry.vio.triangulation import triangulate_indexed

_LANDMARK_PRIOR_SIGMA_M = 1e3  # keeps a landmark determinate if all its views go bad
# An indeterminate causal window step (a landmark left with views that carry no information,
# a keyframe whose marginal is ill-conditioned) is solved again with a weak prior on every
# state the window holds, at its estimate, before the window restarts; the sigmas are these
# times (0.1 rad, 1 m) per pose, 1 m/s per velocity, (0.1 m/s², 0.01 rad/s) per bias and 10 m
# per landmark. Chosen on development drives (urban-car 11-13, smoke 0.5, vibrating, 60 s):
# at 1 every indeterminate step solved (no restart left), at 10 most still failed. The
# paper's setting only: the hindsight sweep restarts as before (its bytes are unchanged).
CAUSAL_STEADYING_SCALE = 1.0


@dataclass(eq=False)
class _Track:
    """Observations of a track not yet (or no longer) bound to a landmark (as indices into
    the graph's observation store, :class:`_Observations`), and its landmark."""

    views: list[int] = field(default_factory=list)
    landmark: int | None = None
    observations: int = 0  # of the current landmark
    last_s: float = 0.0  # when the current landmark was last seen
    causal: bool = True  # whether the causal window solves the current landmark


class _Observations:
    """Every keyframe's feature observations, in one growing pair of arrays: a pending track
    names its views by index, so the pending tracks' views are gathered by one indexing of
    these arrays instead of an array built from thousands of small ones at every keyframe."""

    def __init__(self) -> None:
        self.xy = np.zeros((1024, 2))
        self.key = np.zeros(1024, np.int64)
        self.size = 0

    def add(self, k: int, xy: np.ndarray) -> int:
        """Store keyframe ``k``'s observations ``xy`` (N, 2); the index of the first."""
        start, end = self.size, self.size + len(xy)
        if end > len(self.key):
            grown = max(end, 2 * len(self.key))
            self.xy = np.concatenate([self.xy, np.zeros((grown - len(self.key), 2))])
            self.key = np.concatenate([self.key, np.zeros(grown - len(self.key), np.int64)])
        self.xy[start:end] = xy
        self.key[start:end] = k
        self.size = end
        return start


class VisualInertialGraph:
    """Factors and values waiting for the next smoother step, plus every factor ever added."""

    def __init__(self, params: VioParams, T_body_camera: np.ndarray) -> None:
        self.params = params
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(params.window_iterations)
        self.smoother = gtsam.BatchFixedLagSmoother(params.window_s, lm)
        self.factors: list[gtsam.NonlinearFactor] = []  # every factor ever added, in order
        self.new_factors = gtsam.NonlinearFactorGraph()
        self.new_values = gtsam.Values()
        self.timestamps: dict[int, float] = {}
        self.values = gtsam.Values()  # latest estimate of every variable ever added
        self.now_s = 0.0
        self.key_times: dict[int, float] = {}  # keyframe index -> seconds
        self.latest = 0
        self.key_ns: dict[int, int] = {}  # keyframe index -> capture time
        self.restarts = 0
        self.causal_from_s = -np.inf
        self.T_body_camera = np.asarray(T_body_camera, float)
        self.body_P_camera = gtsam.Pose3(self.T_body_camera)
        self.calibration = gtsam.Cal3_S2(1.0, 1.0, 0.0, 0.0, 0.0)
        base = gtsam.noiseModel.Isotropic.Sigma(2, params.feature_sigma)
        huber = gtsam.noiseModel.mEstimator.Huber.Create(1.345)
        self.feature_noise = gtsam.noiseModel.Robust.Create(huber, base)
        self.landmark_prior = gtsam.noiseModel.Isotropic.Sigma(3, _LANDMARK_PRIOR_SIGMA_M)
        self.tracks: dict[int, _Track] = {}
        self.observations = _Observations()
        self._cameras_at: dict[int, tuple[np.ndarray, np.ndarray]] = {}  # k -> (pose, camera)
        self.landmark_factors: dict[int, list[int]] = {}  # landmark -> indices in factors
        self.landmark_views: dict[int, list[tuple[int, np.ndarray]]] = {}  # -> (keyframe, xy)
        self.velocity_records: list[tuple[int, np.ndarray, np.ndarray, np.ndarray]] = []
        self.n_landmarks = 0
        self.window_landmarks: set[int] = set()  # landmarks the causal window was given
        self.n_projections = 0
        self.window_outliers: set[int] = set()  # landmarks the window rejected
        self.runaways = 0  # causal window restarts after a runaway solve
        self.steadied = 0  # indeterminate causal steps solved again with weak priors
        self._to_remove: list[int] = []  # the window's factor slots to remove at its next step
        self.anchors = 0  # velocity anchors from a solve of all past factors (anchor.py)
        self._anchored_s = -np.inf
        self._anchor_values: gtsam.Values | None = None

    def add(self, factor: gtsam.NonlinearFactor, causal: bool = True) -> None:
        """Queue a factor for the whole-log solve and, if ``causal``, for the next window step."""
        if causal:
            self.new_factors.add(factor)
        self.factors.append(factor)

    def insert(self, key: int, value: Any, t_s: float) -> None:
        """Queue a new variable stamped ``t_s`` (seconds since the first keyframe)."""
        self.new_values.insert(key, value)
        self.timestamps[key] = t_s

    def observe(self, k: int, t_s: float, frame: FeatureFrame, poses: dict[int, np.ndarray]) -> int:
        """Add keyframe ``k``'s observations; ``poses`` maps keyframes to current T_world_body.

        Returns the number of observations that went into the graph as factors.
        """
        p = self.params
        used = 0
        self.now_s = t_s
        self.key_times[k] = t_s
        self.key_ns[k] = frame.t_ns
        self.latest = k
        stale = t_s - 0.5 * p.window_s  # a landmark unseen this long may leave the window
        # in frame order: a pending track to try, or (landmark, xy, causal) to project
        actions: list[_Track | tuple[int, np.ndarray, bool]] = []
        view = self.observations.add(k, frame.xy)
        tracks, stamps = self.tracks, self.timestamps
        longest, shortest = p.max_track_length, p.min_track_length
        for tid, xy in zip(frame.track_ids.tolist(), frame.xy, strict=True):
            track = tracks.get(tid)
            if track is None:  # (not setdefault: that would build a track for every feature)
                track = tracks[tid] = _Track()
            if track.landmark is not None and (
                track.observations >= longest or (track.causal and track.last_s < stale)
            ):
                track.landmark, track.observations = None, 0  # split: a fresh landmark
                track.views = []
            if track.landmark is not None:
                actions.append((track.landmark, xy, track.causal))
                track.observations += 1
                track.last_s = t_s
                if track.causal:
                    stamps[L(track.landmark)] = t_s
                used += 1
                view += 1
                continue
            track.views.append(view)
            view += 1
            if len(track.views) > longest:
                del track.views[0]
            if len(track.views) >= shortest:
                actions.append(track)
        trying = [a for a in actions if isinstance(a, _Track)]
        points, windowed = self._triangulated(trying, poses)
        tried = iter(zip(points, windowed, strict=True))
        for action in actions:
            if isinstance(action, _Track):
                point, recent = next(tried)
                if point is not None:  # (most pending tracks do not triangulate yet)
                    used += self._try_landmark(action, point, recent)
            else:
                self._project(action[0], k, action[1], action[2])
        return used

    def _triangulated(
        self, tracks: list[_Track], poses: dict[int, np.ndarray]
    ) -> tuple[list[np.ndarray | None], list[tuple[np.ndarray, bool]]]:
        """Each pending track's triangulation from all its views (None: not well conditioned)
        and which of its views are still inside the causal window (and after its last
        restart), with whether those alone triangulate well (asked only of the tracks whose
        every view triangulated). All tracks are solved together from one array of the
        cameras of the keyframes they were seen from, each camera pose computed once."""
        if not tracks:
            return [], []
        views = np.fromiter(itertools.chain.from_iterable(t.views for t in tracks), np.int64)
        keys, xy = self.observations.key[views], self.observations.xy[views]
        frames, cameras, rows = self._cameras(keys, lambda j: self._camera(j, poses[j]))
        lengths = np.fromiter((len(t.views) for t in tracks), np.int64, len(tracks))
        points = triangulate_indexed(cameras, rows, lengths, xy, self.params)
        oldest = max(self.now_s - 0.8 * self.params.window_s, self.causal_from_s)
        recent_frames = np.array([self.key_times[int(j)] >= oldest for j in frames])
        recent_views = recent_frames[rows]
        track_of_view = np.repeat(np.arange(len(tracks)), lengths)
        counts = np.bincount(track_of_view, weights=recent_views, minlength=len(tracks))
        asked = np.array([p is not None for p in points]) & (counts >= 2)
        ask = np.flatnonzero(asked)
        take = asked[track_of_view] & recent_views
        solved = triangulate_indexed(
            cameras, rows[take], counts[ask].astype(int), xy[take], self.params
        )
        good = [False] * len(tracks)
        for i, point in zip(ask, solved, strict=True):
            good[i] = point is not None
        ends = np.cumsum(lengths).tolist()
        recent = [recent_views[a:b] for a, b in zip([0, *ends[:-1]], ends, strict=True)]
        return points, list(zip(recent, good, strict=True))

    def _camera(self, k: int, T_world_body: np.ndarray) -> np.ndarray:
        """``T_world_camera`` of keyframe ``k`` at pose ``T_world_body``, kept while the pose
        is the same array (the smoother hands a new array when it moves a keyframe, and
        changes none in place): most pending views are of keyframes the window let go."""
        known = self._cameras_at.get(k)
        if known is None or known[0] is not T_world_body:
            known = (T_world_body, T_world_body @ self.T_body_camera)
            self._cameras_at[k] = known
        return known[1]

    def _project(self, landmark: int, k: int, xy: np.ndarray, causal: bool) -> None:
        self.landmark_factors.setdefault(landmark, []).append(len(self.factors))
        self.landmark_views.setdefault(landmark, []).append((k, np.asarray(xy, float)))
        self.add(
            gtsam.GenericProjectionFactorCal3_S2(
                xy,
                self.feature_noise,
                X(k),
                L(landmark),
                self.calibration,
                False,
                False,
                self.body_P_camera,
            ),
            causal,
        )
        self.n_projections += 1

    def _try_landmark(
        self, track: _Track, point: np.ndarray | None, windowed: tuple[np.ndarray, bool]
    ) -> int:
        """Bind a pending track to a new landmark at ``point`` (its triangulation from its
        views; None: not well conditioned). Every view goes to the whole-log solve; the causal
        window gets the landmark only if its views inside the window (``windowed``: which
        views, and whether they triangulate well by themselves, :meth:`_windowed`) do (else
        it would be nearly indeterminate there)."""
        if point is None:
            return 0
        recent, causal = windowed
        j = self.n_landmarks
        self.n_landmarks += 1
        if causal:
            self.insert(L(j), point, self.now_s)
            self.window_landmarks.add(j)
        self.values.insert(L(j), point)
        self.landmark_factors[j] = [len(self.factors)]
        self.add(gtsam.PriorFactorPoint3(L(j), point, self.landmark_prior), causal)
        store = self.observations
        for view, inside in zip(track.views, recent.tolist(), strict=True):
            self._project(j, int(store.key[view]), store.xy[view], causal and inside)
        n = len(track.views)
        track.landmark, track.observations, track.last_s = j, n, self.now_s
        track.causal = causal
        track.views = []
        return n

    def update(self) -> gtsam.Values:
        """Run one smoother step with everything queued; the window's estimate.

        If the window's linear system turns out indeterminate (a degenerate stretch), the
        causal setting first solves the step again with weak priors on the window's states
        (:meth:`_steadied`); otherwise, or if that fails too, the smoother restarts from the
        newest keyframe with loose priors; its landmarks go on in the whole-log graph only,
        so nothing measured is lost for the final solve.
        """
        self.values.insert_or_assign(self.new_values)
        remove, self._to_remove = self._to_remove, []
        try:
            self.smoother.update(self.new_factors, self.new_values, self.timestamps, remove)  # type: ignore[arg-type]
        except RuntimeError:
            if not (self.params.causal_output and self._steadied()):
                self._restart()
        self.new_factors = gtsam.NonlinearFactorGraph()
        self.new_values = gtsam.Values()
        self.timestamps = {}
        estimate = self.smoother.calculateEstimate()
        if self.params.causal_output and self._ran_away(estimate):
            estimate = self._reinitialise()
        self.values.insert_or_assign(estimate)
        if self.params.window_outlier_threshold > 0:
            self._reject_window_outliers(estimate)
        if self.params.causal_output and self.params.window_anchor_interval_s > 0:
            self._anchor(estimate)
        return estimate

    def _anchor(self, estimate: gtsam.Values) -> None:
        """Every ``window_anchor_interval_s`` (from :data:`ANCHOR_AFTER_S` on), solve every
        factor so far as one batch and hold the window's newest velocity to that solve's at the
        next step (:mod:`odometry.vio.anchor`)."""
        p = self.params
        due = self._anchored_s + p.window_anchor_interval_s - 0.5 * p.keyframe_interval_s
        k = self.latest
        if self.now_s < ANCHOR_AFTER_S - 0.5 * p.keyframe_interval_s or self.now_s < due:
            return
        if not estimate.exists(V(k)):
            return
        self._anchored_s = self.now_s
        start = gtsam.Values(self.values)
        if self._anchor_values is not None:  # the last batch solve, then the window's newer one
            start.update(self._anchor_values)
            start.update(estimate)
        full, _ = self.pruned(start, window_only=True)
        self._anchor_values = past_solve(full, start, p.window_anchor_iterations)
        if self._anchor_values is None:
            return
        velocity = self._anchor_values.atVector(V(k))
        self.new_factors.add(velocity_prior(V(k), velocity, p.window_anchor_sigma))
        self.anchors += 1

    def _reject_window_outliers(self, estimate: gtsam.Values) -> None:
        """VINS-Fusion's outlier rejection in the causal window: each landmark the window
        holds whose median reprojection error over its views there, at the window's
        ``estimate``, exceeds ``window_outlier_threshold`` (a feature on a moving object, or a
        mistracked one) has its projection factors removed at the next step, and its track's
        later views stay out of the window; the whole-log graph keeps them all."""
        ids, views = [], []
        solved = estimate.keys()  # a gtsam.Values is no dict: it iterates no keys itself
        for key in solved:
            symbol = gtsam.Symbol(key)
            j = int(symbol.index())
            if symbol.chr() != ord("l") or j in self.window_outliers:
                continue
            seen = [v for v in self.landmark_views.get(j, []) if estimate.exists(X(v[0]))]
            if seen:
                ids.append(j)
                views.append(seen)
        if not ids:
            return
        counts, errors = self._view_errors(estimate, ids, views)
        medians = group_medians(counts, errors)
        bad = {
            j
            for j, m in zip(ids, medians.tolist(), strict=True)
            if m > self.params.window_outlier_threshold
        }
        if not bad:
            return
        self.window_outliers |= bad
        for track in self.tracks.values():
            if track.landmark in bad:
                track.causal = False
        keys = {L(j) for j in bad}
        factors = self.smoother.getFactors()
        for i in range(factors.size()):
            factor = factors.at(i)
            if (
                isinstance(factor, gtsam.GenericProjectionFactorCal3_S2)
                and factor.keys()[1] in keys
            ):
                self._to_remove.append(i)

    def add_velocity(
        self,
        k: int,
        target: np.ndarray,
        gravity_dt: np.ndarray,
        covariance: np.ndarray,
        R_world_body: np.ndarray,
    ) -> None:
        """A measured body velocity at keyframe ``k``: ``R_kᵀ (v_k + g dt) = target``.

        It enters as a prior on the world velocity ``v_k = R_k target − g dt`` with ``R_k`` the
        current attitude estimate (VIO attitude is good to a small fraction of a degree, so the
        coupling to rotation is dropped); the whole-log solve rebuilds it with the swept
        attitude. gtsam's own factor keeps the solver in C++ — a Python factor is called
        from the linearisation threads and slowed the solve by an order of magnitude.
        """
        record = (k, np.asarray(target, float), np.asarray(gravity_dt, float), covariance)
        self.velocity_records.append(record)
        self.new_factors.add(_velocity_prior(*record, R_world_body))

    def pruned(
        self, values: gtsam.Values, window_only: bool = False
    ) -> tuple[gtsam.NonlinearFactorGraph, int]:
        """Every factor except those of landmarks that reproject badly at ``values`` (behind a
        camera, or a median reprojection error over the outlier threshold); also returns how
        many landmarks were left out. A landmark on a moving object or a mistracked feature
        would otherwise pull the whole solution. ``window_only`` also leaves out the landmarks
        the causal window never held or rejected (its factors over the whole past)."""
        drop: set[int] = set()
        ids, counts, errors = self._errors(values)
        medians = group_medians(counts, errors)
        kept = dict(zip(ids, (medians <= self.params.outlier_threshold).tolist(), strict=True))
        for j, idx in self.landmark_factors.items():
            bad = not kept.get(j, False)  # no views, a view not finite, or a bad median
            outside = j not in self.window_landmarks or j in self.window_outliers
            if bad or (window_only and outside):
                drop.update(idx)
        graph = gtsam.NonlinearFactorGraph()
        for i, factor in enumerate(self.factors):
            if i not in drop:
                graph.add(factor)
        for record in self.velocity_records:
            graph.add(_velocity_prior(*record, values.atPose3(X(record[0])).rotation().matrix()))
        removed = sum(1 for idx in self.landmark_factors.values() if idx[0] in drop)
        return graph, removed

    def reprojection_errors(self, values: gtsam.Values) -> dict[int, np.ndarray]:
        """Per landmark, the norm of each of its projection factors' error at ``values`` (in
        the order of ``landmark_views``), as gtsam's factors give it: a point at or behind a
        camera errs by ``2√2`` (their cheirality value), computed for all views at once."""
        ids, counts, err = self._errors(values)
        return dict(zip(ids, np.split(err, np.cumsum(counts)[:-1]), strict=True))

    def _errors(self, values: gtsam.Values) -> tuple[list[int], np.ndarray, np.ndarray]:
        """:meth:`reprojection_errors` flat: the landmarks with views, how many each has, and
        every view's error, landmark after landmark."""
        ids = [j for j, views in self.landmark_views.items() if views]
        if not ids:
            return [], np.zeros(0, int), np.zeros(0)
        counts, err = self._view_errors(values, ids, [self.landmark_views[j] for j in ids])
        return ids, counts, err

    def _view_errors(
        self, values: gtsam.Values, ids: list[int], views: list[list[tuple[int, np.ndarray]]]
    ) -> tuple[np.ndarray, np.ndarray]:
        """How many ``views`` (keyframe, xy) each landmark of ``ids`` has, and each view's
        reprojection error at ``values``, landmark after landmark (as :meth:`_errors`)."""
        counts = np.array([len(v) for v in views])
        frames = np.array([k for v in views for k, _ in v])
        xy = np.array([obs for v in views for _, obs in v])
        points = np.array([values.atPoint3(L(j)) for j in ids])
        used = np.unique(frames)
        T_wc = np.array([values.atPose3(X(int(k))).matrix() for k in used]) @ self.T_body_camera
        at = np.searchsorted(used, frames)
        local = np.einsum(
            "nji,nj->ni", T_wc[at, :3, :3], np.repeat(points, counts, axis=0) - T_wc[at, :3, 3]
        )
        z = local[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            err = np.linalg.norm(local[:, :2] / z[:, None] - xy, axis=1)
        return counts, np.where(z > 0, err, 2.0 * np.sqrt(2.0))

    def retriangulated(self, values: gtsam.Values) -> gtsam.Values:
        """``values`` with every landmark re-triangulated from the poses in ``values`` where it
        is well conditioned there (else kept). The landmarks start where the causal sweep put
        them; where the sweep went astray (a monocular scale run away), the whole-log solve
        would otherwise stay near that start, and :meth:`pruned` would drop good tracks that
        only reproject badly at the sweep's poses."""
        out = gtsam.Values(values)
        kept = [j for j in self.landmark_views if out.exists(L(j))]
        if not kept:
            return out
        keys = np.array([k for j in kept for k, _ in self.landmark_views[j]])
        T_body_camera = self.T_body_camera
        _, cameras, rows = self._cameras(
            keys, lambda k: values.atPose3(X(k)).matrix() @ T_body_camera
        )
        lengths = np.array([len(self.landmark_views[j]) for j in kept])
        xy = np.array([obs for j in kept for _, obs in self.landmark_views[j]])
        points = triangulate_indexed(cameras, rows, lengths, xy, self.params)
        for j, point in zip(kept, points, strict=True):
            if point is not None:
                out.update(L(j), point)
        return out

    def _cameras(
        self, keys: np.ndarray, T_world_camera: Callable[[int], np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The distinct keyframes of ``keys`` (sorted), their ``T_world_camera`` (each asked for
        once) and each key's row in them: the flat camera array of :func:`triangulate_indexed`."""
        frames = np.unique(keys)
        cameras = np.array([T_world_camera(k) for k in frames.tolist()])
        return frames, cameras, np.searchsorted(frames, keys)

    def _ran_away(self, estimate: gtsam.Values) -> bool:
        """Whether the window's solve of the newest keyframe left what a vehicle and its IMU
        can do (:func:`odometry.vio.divergence.runaway`), or moved it from where it was
        queued (the IMU's prediction) faster than a vehicle drives over one keyframe step."""
        k = self.latest
        if not estimate.exists(V(k)) or not self.values.exists(X(k)):
            return False
        if runaway(estimate.atVector(V(k)), estimate.atConstantBias(B(k))):
            return True
        if k - 1 not in self.key_times:
            return False
        step_s = self.key_times[k] - self.key_times[k - 1]
        moved = estimate.atPose3(X(k)).translation() - self.values.atPose3(X(k)).translation()
        return bool(np.linalg.norm(moved) > MAX_SPEED_MS * step_s)

    def _reinitialise(self) -> gtsam.Values:
        """A causal odometer cannot refuse the drive afterwards: after a runaway solve it
        restarts its window at the newest keyframe from that keyframe's state as queued (the
        IMU's prediction; ``values`` still holds it) and goes on, as VINS-Fusion resets on a
        detected failure; the window's new estimate."""
        self.runaways += 1
        self._restart()
        return self.smoother.calculateEstimate()

    def _steadied(self) -> bool:
        """Solve an indeterminate window step again (gtsam's smoother already holds what the
        step queued) with a weak prior on every state the window holds, at its estimate, so
        the window keeps its keyframes, landmarks and velocity; whether that solved (else the
        window restarts). A restart leaves a window without landmarks and with a loose
        velocity prior: in smoke the causal VIO then took a scale-like velocity error (on
        development car 12 smoke: keyframe RTE 0.18 m with six restarts, 0.064 m steadied)."""
        if CAUSAL_STEADYING_SCALE <= 0:
            return False
        estimate = self.smoother.calculateEstimate()
        s = CAUSAL_STEADYING_SCALE
        pose = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, 0.1 * s), np.full(3, s)])
        vel = gtsam.noiseModel.Isotropic.Sigma(3, s)
        bias = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, 0.1 * s), np.full(3, 0.01 * s)])
        point = gtsam.noiseModel.Isotropic.Sigma(3, 10.0 * s)
        graph = gtsam.NonlinearFactorGraph()
        keys = estimate.keys()  # a gtsam.Values is no dict: it iterates no keys itself
        for key in keys:
            c = gtsam.Symbol(key).chr()
            if c == ord("x"):
                graph.add(gtsam.PriorFactorPose3(key, estimate.atPose3(key), pose))
            elif c == ord("v"):
                graph.add(gtsam.PriorFactorVector(key, estimate.atVector(key), vel))
            elif c == ord("b"):
                graph.add(gtsam.PriorFactorConstantBias(key, estimate.atConstantBias(key), bias))
            elif c == ord("l"):
                graph.add(gtsam.PriorFactorPoint3(key, estimate.atPoint3(key), point))
        try:
            self.smoother.update(graph, gtsam.Values(), {})
        except RuntimeError:
            return False
        self.steadied += 1
        return True

    def _restart(self) -> None:
        self.restarts += 1
        self._to_remove = []
        k, t_s = self.latest, self.key_times[self.latest]
        self.causal_from_s = t_s
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(self.params.window_iterations)
        self.smoother = gtsam.BatchFixedLagSmoother(self.params.window_s, lm)
        for track in self.tracks.values():
            track.causal = False
        imu = self.params.imu
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        pose, vel = self.values.atPose3(X(k)), self.values.atVector(V(k))
        bias = self.values.atConstantBias(B(k))
        pose_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[np.full(3, 0.05), np.full(3, 0.2)])
        bias_sigmas = np.r_[np.full(3, imu.accel_bias_prior_sigma), np.full(3, 0.01)]
        graph.add(gtsam.PriorFactorPose3(X(k), pose, pose_noise))
        graph.add(gtsam.PriorFactorVector(V(k), vel, gtsam.noiseModel.Isotropic.Sigma(3, 0.5)))
        graph.add(
            gtsam.PriorFactorConstantBias(B(k), bias, gtsam.noiseModel.Diagonal.Sigmas(bias_sigmas))
        )
        values.insert(X(k), pose)
        values.insert(V(k), vel)
        values.insert(B(k), bias)
        stamps = {X(k): t_s, V(k): t_s, B(k): t_s}
        self.smoother.update(graph, values, stamps)  # type: ignore[arg-type]


def group_medians(counts: np.ndarray, values: np.ndarray) -> np.ndarray:
    """The median of each group of ``values`` (groups of ``counts`` consecutive entries, each
    at least one), ``inf`` where a group holds a value that is not finite: ``np.median``'s
    value for every finite group (the middle entry, or the mean of the two middle ones),
    every group at once."""
    counts = np.asarray(counts)
    group = np.repeat(np.arange(len(counts)), counts)
    finite = np.bincount(group, weights=~np.isfinite(values), minlength=len(counts)) == 0
    ordered = values[np.lexsort((values, group))]
    first = np.cumsum(counts) - counts
    low, high = ordered[first + (counts - 1) // 2], ordered[first + counts // 2]
    return np.where(finite, (low + high) / 2, np.inf)


def _velocity_prior(
    k: int, target: np.ndarray, g_dt: np.ndarray, cov: np.ndarray, R: np.ndarray
) -> gtsam.NonlinearFactor:
    gaussian = gtsam.noiseModel.Gaussian.Covariance(R @ cov @ R.T)
    noise = gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(2.0), gaussian)
    return gtsam.PriorFactorVector(V(k), R @ target - g_dt, noise)
