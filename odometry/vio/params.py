"""Tuning of the back end: IMU noise model, visual noise, keyframing, initialisation, robustness.

Defaults fit a MEMS IMU (BMI088 class, the simulator's) at 100–400 Hz and a 640×480 camera
with f ≈ 500 px; noise densities are continuous-time, as gtsam expects.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class ImuNoise(BaseModel):
    """Continuous-time IMU noise densities and bias random walks."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    gravity: float = Field(9.81, gt=0, description="m/s²")
    accel_noise_density: float = Field(2.5e-3, gt=0, description="m/s²/√Hz")
    gyro_noise_density: float = Field(3.5e-4, gt=0, description="rad/s/√Hz")
    accel_bias_random_walk: float = Field(1.0e-3, gt=0, description="m/s³/√Hz")
    gyro_bias_random_walk: float = Field(4.0e-5, gt=0, description="rad/s²/√Hz")
    integration_sigma: float = Field(1e-3, gt=0, description="position integration error, m")
    accel_bias_prior_sigma: float = Field(0.1, gt=0, description="m/s², initial bias prior")
    gyro_bias_prior_sigma: float = Field(0.01, gt=0, description="rad/s, initial bias prior")


class VioParams(BaseModel):
    """Everything the smoother is tuned by."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    imu: ImuNoise = ImuNoise()
    measured_imu_noise: bool = Field(
        False,
        description=(
            "inflate the IMU noise to what the log shows (vibration; odometry.vio.noise); off: "
            "mixed on the development drives (BENCHMARKS.md, VIO with a vibrating IMU)"
        ),
    )
    noise_fit_window_s: float = Field(
        0.25, gt=0, description="span of the local quadratic that smooth motion is fitted by"
    )
    noise_window_s: float = Field(
        1.0, gt=0, description="span the residual's variance is averaged over"
    )
    noise_interval_s: float = Field(
        0.0, ge=0, description="residual summed over this span (0: per sample; see noise.py)"
    )
    feature_sigma: float = Field(
        2.0e-3, gt=0, description="feature noise in normalised coordinates (1 px at f=500)"
    )
    outlier_threshold: float = Field(
        0.012, gt=0, description="reprojection error (normalised) beyond which a track is dropped"
    )
    max_landmark_distance: float = Field(150.0, gt=0, description="m; farther tracks are dropped")
    keyframe_interval_s: float = Field(0.1, ge=0, description="min spacing of keyframes")
    min_track_length: int = Field(3, ge=2, description="observations before a track is used")
    max_track_length: int = Field(
        80, ge=3, description="a longer track is split into segments this long (speed)"
    )
    min_tracked_features: int = Field(
        12, ge=0, description="fewer features in a keyframe mark the camera as blind"
    )
    init_window_s: float = Field(1.0, gt=0, description="window of the stationarity check")
    moving_init_window_s: float = Field(
        3.0, gt=0, description="first window of a moving start (doubled while it fails)"
    )
    max_init_window_s: float = Field(6.0, gt=0, description="longest window tried at start")
    static_gyro_std: float = Field(0.01, gt=0, description="rad/s, below: possibly stationary")
    static_accel_std: float = Field(0.06, gt=0, description="m/s², below: possibly stationary")
    static_feature_motion: float = Field(
        6e-3, gt=0, description="90th-percentile feature displacement of a still camera"
    )
    static_min_tracks: int = Field(
        20, ge=1, description="tracks that must survive a still window (fewer: not still)"
    )
    still_min_tracks: int = Field(
        10,
        ge=1,
        description=(
            "tracks that frames static_window_s apart share on average for the camera to "
            "call a vibrating IMU still (MicroEuroc: ~24 per frame, ~13 survive 0.5 s)"
        ),
    )
    still_force_steadiness: float = Field(
        0.2,
        gt=0,
        description=(
            "m/s²; the mean specific forces of a window's quarters agree this well at a "
            "standstill however the IMU vibrates (MicroEuroc, rotors on: at most 0.084)"
        ),
    )
    still_rate_steadiness: float = Field(
        0.03,
        gt=0,
        description="rad/s; the same for the mean rates (MicroEuroc standing: at most 0.013)",
    )
    still_max_gyro_bias: float = Field(
        0.3, gt=0, description="rad/s; a larger steady rate under a still camera is no bias"
    )
    still_max_lever_arm: float = Field(
        3.0,
        ge=0,
        description=(
            "m; at a still camera, measured body velocities up to the gyro's mean rate times "
            "this (perpendicular to it) are the rate sensor's bias seen through the velocity "
            "sensor's lever arm, not motion (urban-car: radar 2.0 m ahead of the body origin)"
        ),
    )
    moving_init_min_parallax: float = Field(
        0.02,
        gt=0,
        description=(
            "median feature displacement (normalised, 10 px at f=500) of the structure's "
            "reference pair; below it the window has too little motion to start from"
        ),
    )
    moving_init_min_gyro_bias: float = Field(
        0.02,
        gt=0,
        description=(
            "rad/s; a moving start's gyro bias from the window's structure is used only above "
            "this, smaller ones are left to the zero-bias alignment and its prior (the "
            "structure's own error reached 0.017 on a synthetic 6 s window of 30 noisy tracks)"
        ),
    )
    vibration_inflation: float = Field(
        2.0,
        gt=0,
        description=(
            "a log whose median measured accelerometer noise is this many times the datasheet "
            "density has an IMU that vibrates with speed (odometry.vio.noise)"
        ),
    )
    blind_still_speed: float = Field(
        3.0,
        ge=0,
        description=(
            "m/s; with such an IMU, a quiet window while the camera is blind is a standstill if "
            "the propagated speed is below this (0: never)"
        ),
    )
    static_window_s: float = Field(0.5, gt=0, description="span a standstill is judged over")
    standstill_factors: bool = Field(
        True,
        description=(
            "zero-velocity and no-motion factors where the vehicle stands after the start "
            "(off: vision and IMU alone, e.g. to measure their drift at a standstill)"
        ),
    )
    zero_velocity_sigma: float = Field(0.01, gt=0, description="m/s, stationary constraint")
    rest_velocity_sigmas: float = Field(
        0.0,
        ge=0,
        description=(
            "a measured velocity is at rest below 0.1 m/s along the axes it measures to better "
            "than that, and within this many of its own sigmas along the others (a radar's "
            "elevation: sigma 0.2 m/s), and in hindsight runs those of the next "
            "static_window_s as well (a smooth start); 0: below 0.1 m/s in all, no look-ahead "
            "(standstill.velocity_at_rest)"
        ),
    )
    velocity_sigma_scale: float = Field(
        1.0, gt=0, description="inflates the given velocity measurement covariances"
    )
    velocity_gate: float = Field(
        3.0, gt=0, description="m/s; a velocity farther from the estimate is an outlier"
    )
    max_imu_gap_s: float = Field(
        0.5, gt=0, description="longer IMU gaps are an error; shorter ones are bridged"
    )
    window_s: float = Field(1.0, gt=0, description="lag of the causal fixed-lag smoother")
    window_iterations: int = Field(1, ge=1, description="LM iterations per causal step")
    update_every: int = Field(3, ge=1, description="keyframes per causal smoother step")
    causal_output: bool = Field(
        False,
        description=(
            "report each keyframe as the causal fixed-lag smoother had it from data up to that "
            "keyframe (its window's solve there, the IMU's prediction between solves), with no "
            "hindsight pass or marginals: a VINS-Fusion-style odometer, the paper's setting"
        ),
    )
    causal_lag_s: float = Field(
        0.0,
        ge=0,
        description=(
            "with causal_output: also record each keyframe as the window re-solved it up to "
            "this many seconds later (VioTrajectory.lagged; a fixed-lag estimate, at most "
            "window_s; 0: none)"
        ),
    )
    window_outlier_threshold: float = Field(
        0.0,
        ge=0,
        description=(
            "after each window solve, a landmark whose median reprojection error over its "
            "views in the window exceeds this (normalised) leaves the window, VINS-Fusion's "
            "outlier rejection (features on moving objects); 0: off (the hindsight labeler, "
            "which prunes by outlier_threshold after its whole-log solve)"
        ),
    )
    window_anchor_interval_s: float = Field(
        0.0,
        ge=0,
        description=(
            "with causal_output: every this many seconds (from 5 s on) the window's factors "
            "over the whole past are solved as one batch and the window's newest velocity is "
            "held to that solve's (odometry.vio.anchor; causal: no datum after that keyframe); "
            "0: never"
        ),
    )
    window_anchor_sigma: float = Field(
        0.05, gt=0, description="m/s, the window's prior on the anchored velocity"
    )
    window_anchor_iterations: int = Field(
        5, ge=1, description="Levenberg–Marquardt iterations of each anchoring batch solve"
    )
    final_batch_iterations: int = Field(
        20, ge=0, description="Levenberg–Marquardt iterations of the hindsight pass (0: none)"
    )
    retriangulation_passes: int = Field(
        2, ge=0, description="hindsight re-solves with landmarks re-triangulated from the last"
    )
    settled_m: float = Field(
        0.05,
        ge=0,
        description=(
            "no further re-triangulation pass once one moved no keyframe by this much (m; 0: "
            "every pass). The first pass moved keyframes 1-16 mm on four of five development "
            "drives (11 cm on the fifth; one pass gave the same labels on all five), 12 cm on a "
            "vibrating sparse-texture drive and metres after a runaway sweep"
        ),
    )
    final_relative_tolerance: float = Field(
        1e-3, gt=0, description="stop the hindsight solve when the error falls by less"
    )
    covariances: bool = Field(True, description="compute marginal pose covariances")
    covariance_stride: int = Field(
        10, ge=1, description="marginals every this many keyframes, interpolated between"
    )
