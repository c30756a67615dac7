"""What an import takes beyond its source: formats, roles, mappings, bounds."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Final, Literal

from shared.logs.importers.errors import ImportSourceError
from shared.logs.limits import MiB
from shared.logs.pixels import MAX_IMAGE_PIXELS

SourceFormat = Literal["auto", "rosbag1", "rosbag2", "euroc"]
FORMATS: Final = ("auto", "rosbag1", "rosbag2", "euroc")
#: The sensor roles a source may map to (``--map ROLE=TOPIC``); tf names the transform topics.
ROLES: Final = ("imu", "image", "camera_info", "radar", "tf")
#: The frames a source may name (``--frame ROLE=FRAME``): body is the IMU's frame by default.
FRAME_ROLES: Final = ("imu", "camera", "radar")
#: Called with (messages done, messages in all) as an import goes.
Progress = Callable[[int, int], None]


@dataclass(frozen=True)
class ImportLimits:
    """Bounds on untrusted source bytes, checked before anything is parsed.

    Attributes:
        message_bytes: largest serialized message (or image file) read.
        text_bytes: largest CSV or YAML file read (EuRoC lists, calibration files).
        image_pixels: largest image (width x height) converted.
    """

    message_bytes: int = 32 * MiB
    text_bytes: int = 64 * MiB
    image_pixels: int = MAX_IMAGE_PIXELS


@dataclass(frozen=True)
class ImportOptions:
    """How to read a source (see ``docs/log-import.md``).

    Attributes:
        format: the source's format, or auto (a ``.bag`` file, a folder with ``metadata.yaml``
            or ``*.db3``/``*.mcap``, a folder with ``mav0/``).
        topics: role (:data:`ROLES`) to source topic (or EuRoC sensor folder: ``cam1``);
            roles not given are found by message type.
        frames: role (:data:`FRAME_ROLES`) to the frame id the source's transforms use for it,
            where the messages' own frame ids are empty or wrong.
        calibration: a YAML file of extrinsics/intrinsics (overrides the source's).
        start_s: seconds after the source's first message to begin at.
        duration_s: seconds to keep (None: to the end).
        doppler_field: the PointCloud2 field holding the radial velocity (None: by name).
        rcs_field: the field holding RCS, intensity, SNR or power (None: by name; 0 if none).
        doppler_sign: +1 when the source's Doppler is positive receding (the contract's sign),
            -1 when it is positive approaching.
        radar_trigger: a topic of std_msgs/Header triggers: a scan without its own stamp takes
            the stamp of the latest trigger received at least ``radar_min_latency_s`` before it.
        radar_min_latency_s: the least time from a scan's trigger to its arrival (exposure and
            transfer), so a scan is not given the next scan's trigger.
        image_format: how raw images are re-encoded (png: lossless; jpeg: smaller).
        limits: bounds on the source's bytes.
    """

    format: SourceFormat = "auto"
    topics: Mapping[str, str] = field(default_factory=dict)
    frames: Mapping[str, str] = field(default_factory=dict)
    calibration: Path | None = None
    start_s: float = 0.0
    duration_s: float | None = None
    doppler_field: str | None = None
    rcs_field: str | None = None
    doppler_sign: float = 1.0
    radar_trigger: str | None = None
    radar_min_latency_s: float = 0.0
    image_format: Literal["png", "jpeg"] = "png"
    limits: ImportLimits = field(default_factory=ImportLimits)

    def __post_init__(self) -> None:
        if self.format not in FORMATS:
            raise ImportSourceError(f"format {self.format!r} is not one of {', '.join(FORMATS)}")
        for kind, allowed in ((self.topics, ROLES), (self.frames, FRAME_ROLES)):
            unknown = sorted(set(kind) - set(allowed))
            if unknown:
                raise ImportSourceError(
                    f"unknown role(s) {', '.join(unknown)}: known are {', '.join(allowed)}"
                )
        if self.start_s < 0 or (self.duration_s is not None and self.duration_s <= 0):
            raise ImportSourceError(
                f"start {self.start_s} s must be >= 0 and duration {self.duration_s} s > 0"
            )
        if not 0.0 <= self.radar_min_latency_s < 10.0:
            raise ImportSourceError(
                f"radar_min_latency_s {self.radar_min_latency_s} not in [0, 10)"
            )
        if self.doppler_sign not in (1.0, -1.0):
            raise ImportSourceError(f"doppler_sign {self.doppler_sign} is not +1 or -1")
        if self.image_format not in ("png", "jpeg"):
            raise ImportSourceError(f"image_format {self.image_format!r} is not png or jpeg")


def parse_pairs(pairs: list[str] | None, what: str) -> dict[str, str]:
    """``["imu=/a", "radar=/b"]`` to a dict; ImportSourceError naming a malformed pair."""
    out: dict[str, str] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key or not value:
            raise ImportSourceError(f"{what} {pair!r} is not ROLE=VALUE")
        out[key.strip()] = value.strip()
    return out
