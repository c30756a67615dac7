"""Typed parameters of the simulator: scenario, sensor models, timing (defaults = DESIGN §5).

Everything is a frozen pydantic model, validated once; :func:`make_config` builds a checked
:class:`SimConfig` from a few CLI-style arguments and turns validation failures into
:class:`~sim.errors.SimConfigError`.
"""

from __future__ import annotations

from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from shared.geometry import euler_zyx_to_rot, se3
from sim.arterial_radar import ARTERIAL_RADAR_CHANGES, ARTERIAL_RADAR_MOUNT
from sim.errors import SimConfigError

Scenario = Literal["urban-car", "campus-drone", "suburban-car", "arterial-car"]
SCENARIOS: tuple[str, ...] = ("urban-car", "campus-drone", "suburban-car", "arterial-car")
CAR_SCENARIOS = frozenset({"urban-car", "suburban-car", "arterial-car"})
#: Rotation taking camera-optical coordinates (z forward, x right, y down) into a REP-103 mount.
R_MOUNT_OPTICAL = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


class Params(BaseModel):
    """Base of every parameter block: immutable, unknown keys are errors."""

    model_config = ConfigDict(extra="forbid", frozen=True)


class VibrationLinesConfig(Params):
    """Narrow-band vibration of an engine or rotors: a fundamental and its harmonics.

    The fundamental runs at ``base_hz + hz_per_mps * speed`` and harmonic ``k`` (1-based) at
    ``k`` times that; its amplitude is ``harmonics[k-1] * (amplitude + amplitude_per_mps *
    speed)``: the vibration at the sensor. The IMU's anti-alias low-pass
    (``ImuConfig.anti_alias``) attenuates each line before it is sampled at the IMU's instants, so
    lines above half the rate fold back (aliasing) with the filter's gain, as a real MEMS IMU's
    do. Defaults: a four-cylinder engine idling at 800 rpm (firing order 26.7 Hz), ~0.25 m/s²
    and ~0.016 rad/s RMS vertically while standing at the sensor (the low end of a real log's
    0.16-1.08 m/s² and 0.014-0.08 rad/s; 0.20 and 0.012 after a 100 Hz IMU's filter).
    """

    base_hz: float = Field(26.7, gt=0, description="fundamental at rest, Hz")
    hz_per_mps: float = Field(2.5, ge=0, description="fundamental's growth with speed, Hz/(m/s)")
    harmonics: tuple[float, ...] = Field(
        (1.0, 0.5, 0.25), min_length=1, description="relative amplitude of each harmonic"
    )
    accel_amplitude: float = Field(0.3, ge=0, description="fundamental's peak at rest, m/s²")
    accel_per_mps: float = Field(0.02, ge=0, description="its growth, m/s² per m/s")
    gyro_amplitude: float = Field(0.02, ge=0, description="fundamental's peak at rest, rad/s")
    gyro_per_mps: float = Field(1e-3, ge=0, description="its growth, rad/s per m/s")
    accel_axes: tuple[float, float, float] = Field(
        (0.5, 0.5, 1.0), description="per-axis gain of the accelerometer lines (x, y, z body)"
    )
    gyro_axes: tuple[float, float, float] = Field(
        (1.0, 1.0, 0.5), description="per-axis gain of the gyro lines"
    )


class ImuVibrationConfig(Params):
    """Speed-dependent wheel and road vibration of a road vehicle's IMU (see :mod:`sim.imu`).

    Defaults: a passenger car's wheels (0.31 m) and a stiff IMU mount, ~0.2 m/s² RMS vertical
    road vibration at 10 m/s.
    """

    wheel_radius_m: float = Field(0.31, gt=0, description="m")
    wheel_accel_per_mps: float = Field(
        0.01, ge=0, description="wheel-order amplitude, m/s² per m/s of speed"
    )
    road_accel_per_mps: float = Field(
        0.02, ge=0, description="vertical road-vibration RMS, m/s² per m/s of speed"
    )
    road_gyro_per_mps: float = Field(
        4e-4, ge=0, description="pitch/roll road-vibration RMS, rad/s per m/s of speed"
    )
    road_band_hz: tuple[float, float] = Field((8.0, 25.0), description="road-vibration band")
    lines: VibrationLinesConfig | None = Field(
        None, description="engine or rotor lines, present standing too (None: off)"
    )


#: A quadrotor's rotor lines: rotors near 90 Hz (5400 rpm) hovering, speeding up with flight
#: speed; ~0.8 m/s² and ~0.065 rad/s RMS vertically, within a real drone log's standing range.
ROTOR_LINES: dict[str, Any] = {
    "base_hz": 90.0,
    "hz_per_mps": 4.0,
    "harmonics": (1.0, 0.6, 0.3),
    "accel_amplitude": 1.0,
    "accel_per_mps": 0.1,
    "gyro_amplitude": 0.08,
    "gyro_per_mps": 0.005,
    "accel_axes": (0.6, 0.6, 1.0),
    "gyro_axes": (1.0, 1.0, 0.6),
}


def real_vibration(scenario: str) -> ImuVibrationConfig:
    """Road vibration plus the scenario's lines: engine idle (cars) or rotors (drone)."""
    if scenario in CAR_SCENARIOS:
        return ImuVibrationConfig(lines=VibrationLinesConfig())
    return ImuVibrationConfig(
        wheel_accel_per_mps=0.0,
        road_accel_per_mps=0.0,
        road_gyro_per_mps=0.0,
        lines=VibrationLinesConfig(**ROTOR_LINES),
    )


class AntiAliasConfig(Params):
    """The IMU's internal digital low-pass before decimation (see :mod:`sim.imu_filter`).

    It acts on the engine or rotor lines only (``ImuVibrationConfig.lines``): the rest of the
    IMU model is specified at the output rate already. ``None`` cut-offs take the Bosch BMI088's
    figures for the output rate.
    """

    accel_internal_hz: float = Field(1600.0, gt=0, description="accelerometer's internal rate")
    gyro_internal_hz: float = Field(2000.0, gt=0, description="gyroscope's internal rate")
    accel_cutoff_hz: float | None = Field(
        None, gt=0, description="3 dB frequency, Hz (None: 0.4 of the output rate)"
    )
    gyro_cutoff_hz: float | None = Field(
        None, gt=0, description="3 dB frequency, Hz (None: BMI088's 32 / 64 / 47 Hz)"
    )


class ImuConfig(Params):
    """MEMS-grade IMU (Bosch BMI088-class noise densities, continuous time)."""

    rate_hz: Literal[100, 200, 400] = 100
    gravity: float = Field(9.81, gt=0, description="m/s²")
    accel_noise_density: float = Field(1.7e-3, ge=0, description="m/s²/√Hz (175 µg/√Hz)")
    gyro_noise_density: float = Field(2.4e-4, ge=0, description="rad/s/√Hz (0.014 °/s/√Hz)")
    accel_bias_random_walk: float = Field(5.0e-4, ge=0, description="m/s³/√Hz")
    gyro_bias_random_walk: float = Field(2.0e-5, ge=0, description="rad/s²/√Hz")
    accel_bias_initial_std: float = Field(0.03, ge=0, description="m/s², per axis")
    gyro_bias_initial_std: float = Field(2.0e-3, ge=0, description="rad/s, per axis")
    scale_error_std: float = Field(0.0, ge=0, le=0.1, description="per-axis scale factor error")
    noise_free: bool = Field(False, description="exact specific force and rate, zero biases")
    vibration: ImuVibrationConfig | None = Field(
        None, description="speed-dependent wheel and road vibration (None: off)"
    )
    gyro_bias_offset: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0),
        description="constant added to the gyro bias, rad/s (an uncalibrated MEMS: ~0.08)",
    )
    anti_alias: AntiAliasConfig | None = Field(
        AntiAliasConfig(),
        description="internal low-pass the lines pass before decimation (None: sampled raw)",
    )


class CameraConfig(Params):
    """Pinhole camera, JPEG output; lens distortion, rolling shutter and blur opt-in."""

    rate_hz: float = Field(20.0, gt=0, le=60)
    width: int = Field(640, ge=64, le=4096)
    height: int = Field(480, ge=48, le=4096)
    fx: float = Field(500.0, gt=0)
    fy: float = Field(500.0, gt=0)
    jpeg_quality: int = Field(85, ge=10, le=100)
    read_noise: float = Field(1.5, ge=0, description="std of the sensor noise, 8-bit DN")
    light: float = Field(1.0, gt=0, le=1, description="scene illumination; < 1 is low light")
    near_m: float = Field(0.25, gt=0)
    far_m: float = Field(400.0, gt=0)
    distortion: tuple[float, float, float, float, float] = Field(
        (0.0, 0.0, 0.0, 0.0, 0.0),
        description="plumb_bob (k1, k2, p1, p2, k3) of the lens; zeros: pinhole",
    )
    readout_s: float = Field(
        0.0, ge=0, le=0.1, description="rolling shutter: top-to-bottom row readout time (0: global)"
    )
    shutter_bands: int = Field(8, ge=2, le=64, description="row bands rendered when rolling")
    exposure_s: float = Field(0.0, ge=0, le=0.1, description="motion blur: exposure time (0: none)")
    blur_samples: int = Field(3, ge=2, le=32, description="renders averaged over the exposure")
    sparse_texture: bool = Field(
        False, description="smooth, low-contrast surfaces: ~25 tracked corners per frame"
    )
    blackouts: tuple[tuple[float, float], ...] = Field(
        (),
        description=(
            "camera-blind intervals (start_s, end_s) since the drive's start, e.g. an unlit "
            "tunnel: frames captured inside are black; other sensors and the truth unchanged"
        ),
    )

    @model_validator(mode="after")
    def _ordered_blackouts(self) -> CameraConfig:
        for start, end in self.blackouts:
            if not 0 <= start < end:
                raise ValueError(f"blackout ({start}, {end}): need 0 <= start < end")
        return self

    def blacked_out(self, t_s: float) -> bool:
        """Whether a frame captured ``t_s`` after the drive's start falls in a blackout."""
        return any(start <= t_s < end for start, end in self.blackouts)

    def intrinsics(self) -> NDArray[np.float64]:
        """The 3x3 matrix K (principal point at the image centre)."""
        return np.array(
            [
                [self.fx, 0.0, (self.width - 1) / 2],
                [0.0, self.fy, (self.height - 1) / 2],
                [0.0, 0.0, 1.0],
            ]
        )


class SmokeConfig(Params):
    """Homogeneous smoke/fog (Koschmieder): transmittance exp(-beta d), airlight, wisps."""

    density: float = Field(0.0, ge=0, le=1)
    extinction_at_full: float = Field(0.45, gt=0, description="1/m at density 1 (~7 m visibility)")
    airlight: tuple[float, float, float] = (0.74, 0.74, 0.76)
    radar_loss_db_per_km: float = Field(4.0, ge=0, description="two-way, at density 1")

    @property
    def extinction(self) -> float:
        """beta in 1/m."""
        return self.density * self.extinction_at_full


class DepthConfig(Params):
    """Depth camera aligned with the colour camera (RealSense-D435-like), for the baseline only."""

    enabled: bool = True
    every_nth_frame: int = Field(2, ge=1, description="one depth cloud per N camera frames")
    grid: tuple[int, int] = Field((64, 48), description="sample columns x rows")
    min_range_m: float = Field(0.3, gt=0)
    max_range_m: float = Field(12.0, gt=0)
    noise_quadratic: float = Field(4e-3, ge=0, description="sigma_z = a z² + b, a in 1/m")
    noise_floor_m: float = Field(5e-3, ge=0)
    dropout: float = Field(0.05, ge=0, lt=1, description="clear-air share of lost returns")
    smoke_backscatter: float = Field(0.08, ge=0, le=1, description="share of spurious returns")


class RadarConfig(Params):
    """4D imaging radar after the paper's cascaded TI AWR2243 (DESIGN §5)."""

    rate_hz: float = Field(10.0, ge=10, le=20)
    fov_azimuth_deg: float = Field(60.0, gt=0, lt=89, description="half field of view")
    fov_elevation_deg: float = Field(15.0, gt=0, lt=60, description="half field of view")
    min_range_m: float = Field(0.5, gt=0)
    max_range_m: float = Field(150.0, gt=0)
    range_resolution_m: float = Field(0.4, gt=0)
    azimuth_resolution_deg: float = Field(1.4, gt=0)
    elevation_resolution_deg: float = Field(18.0, gt=0)
    doppler_resolution: float = Field(0.15, gt=0, description="m/s")
    range_noise_m: float = Field(0.05, ge=0)
    azimuth_noise_deg: float = Field(0.3, ge=0)
    elevation_noise_deg: float = Field(2.0, ge=0)
    elevation_shared_noise_deg: float = Field(
        0.0, ge=0, description="elevation error shared by one object's points in a frame (std)"
    )
    range_twin_share: float = Field(
        0.0, ge=0, le=1, description="share of detections also reported one range cell away"
    )
    range_twin_loss_db: float = Field(3.0, ge=0, description="a range twin's RCS below its parent")
    velocity_noise: float = Field(0.05, ge=0, description="m/s")
    rcs_noise_db: float = Field(1.5, ge=0)
    azimuth_beamwidth_deg: float = Field(
        0.0, ge=0, description="two-way 3 dB width of the antenna's azimuth gain (0: flat)"
    )
    elevation_beamwidth_deg: float = Field(
        0.0, ge=0, description="two-way 3 dB width of the elevation gain (0: flat)"
    )
    elevation_boresight_deg: float = Field(
        0.0, description="elevation of the beam's centre and of the elevation field of view"
    )
    stc_range_m: float = Field(
        0.0, ge=0, description="sensitivity time control: returns nearer lose 40log10(R/r) dB"
    )
    rcs_scale: float = Field(
        1.0, gt=0, description="reported RCS = scale * RCS + offset (the estimator's dB range)"
    )
    rcs_offset_db: float = Field(0.0, description="added to every reported RCS (dB)")
    rcs_step_db: float = Field(0.0, ge=0, description="reported RCS quantisation step (0: none)")
    max_points: int = Field(400, ge=1)
    snr_offset_db: float = Field(86.0, description="link budget: SNR = 10log10(P) + offset")
    detection_threshold_db: float = Field(12.0, description="SNR of 50 % detection probability")
    detection_softness_db: float = Field(2.0, gt=0)
    cfar_scale: float = Field(4.0, ge=0, description="clutter-to-threshold factor of the CA-CFAR")
    clutter_per_frame: float = Field(6.0, ge=0, description="mean false alarms per frame")
    clutter_max_range_m: float = Field(80.0, gt=0, description="false alarms fall short of this")
    ghost_probability: float = Field(0.03, ge=0, le=1, description="per strong detection")
    ghost_loss_db: float = Field(8.0, ge=0, description="extra loss of a multipath image")
    pass_size: tuple[int, int] = Field((320, 48), description="visibility pass, pixels")


class TimingConfig(Params):
    """Clock of the log: start time, per-sensor capture jitter, radar stamp offset."""

    start_ns: int = Field(1_700_000_000_000_000_000, ge=0)
    imu_jitter_ns: int = Field(20_000, ge=0, description="std of IMU capture-time jitter")
    camera_jitter_ns: int = Field(500_000, ge=0)
    radar_jitter_ns: int = Field(1_000_000, ge=0)
    radar_time_offset_ns: int = Field(0, description="radar stamp minus true capture time")
    camera_time_offset_ns: int = Field(
        0, description="camera stamp minus true capture time (the IMU's stamps are true)"
    )


class Mount(Params):
    """Where a sensor sits on the body: translation (m) and yaw/pitch/roll (rad, ZYX)."""

    xyz: tuple[float, float, float]
    ypr: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def transform(self, optical: bool = False) -> NDArray[np.float64]:
        """``T_body_sensor``; ``optical`` gives the camera optical frame (z forward)."""
        R = euler_zyx_to_rot(*self.ypr)
        if optical:
            R = R @ R_MOUNT_OPTICAL
        return se3(R, np.asarray(self.xyz, dtype=np.float64))


#: ``suburban-car``'s radar: a long-range 4D radar's traits, chosen by comparing its frames with
#: raflow-demo/train's (``visc sim realism``, docs/simulator.md); never with val's. Fields given
#: to :func:`make_config` still win.
SUBURBAN_RADAR: dict[str, Any] = {
    "fov_azimuth_deg": 60.0,
    "fov_elevation_deg": 5.0,  # about the boresight: -8 to +2 degrees
    "elevation_boresight_deg": -3.0,
    "min_range_m": 2.0,
    "max_range_m": 75.0,
    "range_resolution_m": 0.25,
    "azimuth_resolution_deg": 1.0,
    "elevation_noise_deg": 1.0,
    "rcs_noise_db": 6.0,  # before the scale: 3 dB as reported (speckle of extended surfaces)
    "azimuth_beamwidth_deg": 30.0,
    "elevation_beamwidth_deg": 8.0,
    "stc_range_m": 25.0,
    "snr_offset_db": 100.0,
    "detection_threshold_db": 3.0,
    "cfar_scale": 1.0,
    "clutter_per_frame": 15.0,
    "rcs_scale": 0.5,
    "rcs_offset_db": 3.0,
    "rcs_step_db": 0.5,
}
#: Its mount: 1.3 m above the road (the body origin is 0.6 m up), 2 degrees nose-up.
SUBURBAN_RADAR_MOUNT = ((2.0, 0.0, 0.7), (0.0, float(np.deg2rad(-2.0)), 0.0))
#: The scenarios whose radar starts from its own fields rather than :class:`RadarConfig`'s.
SCENARIO_RADARS: dict[str, dict[str, Any]] = {
    "suburban-car": SUBURBAN_RADAR,
    "arterial-car": {**SUBURBAN_RADAR, **ARTERIAL_RADAR_CHANGES},
}
RADAR_MOUNTS = {"suburban-car": SUBURBAN_RADAR_MOUNT, "arterial-car": ARTERIAL_RADAR_MOUNT}


class RigConfig(Params):
    """Extrinsics of the sensor suite on one vehicle type."""

    camera: Mount
    radar: Mount

    @classmethod
    def for_scenario(cls, scenario: str) -> RigConfig:
        """A car's roof camera and bumper radar, or a drone's forward-down pair."""
        if scenario == "urban-car":
            return cls(
                camera=Mount(xyz=(1.0, 0.0, 0.8), ypr=(0.0, np.deg2rad(3.0), 0.0)),
                radar=Mount(xyz=(2.0, 0.0, -0.05), ypr=(0.0, np.deg2rad(-1.0), 0.0)),
            )
        if scenario in RADAR_MOUNTS:  # urban-car's camera, a higher radar tilted up
            xyz, ypr = RADAR_MOUNTS[scenario]
            return cls(
                camera=Mount(xyz=(1.0, 0.0, 0.8), ypr=(0.0, np.deg2rad(3.0), 0.0)),
                radar=Mount(xyz=xyz, ypr=ypr),
            )
        return cls(
            camera=Mount(xyz=(0.12, 0.0, -0.03), ypr=(0.0, np.deg2rad(15.0), 0.0)),
            radar=Mount(xyz=(0.10, 0.0, -0.06), ypr=(0.0, np.deg2rad(10.0), 0.0)),
        )


class SimConfig(Params):
    """One simulated drive."""

    scenario: Scenario = "urban-car"
    seconds: float = Field(60.0, ge=0.2, le=3600, description="drive length, s")
    seed: int = Field(0, ge=0, lt=2**63)
    vehicle_index: int = Field(0, ge=0, lt=1000)
    dynamic_share: float = Field(0.8, ge=0, le=1, description="moving share of seen targets")
    imu: ImuConfig = ImuConfig()
    camera: CameraConfig = CameraConfig()
    smoke: SmokeConfig = SmokeConfig()
    depth: DepthConfig = DepthConfig()
    radar: RadarConfig = RadarConfig()
    timing: TimingConfig = TimingConfig()
    rig: RigConfig | None = Field(None, description="None: the scenario's default rig")

    @model_validator(mode="before")
    @classmethod
    def _scenario_radar(cls, data: Any) -> Any:
        """A scenario of :data:`SCENARIO_RADARS` starts from its own radar (given fields win)."""
        if isinstance(data, dict) and data.get("scenario") in SCENARIO_RADARS:
            radar = data.get("radar", {})
            if isinstance(radar, dict):
                data = {**data, "radar": {**SCENARIO_RADARS[data["scenario"]], **radar}}
        return data

    @model_validator(mode="after")
    def _consistent(self) -> SimConfig:
        if self.radar.min_range_m >= self.radar.max_range_m:
            raise ValueError("radar.min_range_m must be below radar.max_range_m")
        if self.depth.min_range_m >= self.depth.max_range_m:
            raise ValueError("depth.min_range_m must be below depth.max_range_m")
        if self.camera.near_m >= self.camera.far_m:
            raise ValueError("camera.near_m must be below camera.far_m")
        return self

    @property
    def resolved_rig(self) -> RigConfig:
        """The rig in use."""
        return self.rig or RigConfig.for_scenario(self.scenario)


def make_config(**fields: Any) -> SimConfig:
    """Validate ``fields`` (nested dicts allowed) into a :class:`SimConfig`.

    Raises:
        SimConfigError: naming each invalid field.
    """
    try:
        return SimConfig.model_validate(fields)
    except ValidationError as err:
        problems = "; ".join(
            f"{'.'.join(str(p) for p in e['loc']) or 'config'}: {e['msg']}" for e in err.errors()
        )
        raise SimConfigError(f"invalid simulator configuration: {problems}") from err
