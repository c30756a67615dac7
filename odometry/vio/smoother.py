"""The visual-inertial smoother: gtsam factor graph over keyframes, solved with hindsight.

State per keyframe ``k``: pose ``X(k)`` (T_world_body), velocity ``V(k)`` (world), IMU bias
``B(k)``. Factors: a ``CombinedImuFactor`` between consecutive keyframes (preintegration with
bias random walk), a ``SmartProjectionPoseFactor`` per feature-track segment (the landmark is
eliminated; tracks longer than ``max_track_length`` are split, which keeps accuracy and is much
faster), zero-velocity and no-motion factors where the vehicle stands still, optional body
velocity factors (radar Doppler), and priors on the first state.

The log is swept once with ISAM2 (a causal estimate that also gives every keyframe a good
linearisation point), then the whole graph is re-solved by Levenberg–Marquardt: the labeler
works after the drive, so every estimate uses past and future measurements alike.
"""

from __future__ import annotations

import functools
import itertools
import time
from collections.abc import Callable, Sequence

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

from odometry.vio.divergence import check_divergence
from odometry.vio.errors import InitializationError, VioInputError
from odometry.vio.graph import VisualInertialGraph
from odometry.vio.imu import ImuStream, preintegration_params
from odometry.vio.initialization import (
    HOVER_VELOCITY_SIGMA,
    InitialState,
    hover_state,
    moving_state,
    static_start,
    static_state,
    velocity_disagreement,
    velocity_state,
    window_rotations,
)
from odometry.vio.lagged import FixedLagRecorder
from odometry.vio.noise import ImuNoiseProfile
from odometry.vio.params import VioParams
from odometry.vio.prior import StatePrior, add_carried_priors, carried_start
from odometry.vio.records import (
    DegradedInterval,
    FeatureFrame,
    VelocityMeasurement,
    VioTrajectory,
)
from odometry.vio.standstill import (
    camera_still,
    feature_motion,
    gyro_bias_sigma,
    steady_imu,
    velocities_at_rest,
    velocity_at_rest,
    vibrating_standstill,
)
from shared.logs import ImuSeries

_INIT_STEP_NS = 500_000_000  # a start is tried at keyframes this far apart
#: a moving start is taken only where the start from the middle of its window, solved on its
#: own, agrees with it on the body velocities both windows hold, to this share of the speed
_MAX_START_DISAGREEMENT = 0.15


def select_keyframes(frames: Sequence[FeatureFrame], interval_s: float) -> list[int]:
    """Indices of frames at least ``interval_s`` apart (with a half-frame tolerance)."""
    if not frames:
        return []
    t = np.array([f.t_ns for f in frames], np.int64)
    period = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    need = interval_s * 1e9 - 0.5 * period
    out = [0]
    for i in range(1, len(frames)):
        if t[i] - t[out[-1]] >= need:
            out.append(i)
    return out


def estimate_trajectory(
    imu: ImuSeries,
    frames: Sequence[FeatureFrame],
    T_body_camera: np.ndarray,
    params: VioParams | None = None,
    velocities: Sequence[VelocityMeasurement] = (),
    source: str = "vio",
    prior: StatePrior | None = None,
) -> VioTrajectory:
    """Estimate body poses with covariances from IMU samples and pre-tracked features.

    Args:
        imu: IMU samples in the body frame (specific force m/s², rate rad/s).
        frames: per camera frame, the track ids and normalised image coordinates of its
            features, in time order (an empty frame is a blind camera).
        T_body_camera: (4, 4) camera optical frame → body (the camera–IMU extrinsic).
        params: tuning; defaults suit a MEMS IMU and a VGA camera.
        velocities: optional body-frame velocity measurements (radar Doppler ego-velocity);
            they carry the estimate through stretches where the camera is blind.
        source: a name for error messages (the log path).
        prior: the state carried from the drive's previous segment
            (:func:`odometry.vio.prior.end_state`). Where the log cannot start by itself at its
            first keyframe (it would start late, or not at all) and the prior ends at most
            ``MAX_CARRY_GAP_S`` before that keyframe, the first keyframe starts from it with no
            initialisation; otherwise the log initialises as always (``stats["prior_used"]``
            says which, present only when a prior is given). Its own start comes first because
            it was better where it exists: on a development drive without Doppler, always
            starting from the prior doubled the RTE of two of four segments' middles.

    Returns:
        The keyframe trajectory in a gravity-aligned world frame, with marginal pose
        covariances and the intervals where the camera was blind or the IMU had gaps.

    Raises:
        VioInputError: no frames inside the IMU's time span, malformed inputs, IMU gaps longer
            than ``params.max_imu_gap_s``.
        InitializationError: no standstill (quiet, or vibrating under a still camera), no
            measured velocities and no window anywhere in the log with enough tracks and
            motion to align vision with the IMU.
        DivergedError: the solve ran away (a keyframe faster than
            ``odometry.vio.divergence.MAX_SPEED_MS``, or non-finite).
    """
    params = params or VioParams()
    started = time.perf_counter()
    T_body_camera = np.asarray(T_body_camera, float)
    if T_body_camera.shape != (4, 4):
        raise VioInputError(f"{source}: T_body_camera has shape {T_body_camera.shape}")
    stream = ImuStream(imu, source)
    inside = [f for f in frames if stream.start_ns <= f.t_ns <= stream.end_ns]
    if not inside:
        raise VioInputError(
            f"{source}: no camera frames inside the IMU's time span "
            f"({len(frames)} frames given); the VIO needs camera frames"
        )
    times = np.array([f.t_ns for f in inside])
    if np.any(np.diff(times) <= 0):
        raise VioInputError(f"{source}: camera frame times are not strictly increasing")
    degraded = _imu_gaps(stream, params, source)
    kf_index = select_keyframes(inside, params.keyframe_interval_s)
    keyframes = [inside[i] for i in kf_index]
    if len(keyframes) < 2:
        raise VioInputError(f"{source}: {len(keyframes)} keyframe; at least 2 are needed")
    pim_params = preintegration_params(params.imu)
    measured = ImuNoiseProfile.measure(
        stream,
        params.imu,
        params.noise_fit_window_s,
        params.noise_window_s,
        params.noise_interval_s,
    )
    profile = measured if params.measured_imu_noise else None
    # an IMU that is much noisier while driving than its datasheet feels the road: where it is
    # quiet, the vehicle is (nearly) stopped, so a quiet IMU is a standstill even when blind
    feels_motion = measured.inflation()[0] >= params.vibration_inflation
    vel = sorted(velocities, key=lambda m: m.t_ns)
    init = None
    if prior is not None:  # the segment's own start at its first keyframe, else the prior's
        init = _start_at(stream, pim_params, keyframes, 0, T_body_camera, params, vel)
        init = init or carried_start(stream, pim_params, keyframes, prior)
    init = init or _initialise(stream, pim_params, keyframes, T_body_camera, params, vel, source)

    graph = VisualInertialGraph(params, T_body_camera)
    first = init.index
    if init.carried is not None:
        add_carried_priors(graph, init)
    else:
        _add_priors(graph, init, params)
    accel_bias = np.zeros(3) if init.accel_bias is None else init.accel_bias
    bias = gtsam.imuBias.ConstantBias(accel_bias, init.gyro_bias)
    window = dict(zip(init.window, range(len(init.window)), strict=True))
    poses = {first: init.T_world_body[0]}
    t_first = keyframes[first].t_ns
    graph.observe(first, 0.0, keyframes[first], poses)
    graph.update()
    state = gtsam.NavState(gtsam.Pose3(init.T_world_body[0]), init.velocity[0])
    vel_times = np.array([m.t_ns for m in vel], np.int64)
    rejected = still = 0
    blind = np.zeros(len(keyframes), bool)
    blind[first] = len(keyframes[first]) < params.min_tracked_features
    # causal_output: each keyframe's state from data up to it (the window's solve at it, or the
    # IMU's prediction between solves), as a VINS-style odometer publishes it
    causal = {first: (init.T_world_body[0], np.asarray(init.velocity[0]), bias)}
    # and, with a lag, each keyframe as the window re-solves it up to that lag later
    lagged = None
    if params.causal_output and params.causal_lag_s > 0:
        lagged = FixedLagRecorder(params.causal_lag_s, [f.t_ns for f in keyframes])
        lagged.published(first, *causal[first])
    for k in range(first + 1, len(keyframes)):
        a, b = keyframes[k - 1], keyframes[k]
        step_params = profile.params(a.t_ns, b.t_ns) if profile is not None else pim_params
        pim = stream.preintegrate(step_params, a.t_ns, b.t_ns, bias)
        graph.add(gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), pim))
        if k in window:
            w = window[k]
            pose, v = gtsam.Pose3(init.T_world_body[w]), init.velocity[w]
        else:
            pred = pim.predict(state, bias)
            pose, v = pred.pose(), pred.velocity()
        t_s = (b.t_ns - t_first) / 1e9
        graph.insert(X(k), pose, t_s)
        graph.insert(V(k), v, t_s)
        graph.insert(B(k), bias, t_s)
        blind[k] = len(b) < params.min_tracked_features
        blind_limit = params.blind_still_speed if feels_motion else 0.0
        still_args = (vel, vel_times, params, v, blind_limit, init.vibrating)
        if params.standstill_factors and _stationary(stream, keyframes, k, blind, *still_args):
            _add_still(graph, k, params)
            still += 1
        for m in _velocities_in(vel, vel_times, a.t_ns, b.t_ns):
            rejected += not _add_velocity(graph, stream, pim_params, k - 1, state, m, bias, params)
        poses[k] = pose.matrix()
        graph.observe(k, t_s, b, poses)
        # a moving start's window was solved as a whole: hand it to the smoother in one step
        in_window = k in window and k != init.window[-1]
        if in_window or ((k - first) % params.update_every and k != len(keyframes) - 1):
            state = gtsam.NavState(pose, v)  # predicted; the next smoother step corrects it
            causal[k] = (poses[k], np.asarray(v), bias)
            if lagged is not None:
                lagged.published(k, *causal[k])
            continue
        window_estimate = graph.update()
        state = gtsam.NavState(window_estimate.atPose3(X(k)), window_estimate.atVector(V(k)))
        bias = window_estimate.atConstantBias(B(k))
        causal[k] = (state.pose().matrix(), np.asarray(state.velocity()), bias)
        if lagged is not None:
            lagged.published(k, *causal[k])
            lagged.solved(k, window_estimate, first)
        for j in range(max(first, k - params.max_track_length), k + 1):
            if window_estimate.exists(X(j)):
                poses[j] = window_estimate.atPose3(X(j)).matrix()
    sweep_s = time.perf_counter() - started

    estimate = graph.values
    full, dropped = graph.pruned(estimate)
    result = estimate
    passes = 0
    if params.final_batch_iterations > 0 and not params.causal_output:
        result = _solve(full, estimate, params)
        while passes < params.retriangulation_passes:
            passes += 1
            start = graph.retriangulated(result)
            full, dropped = graph.pruned(start)
            before, result = result, _solve(full, start, params)
            if _largest_shift(before, result, range(first, len(keyframes))) < params.settled_m:
                break  # the landmarks already agreed with the poses: another pass changes nothing
    keys = range(first, len(keyframes))
    cov = np.full((len(keys), 6, 6), np.nan)
    if params.covariances and not params.causal_output:
        cov = _covariances(full, result, keys, params.covariance_stride)
    accel_inflation, gyro_inflation = measured.inflation()
    fallback = "imu+velocity" if vel else "imu"
    degraded += _blind_intervals(keyframes[first:], blind[first:], fallback)
    degraded.sort(key=lambda d: d.start_ns)
    stats = {} if prior is None else {"prior_used": float(init.carried is not None)}
    if params.causal_output:  # the window's outliers and its restarts after a runaway solve
        stats["window_outliers"] = float(len(graph.window_outliers))
        stats["diverged_steps"] = float(graph.runaways)
        stats["window_steadied"] = float(graph.steadied)
        stats["window_anchors"] = float(graph.anchors)
    else:
        causal = {
            k: (result.atPose3(X(k)).matrix(), result.atVector(V(k)), result.atConstantBias(B(k)))
            for k in keys
        }
    trajectory = VioTrajectory(
        t_ns=np.array([keyframes[k].t_ns for k in keys], np.int64),
        T_world_body=np.array([causal[k][0] for k in keys]),
        velocity=np.array([causal[k][1] for k in keys]),
        accel_bias=np.array([causal[k][2].accelerometer() for k in keys]),
        gyro_bias=np.array([causal[k][2].gyroscope() for k in keys]),
        covariance=cov,
        degraded=tuple(degraded),
        init_mode=init.mode,
        stats={
            "keyframes": float(len(keys)),
            "landmarks": float(graph.n_landmarks),
            "landmarks_dropped": float(dropped),
            "window_restarts": float(graph.restarts),
            "retriangulation_passes": float(passes),
            "velocities_rejected": float(rejected),
            "still_keyframes": float(still),
            "projections": float(graph.n_projections),
            "init_delay_s": (keyframes[first].t_ns - keyframes[0].t_ns) / 1e9,
            "sweep_s": sweep_s,
            "total_s": time.perf_counter() - started,
            "accel_noise_inflation": accel_inflation,
            "gyro_noise_inflation": gyro_inflation,
            "error_sweep": float(full.error(estimate)),
            "error_final": float(full.error(result)),
            **stats,
        },
        lagged=None if lagged is None else lagged.states(keys),
    )
    T = trajectory.T_world_body
    check_divergence(trajectory.t_ns, T[:, :3, 3], trajectory.velocity, source)
    return trajectory


def _solve(
    graph: gtsam.NonlinearFactorGraph, start: gtsam.Values, params: VioParams
) -> gtsam.Values:
    """The hindsight Levenberg–Marquardt solve of the whole log from ``start``."""
    lm = gtsam.LevenbergMarquardtParams()
    lm.setMaxIterations(params.final_batch_iterations)
    lm.setRelativeErrorTol(params.final_relative_tolerance)
    # start damped: from the swept estimate, undamped first steps overshoot and are undone
    lm.setlambdaInitial(1e-2)
    lm.setlambdaLowerBound(1e-3)
    return gtsam.LevenbergMarquardtOptimizer(graph, start, lm).optimize()


def _largest_shift(a: gtsam.Values, b: gtsam.Values, keys: range) -> float:
    """The largest distance (m) between a keyframe's position in ``a`` and in ``b``."""
    pa = np.array([a.atPose3(X(k)).translation() for k in keys])
    pb = np.array([b.atPose3(X(k)).translation() for k in keys])
    return float(np.linalg.norm(pa - pb, axis=1).max())


def _imu_gaps(stream: ImuStream, params: VioParams, source: str) -> list[DegradedInterval]:
    out = []
    for gap in stream.gaps():
        seconds = (gap.end_ns - gap.start_ns) / 1e9
        if seconds > params.max_imu_gap_s:
            raise VioInputError(
                f"{source}: IMU gap of {seconds:.3f} s at t_ns={gap.start_ns} is longer than "
                f"max_imu_gap_s={params.max_imu_gap_s}"
            )
        out.append(DegradedInterval(gap.start_ns, gap.end_ns, "imu_gap", "interpolated"))
    return out


def _initialise(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    T_body_camera: np.ndarray,
    params: VioParams,
    velocities: Sequence[VelocityMeasurement],
    source: str,
) -> InitialState:
    """The first start the log allows, trying a start every half second over the whole log.

    At the first keyframe: a standstill (a quiet IMU, or a still camera over a vibrating but
    steady IMU), else measured velocities, else a moving vision–IMU alignment. At later ones
    the moving alignment comes first (as it always did), then the standstill and velocities.
    """
    t = np.array([f.t_ns for f in keyframes], np.int64)
    start = 0
    solved: dict[int, InitialState | None] = {}  # moving starts by keyframe, each solved once
    while True:
        state = _start_at(
            stream, pim_params, keyframes, start, T_body_camera, params, velocities, solved
        )
        if state is not None:
            return state
        nxt = int(np.searchsorted(t, t[start] + _INIT_STEP_NS))
        if nxt >= len(t) - 3:
            break
        start = nxt
    raise InitializationError(
        f"{source}: could not initialise: no standstill (a quiet IMU, or a still camera over a "
        f"steady IMU) and no window of up to {params.max_init_window_s} s anywhere in the "
        f"{(t[-1] - t[0]) / 1e9:.1f} s of camera frames had enough tracked features and motion "
        "to align vision with the IMU"
    )


def _start_at(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    i: int,
    T_body_camera: np.ndarray,
    params: VioParams,
    velocities: Sequence[VelocityMeasurement],
    solved: dict[int, InitialState | None] | None = None,
) -> InitialState | None:
    """A start at keyframe ``i`` (the order of :func:`_initialise`), or None; ``solved`` holds
    the moving starts already solved (by keyframe), so a search solves each once."""
    moving = functools.partial(_confirmed_moving_start, solved={} if solved is None else solved)
    tries: tuple[Callable[..., InitialState | None], ...] = (
        _still_start,
        _velocity_start,
        moving,
        _hover_start,
    )
    if i > 0:
        tries = (moving, _still_start, _velocity_start, _hover_start)
    for attempt in tries:
        state = attempt(stream, pim_params, keyframes, i, T_body_camera, params, velocities)
        if state is not None:
            return state
    return None


def _still_start(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    i: int,
    T_body_camera: np.ndarray,
    params: VioParams,
    velocities: Sequence[VelocityMeasurement],
) -> InitialState | None:
    """A standstill over ``init_window_s`` from keyframe ``i``: a quiet IMU (as always), else a
    still camera over a steady, vibrating IMU whose mean rate is the gyro bias."""
    t0 = keyframes[i].t_ns
    window = [f for f in keyframes[i:] if f.t_ns <= t0 + params.init_window_s * 1e9]
    t1 = window[-1].t_ns
    means = static_start(stream, t0, t1, params, window, velocities)
    if means is not None:
        return static_state(i, means)
    means = vibrating_standstill(stream, window, params, velocities)
    if means is None:
        return None
    sigma = gyro_bias_sigma(stream, t0, t1, params.imu.gyro_noise_density)
    return static_state(i, means, sigma)


def _velocity_start(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    i: int,
    T_body_camera: np.ndarray,
    params: VioParams,
    velocities: Sequence[VelocityMeasurement],
) -> InitialState | None:
    return velocity_state(stream, keyframes, i, params.init_window_s, velocities)


def _hover_start(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    i: int,
    T_body_camera: np.ndarray,
    params: VioParams,
    velocities: Sequence[VelocityMeasurement],
) -> InitialState | None:
    return hover_state(stream, pim_params, keyframes, i, T_body_camera, params)


def _confirmed_moving_start(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    i: int,
    T_body_camera: np.ndarray,
    params: VioParams,
    velocities: Sequence[VelocityMeasurement],
    solved: dict[int, InitialState | None],
) -> InitialState | None:
    """The moving start at keyframe ``i`` where the start from the middle of its window agrees
    with it (:data:`_MAX_START_DISAGREEMENT`). A scale the IMU cannot pin down lands each
    window in its own wrong minimum, while the right one is the same from either window; the
    second window shares only half the first's frames, so it cannot simply inherit its error."""

    def at(k: int) -> InitialState | None:
        if k not in solved:
            solved[k] = _moving_start(
                stream, pim_params, keyframes, k, T_body_camera, params, velocities
            )
        return solved[k]

    state = at(i)
    if state is None:
        return None
    t = np.array([f.t_ns for f in keyframes], np.int64)
    first, last = t[state.window[0]], t[state.window[-1]]
    middle = int(np.searchsorted(t, first + (last - first) // 2))
    later = at(middle) if middle < len(t) else None
    if later is None:
        return None
    disagreement = velocity_disagreement(state, later)
    if disagreement is None or disagreement > _MAX_START_DISAGREEMENT:
        return None
    return state


def _moving_start(
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    keyframes: Sequence[FeatureFrame],
    i: int,
    T_body_camera: np.ndarray,
    params: VioParams,
    velocities: Sequence[VelocityMeasurement],
) -> InitialState | None:
    """A moving start at keyframe ``i`` over a window of ``moving_init_window_s``, doubled
    while it fails up to ``max_init_window_s``. VINS-style: the gyro bias comes first from the
    window's visual rotations; a small one is what the zero-bias alignment always absorbed (and
    within the structure's own error), so it is used only above ``moving_init_min_gyro_bias``
    (a real, uncalibrated gyro)."""
    t = np.array([f.t_ns for f in keyframes], np.int64)
    length = params.moving_init_window_s
    while length <= params.max_init_window_s + 1e-9:
        idx = [j for j in range(i, len(t)) if t[j] <= t[i] + int(length * 1e9)]
        found = window_rotations(stream, keyframes, idx, T_body_camera, params)
        bias = None if found is None else found.gyro_bias
        if bias is not None and np.linalg.norm(bias) <= params.moving_init_min_gyro_bias:
            bias = None
        args = (stream, pim_params, keyframes, idx, T_body_camera, params, velocities, bias)
        state = moving_state(*args)  # the bearings with the gyro's rotations
        if state is None and found is not None:
            state = moving_state(*args, found)  # else the structure's path and rotations
        if state is not None:
            return state
        if idx[-1] == len(t) - 1:
            break
        length *= 2
    return None


def _add_priors(graph: VisualInertialGraph, init: InitialState, params: VioParams) -> None:
    k = init.index
    pose_sigma = np.array([0.02, 0.02, 1e-3, 1e-3, 1e-3, 1e-3])  # roll/pitch free-ish, gauge
    graph.add(
        gtsam.PriorFactorPose3(
            X(k), gtsam.Pose3(init.T_world_body[0]), gtsam.noiseModel.Diagonal.Sigmas(pose_sigma)
        )
    )
    v_sigma = {
        "static": params.zero_velocity_sigma,
        "velocity": 0.1,
        "hover": HOVER_VELOCITY_SIGMA,
    }.get(init.mode, 1.0)
    graph.add(
        gtsam.PriorFactorVector(
            V(k), init.velocity[0], gtsam.noiseModel.Isotropic.Sigma(3, v_sigma)
        )
    )
    # at rest the mean rate is the gyro bias, measured to a fraction of a mrad/s; held to that,
    # it cannot later trade against the accelerometer's lateral bias (which looks like a turn
    # to tight Doppler velocities) where short smoke tracks barely constrain the heading
    gyro_sigma = params.imu.gyro_bias_prior_sigma
    if init.gyro_bias_sigma is not None:  # measured at the start (a vibrating standstill)
        gyro_sigma = init.gyro_bias_sigma
    elif init.mode == "static":  # the standard error of the mean rate over the still window
        gyro_sigma = params.imu.gyro_noise_density / np.sqrt(params.init_window_s)
    bias_sigma = np.concatenate(
        [np.full(3, params.imu.accel_bias_prior_sigma), np.full(3, gyro_sigma)]
    )
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), init.gyro_bias)
    graph.add(
        gtsam.PriorFactorConstantBias(B(k), bias, gtsam.noiseModel.Diagonal.Sigmas(bias_sigma))
    )
    graph.insert(X(k), gtsam.Pose3(init.T_world_body[0]), 0.0)
    graph.insert(V(k), init.velocity[0], 0.0)
    graph.insert(B(k), bias, 0.0)


def _stationary(
    stream: ImuStream,
    keyframes: Sequence[FeatureFrame],
    k: int,
    blind: np.ndarray,
    velocities: Sequence[VelocityMeasurement],
    vel_times: np.ndarray,
    params: VioParams,
    velocity: np.ndarray | None = None,
    blind_limit: float = 0.0,
    vibrates_at_rest: bool = False,
) -> bool:
    """Still over the last ``static_window_s`` up to keyframe ``k``: a quiet IMU, and measured
    velocities near zero if there are any (or, for a vibrating or biased IMU under a still
    camera, the gyro's bias seen through the sensor's lever arm: ``velocities_at_rest``), else
    features that have not moved over that span. A quiet IMU alone also fits cruising at
    constant velocity, and a wrong standstill is costly.

    An IMU that ``vibrates_at_rest`` (the start was a vibrating standstill) is never quiet:
    there a steady IMU stands in for a quiet one and the camera decides. Only there: a steady
    IMU also fits the first half-second of a smooth start, which a quiet one does not (on the
    simulator's calibration drives it cost 3x the ATE)."""
    t1 = keyframes[k].t_ns
    j = k
    while j > 0 and keyframes[j - 1].t_ns >= t1 - params.static_window_s * 1e9:
        j -= 1
    if j == k:
        return False
    t0 = keyframes[j].t_ns
    quiet = stream.is_still(
        t0, t1, params.static_gyro_std, params.static_accel_std, gravity=params.imu.gravity
    )
    # a vibrating IMU can still be at rest: then the camera decides, so it must see
    if not quiet and not vibrates_at_rest:
        return False
    if not quiet and (blind[j] or blind[k] or not steady_imu(stream, t0, t1, params)):
        return False
    near = _velocities_in(velocities, vel_times, t0, t1 + 1)
    if near:  # a measured velocity is the most direct evidence
        v = [m.v_body for m in near]
        if all(velocity_at_rest(m, params.rest_velocity_sigmas) for m in near):
            return _rest_ahead(velocities, vel_times, t1, params)
        if quiet:  # a quiet IMU's mean rate (< 0.02 rad/s) is no bias a lever arm shows
            return False
        _, gyr = stream.window(t0, t1)
        if not velocities_at_rest(v, gyr.mean(axis=0), params.still_max_lever_arm):
            return False
        # the gyro's bias through a lever arm, or a slow turn: only the camera tells them apart
        return not (blind[j] or blind[k]) and camera_still(keyframes[j : k + 1], params)
    if not quiet:
        return camera_still(keyframes[j : k + 1], params)
    if blind[j] or blind[k]:
        # blind: a quiet IMU is a standstill or a steady cruise. An IMU that vibrates with speed
        # is quiet only when (nearly) stopped, so there (``blind_limit`` > 0) a quiet window
        # whose propagated speed is below the limit is a stop in the dark
        speed = np.inf if velocity is None else float(np.linalg.norm(velocity))
        return speed < blind_limit
    motion = feature_motion(keyframes[j], keyframes[k], params.static_min_tracks)
    return motion < params.static_feature_motion


def _rest_ahead(
    velocities: Sequence[VelocityMeasurement], times: np.ndarray, t1: int, params: VioParams
) -> bool:
    """With ``rest_velocity_sigmas`` in a hindsight run (no causal output), whether the
    velocities of the ``static_window_s`` after ``t1`` are at rest too. A smooth start reads
    under 0.1 m/s for its first half-second, so a window ending there passes as rest; the old
    rule vetoed it only when the radar's vertical noise happened to exceed 0.1 m/s (urban-car
    700's VIO ATE 0.018 m, 0.054 without this check, 0.015 with it). True (no check) otherwise."""
    if params.rest_velocity_sigmas <= 0 or params.causal_output:
        return True
    ahead = _velocities_in(velocities, times, t1 + 1, t1 + int(params.static_window_s * 1e9) + 1)
    return all(velocity_at_rest(m, params.rest_velocity_sigmas) for m in ahead)


def _add_still(graph: VisualInertialGraph, k: int, params: VioParams) -> None:
    sigma = params.zero_velocity_sigma
    graph.add(
        gtsam.PriorFactorVector(V(k), np.zeros(3), gtsam.noiseModel.Isotropic.Sigma(3, sigma))
    )
    graph.add(
        gtsam.BetweenFactorPose3(
            X(k - 1), X(k), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)
        )
    )


def _velocities_in(
    velocities: Sequence[VelocityMeasurement], times: np.ndarray, t0: int, t1: int
) -> list[VelocityMeasurement]:
    lo = np.searchsorted(times, t0, side="left")
    hi = np.searchsorted(times, t1, side="left")
    return list(velocities[int(lo) : int(hi)])


def _add_velocity(
    graph: VisualInertialGraph,
    stream: ImuStream,
    pim_params: gtsam.PreintegrationCombinedParams,
    k: int,
    state: gtsam.NavState,
    m: VelocityMeasurement,
    bias: gtsam.imuBias.ConstantBias,
    params: VioParams,
) -> bool:
    """Add a velocity factor at keyframe ``k`` unless it disagrees with the current estimate
    ``state`` of that keyframe by more than the gate (an outlier scan); whether it was added."""
    t_k = int(graph.key_ns[k])
    if m.t_ns > t_k:
        pim = stream.preintegrate(pim_params, t_k, m.t_ns, bias)
        dR, dv, dt = pim.deltaRij().matrix(), np.asarray(pim.deltaVij()), pim.deltaTij()
    else:
        dR, dv, dt = np.eye(3), np.zeros(3), 0.0
    target = dR @ m.v_body - dv
    g_dt = np.array([0.0, 0.0, -params.imu.gravity]) * dt
    cov = dR @ m.covariance @ dR.T * params.velocity_sigma_scale**2
    predicted = state.attitude().matrix().T @ (np.asarray(state.velocity()) + g_dt)
    gate = max(params.velocity_gate, 5.0 * float(np.sqrt(np.trace(cov))))
    if np.linalg.norm(predicted - target) > gate:
        return False
    graph.add_velocity(k, target, g_dt, cov, state.attitude().matrix())
    return True


def _covariances(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, keys: range, stride: int
) -> np.ndarray:
    """Marginal pose covariances at every ``stride``-th keyframe (and the last), linearly
    interpolated between: each marginal costs a back-substitution through the whole tree, and
    the covariance changes slowly from one keyframe to the next."""
    out = np.full((len(keys), 6, 6), np.nan)
    at = sorted({*range(0, len(keys), stride), len(keys) - 1})
    try:
        marginals = gtsam.Marginals(graph, values)
        for i in at:
            out[i] = marginals.marginalCovariance(X(keys[i]))
    except RuntimeError:
        return out  # an indeterminate system: covariances stay NaN, the poses are still returned
    for a, b in itertools.pairwise(at):
        w = (np.arange(a + 1, b) - a) / (b - a)
        out[a + 1 : b] = (1 - w)[:, None, None] * out[a] + w[:, None, None] * out[b]
    return out


def _blind_intervals(
    keyframes: Sequence[FeatureFrame], blind: np.ndarray, fallback: str
) -> list[DegradedInterval]:
    out = []
    i = 0
    while i < len(blind):
        if blind[i]:
            j = i
            while j + 1 < len(blind) and blind[j + 1]:
                j += 1
            out.append(DegradedInterval(keyframes[i].t_ns, keyframes[j].t_ns, "camera", fallback))
            i = j + 1
        else:
            i += 1
    return out
