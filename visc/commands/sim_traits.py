"""``visc sim``'s real-sensor trait flags (issue 16; all off by default, see docs/simulator.md).

Each flag maps onto one field of :func:`sim.config.make_config`'s blocks; a flag not given
leaves its field at the default, so a drive without them keeps its bytes. Malformed values
(wrong count, not numbers) are command-line errors here (a value starting with ``-`` needs
``--flag=VALUE``, as argparse reads it as an option otherwise); out-of-range ones are refused by the
configuration itself, naming the field.
"""

from __future__ import annotations

import argparse
from typing import Any

from shared.cli import fail
from sim.config import real_vibration


def add_trait_flags(p: argparse.ArgumentParser) -> None:
    """Add the trait flags to ``visc sim``'s parser."""
    g = p.add_argument_group("real-sensor traits (each off by default)")
    g.add_argument(
        "--vibration-lines",
        action="store_true",
        help="the scenario's engine lines with road vibration (cars) or rotor lines (drone) "
        "in the IMU (default off)",
    )
    g.add_argument(
        "--gyro-bias",
        metavar="X,Y,Z",
        help="constant added to the gyro bias, rad/s, e.g. --gyro-bias=-0.08,0.05,0 "
        "(default off: 0,0,0)",
    )
    g.add_argument(
        "--lens",
        metavar="K1,K2,P1,P2,K3",
        help="plumb_bob lens distortion written to camera_info, e.g. "
        "--lens=-0.28,0.07,2e-4,-2e-4,0 (default off: pinhole)",
    )
    g.add_argument(
        "--rolling-shutter",
        metavar="READOUT_S[,BANDS]",
        help="top-to-bottom row readout time, s (<= 0.1), rendered in BANDS row bands "
        "(default 8) (default off: global shutter)",
    )
    g.add_argument(
        "--motion-blur",
        metavar="EXPOSURE_S[,SAMPLES]",
        help="exposure time, s (<= 0.1), averaged over SAMPLES renders (default 3) "
        "(default off: no blur)",
    )
    g.add_argument(
        "--sparse-texture",
        action="store_true",
        help="smooth, low-contrast surfaces: few corners to track (default off)",
    )
    g.add_argument(
        "--camera-offset-ms",
        type=float,
        metavar="MS",
        help="camera stamps minus true capture times, ms (default off: 0)",
    )


def trait_blocks(args: argparse.Namespace) -> dict[str, dict[str, Any]]:
    """The ``imu``, ``camera`` and ``timing`` fields the given trait flags set (only those).

    Raises:
        ConfigError: a flag's value is malformed (exit code 2).
    """
    imu: dict[str, Any] = {}
    camera: dict[str, Any] = {}
    timing: dict[str, Any] = {}
    if args.vibration_lines:
        imu["vibration"] = real_vibration(args.scenario).model_dump()
    if args.gyro_bias is not None:
        imu["gyro_bias_offset"] = tuple(_numbers("--gyro-bias", args.gyro_bias, (3,)))
    if args.lens is not None:
        camera["distortion"] = tuple(_numbers("--lens", args.lens, (5,)))
    if args.rolling_shutter is not None:
        values = _numbers("--rolling-shutter", args.rolling_shutter, (1, 2))
        camera["readout_s"] = values[0]
        if len(values) == 2:
            camera["shutter_bands"] = _whole("--rolling-shutter", "BANDS", values[1])
    if args.motion_blur is not None:
        values = _numbers("--motion-blur", args.motion_blur, (1, 2))
        camera["exposure_s"] = values[0]
        if len(values) == 2:
            camera["blur_samples"] = _whole("--motion-blur", "SAMPLES", values[1])
    if args.sparse_texture:
        camera["sparse_texture"] = True
    if args.camera_offset_ms is not None:
        timing["camera_time_offset_ns"] = round(args.camera_offset_ms * 1e6)
    return {"imu": imu, "camera": camera, "timing": timing}


def _numbers(flag: str, text: str, counts: tuple[int, ...]) -> list[float]:
    """``text``'s comma-separated numbers, as many as one of ``counts``."""
    try:
        values = [float(part) for part in text.split(",")]
    except ValueError as err:
        raise fail(f"{flag}: {text!r} is not comma-separated numbers") from err
    if len(values) not in counts:
        wanted = " or ".join(str(c) for c in counts)
        raise fail(f"{flag}: needs {wanted} comma-separated numbers, got {len(values)} ({text!r})")
    return values


def _whole(flag: str, name: str, value: float) -> int:
    if not value.is_integer():
        raise fail(f"{flag}: {name} must be a whole number, got {value:g}")
    return int(value)
