"""The paper's setting (its Table III): a causal VINS-style VIO and the stage (b) fitted for it.

The labeler's own VIO smooths the whole log with hindsight and uses the radar's Doppler, which
leaves a learned inertial odometer nothing to add. The paper fuses with a causal
visual-inertial odometer (VINS-Fusion): each pose estimated from the data up to its time, in a
fixed-lag window. :func:`causal_settings` turns any odometry settings into that setting: the
back end's fixed-lag smoother solved at every keyframe and reported as it stood then
(``VioParams.causal_output``, no hindsight pass), optionally without Doppler, and stage (b)'s
VIO step variance scaled by a factor fitted for this VIO against ground truth on calibration
drives only (``python bench/bench_odometry_causal.py --calibrate LOGS``).

Stage (b) for this VIO is :func:`causal_fusion` (:mod:`odometry.fusion.bridge`): the causal
VIO's reported positions jump where a window solve moves the keyframes before it, so each step
is bridged by the IMU from the VIO's velocity at the step's start, the network's translation
averaged in where it agrees, and the VIO's positions anchor the track over seconds through a
forward Kalman filter.

**Lag.** With ``lag_s`` 0 every fused position is computed from the data up to its keyframe's
time (no lag beyond the VIO's own, and the IMU sample at or after the keyframe that
preintegration interpolates to), so the fused track is causal like the VIO it fuses. With a
lag (``VioParams.causal_lag_s``, :data:`CAUSAL_LAG_S` by default), stage (b) takes each
keyframe's state as the same fixed-lag window re-solved it up to that lag later
(``VioTrajectory.lagged``): velocity, bias, attitude and the anchoring position. Each fused
position then uses the data up to its keyframe's time plus the lag (a fixed-lag estimate, still
causal: nothing later than that), while the VIO row stays what the VIO published at each
keyframe's own time.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from odometry.fusion import bridged_steps, fuse_bridged
from odometry.settings import OdometrySettings
from odometry.vio import VioTrajectory
from shared.logs import ImuSeries

# Fitted against ground truth on calibration drives only (vibrating car seed 13 and drone seed 23,
# 30 s each), never on held-out ones, per Doppler mode (the causal VIO's increments are 17x its
# hindsight noise model's median without Doppler, 2.6x with it): `python
# bench/bench_odometry_causal.py --calibrate --doppler LOGS --odometer ODO` (BENCHMARKS.md,
# "Causal odometry (the paper's Table III)"). Stage (b) no longer uses it (causal_fusion); it
# sets the VIO step variance of the per-frame confidence. Refitted at 6fb9744 (2026-12-21, after
# the causal window's outlier rejection and steadying; were 17.2 and 2.6), the no-Doppler one
# again at c6e5672 (its accelerometer-bias prior; 11.6 at 6fb9744) and on 60 s versions of the
# same calibration drives at 71ac52d (10.2 on the 30 s ones), and for the 2 s no-Doppler
# window (CAUSAL_WINDOW_S) on those 60 s drives (18.3 at 71ac52d).
CAUSAL_STEP_VARIANCE_SCALES = {False: 14.89, True: 3.35}  # use_doppler -> multiplier of W
# The fixed lag stage (b) runs with by default (s): the causal window's length
# (VioParams.window_s, 1 s: 11 keyframes at 10 Hz), so each keyframe's state is the window's
# last solve before it leaves. Chosen on calibration drives only: fused/VIO fell with every lag
# tried, 0.5 to 1.0 s, and was flat beyond. A longer lag lengthens the causal window with it
# (causal_settings): 1.5 s (16 keyframes) has its own fit and is no default, as on the
# calibration drives its worst fused/VIO without Doppler was no lower (0.472 against 0.465;
# better on the cars, worse on the drones; 2 s: 0.609) (BENCHMARKS.md, "Causal odometry (the
# paper's Table III)"); 0 stays available (causal_settings(..., lag_s=0.0)).
CAUSAL_LAG_S = 1.0
# The causal window's outlier rejection (VioParams.window_outlier_threshold, normalised image
# units; 0.012 is 6 px at f = 500, the hindsight solve's own pruning bound outlier_threshold).
# Without the radar (no Doppler, so no moving-point mask in the front end) features on the
# lead car and on oncoming traffic stay in the window and pull it off: on 60 s development car
# drives (seeds 11-13) the causal VIO lost the track after 20-40 s (VIO RTE 0.29-0.86 m per
# keyframe step, ATE 39-68 m) and with it held (0.029-0.059 m, ATE 0.6-2.7 m). Chosen on those
# drives only, by the worst VIO RTE over them (0.004: 0.062, 0.006: 0.072, 0.012: 0.059;
# BENCHMARKS.md, "Causal odometry (the paper's Table III)"). The hindsight labeler keeps it
# off: its whole-log solve prunes such landmarks itself.
CAUSAL_WINDOW_OUTLIER_THRESHOLD = 0.012
# The causal window's prior on the accelerometer bias at its start (m/s² per axis; the
# labeler's, VioParams.imu.accel_bias_prior_sigma, is 0.1), per Doppler mode (absent: the
# settings' own). Without Doppler nothing but this prior tells the horizontal accelerometer bias
# from a tilt, so the window moved the two together where its visual scale was off: on
# development car 11 smoke it took a 1.5° pitch error and a 0.27 m/s² bias (the truth's 0.02)
# in a 2.6 m/s² stop (a 10 % scale error times the deceleration), and that bias then pulled the
# speed 11-24 % low at cruise. Chosen on development drives only (urban-car 11-16, smoke 0.5,
# vibrating, 60 s; the simulator's biases are 0.003-0.065 m/s² there): worst fused/VIO 0.734
# -> 0.569 (car 11 smoke; every drive <= 0.66), worst fused RTE 0.058 -> 0.030 m, mean 0.021
# -> 0.019 m (stage (b) at 6fb9744's pair); the VIO alone worse on car 12, 13 and 16 smoke
# (0.060 -> 0.077, 0.023 -> 0.039, 0.066 -> 0.093 m) and better on car 11 (0.079 -> 0.050); one
# value tried (0.05; the previous session's 0.03 / 0.05 on car 11-13 were as mixed per drive).
# Not with Doppler (not measured).
CAUSAL_ACCEL_BIAS_PRIOR_SIGMA = {False: 0.05}  # use_doppler -> m/s²
# The causal window's length without Doppler (s; absent: the settings' window_s, 1 s, as with
# Doppler). In a 1 s window (11 keyframes at 10 Hz, about 10 m at cruise) a car at constant
# speed gives the IMU nothing to fix the visual scale by, so the scale walks: on development
# car 11 smoke the speed fell to 0.88 of the truth's over 25-40 s, on car 12 smoke it rose to
# 1.11 by the end. VINS-Fusion's 10 keyframes span more than 1 s (a keyframe needs parallax).
# Chosen on development drives only (urban-car 11-16, smoke 0.5, vibrating, 60 s; stage (b) at
# 7bd8dbd's constants), 1 / 2 / 3 s: VIO RTE mean 0.0567 / 0.0526 / 0.0548 m, VIO ATE mean
# 2.10 / 1.70 / 1.74 m, worst fused/VIO 0.584 / 0.509 / 0.540; per drive mixed at 2 s (car 11
# 0.050 -> 0.035 m, 13 0.039 -> 0.029, 16 0.093 -> 0.063; car 12 0.077 -> 0.084, 14 0.043 ->
# 0.056, 15 0.038 -> 0.048). Three LM iterations per step in the 1 s window instead: mean
# 0.0510 m, ATE 1.99 m, worst 0.613 (car 11 0.046 m, ATE 3.6 m). On the 60 s calibration
# drives the mean VIO step error goes 25.4 -> 21.9 mm (car 13), 40.0 -> 29.3 (car 13 smoke),
# 9.1 -> 9.9 (drone 23), 6.4 -> 6.4 (drone 23 smoke). The lag stays CAUSAL_LAG_S (a keyframe's
# state is then the window's solve 1 s after its time, while it is still inside).
CAUSAL_WINDOW_S = {False: 2.0}  # use_doppler -> s
# How often the causal window is anchored per Doppler mode (s; absent: never): the window's
# keyframe graph over the whole past solved as one batch, the window's newest velocity held to
# that solve's (VioParams.window_anchor_interval_s, odometry.vio.anchor). Measured without
# Doppler on development drives only (urban-car 11-16 smoke, 60 s; every 1 s from 5 s on,
# 0.05 m/s, 5 LM iterations, one setting tried; stage (b) at 543cdbb's constants): the VIO's
# scale walk mostly went (car 12 smoke's speed over the truth's per 5 s at 40-55 s 1.06 /
# 1.10 / 1.20 -> 1.02 / 1.02 / 0.99, car 11 smoke's lowest 0.94 -> 0.97; car 16 smoke's
# worse, 0.98 -> 0.85 at 25-30 s), VIO RTE mean 0.0526 -> 0.0285 m and fused RTE 0.0246 ->
# 0.0172 m, but the VIO's ATE worse on car 13, 15 and 16 smoke (0.83 -> 2.06 m on car 16) and
# fused/VIO worse on 5 of 6 drives (car 13 smoke 0.647 -> 0.734, above the paper's 0.66; 0.754
# with stage (b) refitted for it), at about 5x the VIO's time. So no mode uses it by default
# (BENCHMARKS.md, "Causal odometry (the paper's Table III)").
CAUSAL_ANCHOR_INTERVAL_S: dict[bool, float] = {}  # use_doppler -> s
# Stage (b)'s two constants per Doppler mode and lag (s), for its forward (causal) filter,
# fitted against ground truth on calibration drives only (car 13 and drone 23, clear and with
# smoke 0.5) by `python bench/bench_odometry_causal.py --calibrate --doppler --lag S LOGS
# --odometer ODO`: the bridged step's velocity error (m/s; 1.4826 × the median absolute error
# per axis over every step) and the std of a VIO position against the bridged track (m; the
# grid value with the smallest worst fused/VIO RTE over the calibration drives among those
# that leave the fused ATE at most 1.0 × the VIO's on each, 1.1 × until the 2 s window; if none
# does, the one with the smallest worst ATE ratio). A lag without its own fit uses
# the nearest fitted lag's. The lag-0 and lag-1 pairs were refitted at 6fb9744 (2026-12-21,
# today's causal window: its outlier rejection and the steadying of an indeterminate step) on
# the same calibration drives, the Doppler pairs coming out the same, and the no-Doppler pairs
# again at c6e5672 (CAUSAL_ACCEL_BIAS_PRIOR_SIGMA): lag 1 (0.0081 m/s, 0.02 m) -> (0.0078, 0.2)
# at 6fb9744 -> (0.0077, 1.0), lag 0 (0.0136, 0.2) -> (0.0099, 0.2) -> (0.0096, 0.5); on the
# 30 s drives every sigma tried passed the 1.1x ATE rule, and the 1.0 m it gave left the fused
# ATE above the VIO's on 12 of 14 held-out 60 s drives. So the no-Doppler pairs were refitted
# at 71ac52d on 60 s versions of the same calibration drives (same seeds and commands, as long
# as the held-out drives; the same rule): lag 1 (0.0119 m/s, 0.2 m), lag 0 (0.0134, 0.1).
# That left the fused ATE above the VIO's on 11 of 14 held-out drives (at most 1.50x), and on
# development car 11-16 smoke on 5 of 6 (1.07-1.47x). So with the 2 s no-Doppler window
# (CAUSAL_WINDOW_S) the no-Doppler pairs were refitted on the same 60 s calibration drives by
# the rule at 1.0 × (never worse than the VIO in ATE there) on a finer grid (0.005-1 m; at the
# old grid's 0.01 / 0.02 car 13 smoke had RTE 0.672 / ATE 1.011): lag 1 (0.0103 m/s, 0.015 m;
# worst fused/VIO RTE 0.647, car 13 smoke, its ATE 0.999x); at lag 0 no sigma keeps every
# calibration drive's ATE within 1.0x (car 13 smoke 1.014x at 0.005 m, the smallest), so the
# rule's fallback gives (0.0123, 0.005). On the development drives (car 11-16 smoke) lag 1 at
# (0.0103, 0.015) gives fused/VIO RTE 0.35-0.65 and ATE 0.82-1.004x. The lag-1.5 pairs are
# from before the outlier rejection (and at a 1.5 s window; without Doppler it is now 2 s).
CAUSAL_BRIDGE_VELOCITY_SIGMA_MS = {  # (use_doppler, lag_s) -> m/s
    (False, 0.0): 0.0123,
    (True, 0.0): 0.0067,
    (False, 1.0): 0.0103,
    (True, 1.0): 0.0048,
    (False, 1.5): 0.0127,
    (True, 1.5): 0.0043,
}
CAUSAL_POSITION_SIGMA_M = {  # (use_doppler, lag_s) -> m
    (False, 0.0): 0.005,
    (True, 0.0): 0.01,
    (False, 1.0): 0.015,
    (True, 1.0): 0.05,
    (False, 1.5): 1.0,
    (True, 1.5): 0.3,
}


def fitted_constant(
    table: dict[tuple[bool, float], float], use_doppler: bool, lag_s: float
) -> float:
    """``table``'s value for this Doppler mode at the fitted lag nearest ``lag_s``."""
    lags = [lag for doppler, lag in table if doppler == use_doppler]
    return table[(use_doppler, min(lags, key=lambda lag: abs(lag - lag_s)))]


def causal_settings(
    settings: OdometrySettings, use_doppler: bool = True, lag_s: float = CAUSAL_LAG_S
) -> OdometrySettings:
    """``settings`` with a causal fixed-lag VIO (one window solve per keyframe, each keyframe
    as solved at its own time, landmarks that reproject badly leaving the window after each
    solve) and its stage (b) step variance; ``use_doppler`` False drops
    the radar's velocity factors (the paper's visual-inertial VIO); ``lag_s`` above 0 also
    records each keyframe as re-solved up to that lag later, which stage (b) then uses. The
    causal window is ``settings.vio.window_s`` or, for a longer lag, the lag (a keyframe
    leaves the window after its length, so no longer lag exists; without Doppler at least
    :data:`CAUSAL_WINDOW_S`); the hindsight labeler's
    window is untouched. Without Doppler the window's start also holds the accelerometer bias
    tighter (:data:`CAUSAL_ACCEL_BIAS_PRIOR_SIGMA`) and the window is longer
    (:data:`CAUSAL_WINDOW_S`)."""
    imu = settings.vio.imu
    if use_doppler in CAUSAL_ACCEL_BIAS_PRIOR_SIGMA:
        sigma = CAUSAL_ACCEL_BIAS_PRIOR_SIGMA[use_doppler]
        imu = imu.model_copy(update={"accel_bias_prior_sigma": sigma})
    vio = settings.vio.model_copy(
        update={
            "imu": imu,
            "causal_output": True,
            "causal_lag_s": lag_s,
            "window_s": max(CAUSAL_WINDOW_S.get(use_doppler, settings.vio.window_s), lag_s),
            "update_every": 1,
            "final_batch_iterations": 0,
            "retriangulation_passes": 0,
            "covariances": False,
            "window_outlier_threshold": CAUSAL_WINDOW_OUTLIER_THRESHOLD,
            "window_anchor_interval_s": CAUSAL_ANCHOR_INTERVAL_S.get(use_doppler, 0.0),
        }
    )
    return settings.model_copy(
        update={
            "vio": vio,
            "use_doppler": use_doppler,
            "vio_step_variance_scale": CAUSAL_STEP_VARIANCE_SCALES[use_doppler],
        }
    )


def stage_b_states(vio: VioTrajectory) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The keyframe states stage (b) runs on, (T_world_body, velocity, accel_bias, gyro_bias):
    the VIO's fixed-lag re-solve where it recorded one (``vio.lagged``), else its published
    states."""
    src = vio if vio.lagged is None else vio.lagged
    return src.T_world_body, src.velocity, src.accel_bias, src.gyro_bias


def causal_fusion(
    imu: ImuSeries,
    vio: VioTrajectory,
    network: Any,
    settings: OdometrySettings,
    velocity_sigma_ms: float | None = None,
    position_sigma_m: float | None = None,
    smooth: bool = False,
) -> tuple[np.ndarray, np.ndarray]:
    """Stage (b) for the causal VIO: fused keyframe positions (K, 3) and the variance of each
    fused increment (K - 1, 3).

    ``network`` is the odometer's output on the VIO's keyframes
    (:class:`odometry.odometer.OdometerOutput`; None: the bridged steps alone); ``settings``
    give the Doppler mode and lag (which constants) and the IMU noise model; the two sigmas,
    when given, replace the fitted constants (the calibration's grid). Where the VIO recorded
    fixed-lag states (``vio.lagged``) they are used (:func:`stage_b_states`). The filter runs
    forward only: each fused position from the data up to its keyframe's time plus the lag;
    ``smooth`` True adds the backward pass over the whole log (hindsight, for comparison only;
    ``--causal`` and the pipeline never use it).
    """
    use_doppler = settings.use_doppler
    lag_s = 0.0 if vio.lagged is None else vio.lagged.lag_s
    if velocity_sigma_ms is None:
        velocity_sigma_ms = fitted_constant(CAUSAL_BRIDGE_VELOCITY_SIGMA_MS, use_doppler, lag_s)
    if position_sigma_m is None:
        position_sigma_m = fitted_constant(CAUSAL_POSITION_SIGMA_M, use_doppler, lag_s)
    T, velocity, accel_bias, gyro_bias = stage_b_states(vio)
    bridged, dt = bridged_steps(imu, vio.t_ns, T, velocity, accel_bias, gyro_bias, settings.vio.imu)
    sigma = velocity_sigma_ms * dt
    bridged_var = np.repeat(sigma[:, None] ** 2, 3, axis=1)
    if network is None:
        translation, variance = np.zeros_like(bridged), np.full_like(bridged, np.inf)
    else:
        translation = network.translation
        variance = np.einsum("kii->ki", network.covariance)
        variance = np.where(network.usable[:, None], variance, np.inf)
    track, step_var = fuse_bridged(
        T[:, :3, 3],
        bridged,
        bridged_var,
        translation,
        variance,
        position_sigma_m,
        smooth=smooth,
    )
    return track.position, step_var
