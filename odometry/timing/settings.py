"""``labeler.odometry.time_offsets``: whether the labeler estimates and compensates the camera-IMU
and radar-IMU time offsets before odometry and extraction, and how far it looks."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class TimeOffsetSettings(BaseModel):
    """Estimation and compensation of the sensors' time offsets (:mod:`odometry.timing`)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    enabled: bool = Field(
        False,
        description=(
            "estimate both offsets from the log and re-stamp it before odometry and extraction "
            "(costs one more front-end pass and one Doppler-free VIO solve)"
        ),
    )
    bound_ms: float = Field(
        60.0,
        gt=0,
        le=500,
        description="offsets searched in [-bound, +bound] ms; a minimum on the bound is refused",
    )
    max_std_ms: float = Field(
        1.0,
        gt=0,
        description="a camera-IMU estimate whose standard error is above this is not applied "
        "(too little rotation)",
    )
    radar_max_std_ms: float = Field(
        4.0,
        gt=0,
        description="a radar-IMU estimate whose standard error is above this is not applied (too "
        "little change of acceleration); its own limit: the radar's standard error is a "
        "conservative block estimate, 1.4-3.4 ms on the development drones whose errors were "
        "within 1.71 ms, and their labels need the radar's offset applied",
    )
