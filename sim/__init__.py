"""The drive simulator (DESIGN §5): seeded worlds, exact ego trajectories, IMU, camera, depth
sensor and 4D radar models, written as a ROS 2 MCAP log plus ground-truth side files.

Start with :func:`simulate_drive` (or ``visc sim``). The truth side files are a contract, read
without the simulator: :func:`shared.truth.load_truth`. The simulation itself (OpenCV, the
renderer, the log writer) is imported on first use, so that importing the configuration stays
cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from shared.lazy import lazy_exports
from sim.config import (
    AntiAliasConfig,
    CameraConfig,
    DepthConfig,
    ImuConfig,
    ImuVibrationConfig,
    Mount,
    RadarConfig,
    RigConfig,
    SimConfig,
    SmokeConfig,
    TimingConfig,
    VibrationLinesConfig,
    make_config,
    real_vibration,
)
from sim.errors import RenderUnavailableError, SimConfigError

if TYPE_CHECKING:
    from sim.drive import DriveResult, names, simulate_drive
    from sim.world import build_scene

_LAZY = {
    "DriveResult": "drive",
    "names": "drive",
    "simulate_drive": "drive",
    "build_scene": "world",
}


if not TYPE_CHECKING:  # type checkers see the imports above, and so flag unknown names
    __getattr__, __dir__ = lazy_exports(__name__, _LAZY, globals())


__all__ = [
    "AntiAliasConfig",
    "CameraConfig",
    "DepthConfig",
    "DriveResult",
    "ImuConfig",
    "ImuVibrationConfig",
    "Mount",
    "RadarConfig",
    "RenderUnavailableError",
    "RigConfig",
    "SimConfig",
    "SimConfigError",
    "SmokeConfig",
    "TimingConfig",
    "VibrationLinesConfig",
    "build_scene",
    "make_config",
    "names",
    "real_vibration",
    "simulate_drive",
]
