"""The labeler's configuration: a ``labeler`` section on top of the common settings."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from odometry.settings import OdometrySettings
from shared.config import Settings
from supervision.config import SupervisionConfig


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
