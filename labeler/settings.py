"""The labeler's configuration: a ``labeler`` section on top of the common settings."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from labeler.frontend import TrackerParams
from labeler.supervision.config import SupervisionConfig
from labeler.vio import VioParams
from shared.config import Settings


class OdometrySettings(BaseModel):
    """Stages of ``visc odometry``."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    tracker: TrackerParams = TrackerParams()
    vio: VioParams = VioParams()
    use_doppler: bool = Field(
        True, description="radar ego-velocity factors and moving-object masks"
    )
    doppler_sigma_floor: float = Field(0.05, gt=0, description="m/s added to each velocity's std")
    doppler_elevation_sigma_floor: float = Field(
        0.2, gt=0, description="m/s, the same along the radar's poorly resolved vertical axis"
    )

    vio_step_sigma_m: float = Field(
        0.003, gt=0, description="std of a VIO keyframe increment where the camera sees"
    )
    vio_blind_step_sigma_m: float = Field(
        0.03, gt=0, description="the same where the camera is blind"
    )
    confidence_scale_m: float = Field(
        0.02, gt=0, description="confidence = exp(-σ_increment / this)"
    )


class LabelerSection(BaseModel):
    """Everything under ``labeler:`` in the settings file."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    odometry: OdometrySettings = OdometrySettings()
    supervision: SupervisionConfig = Field(
        default_factory=SupervisionConfig,
        description="how pseudo-labels are made (hashed into every shard's config_hash)",
    )


class LabelerSettings(Settings):
    """Common settings plus the labeler's section."""

    labeler: LabelerSection = LabelerSection()
