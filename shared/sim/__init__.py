"""The drive simulator (DESIGN §5): seeded worlds, exact ego trajectories, IMU, camera, depth
sensor and 4D radar models, written as a ROS 2 MCAP log plus ground-truth side files.

Start with :func:`simulate_drive` (or ``visc sim``); read the truth with :func:`load_truth`.
The simulation itself (OpenCV, the renderer, the log writer) is imported on first use, so that
importing the configuration or the truth loader stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

from shared.sim.config import (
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
    make_config,
)
from shared.sim.errors import RenderUnavailableError, SimConfigError, TruthError, TruthNotFoundError
from shared.sim.truth import SCHEMA_VERSION, DriveTruth, load_depth, load_truth

if TYPE_CHECKING:
    from shared.sim.drive import DriveResult, names, simulate_drive
    from shared.sim.world import build_scene

_LAZY = {
    "DriveResult": "drive",
    "names": "drive",
    "simulate_drive": "drive",
    "build_scene": "world",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(import_module(f"shared.sim.{_LAZY[name]}"), name)
    raise AttributeError(f"module 'shared.sim' has no attribute {name!r}")


__all__ = [
    "SCHEMA_VERSION",
    "CameraConfig",
    "DepthConfig",
    "DriveResult",
    "DriveTruth",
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
    "TruthError",
    "TruthNotFoundError",
    "build_scene",
    "load_depth",
    "load_truth",
    "make_config",
    "names",
    "simulate_drive",
]
