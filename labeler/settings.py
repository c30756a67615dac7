"""The labeler's configuration: a ``labeler`` section on top of the common settings."""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

from odometry.settings import OdometrySettings
from shared.config import Settings
from supervision.config import SupervisionConfig


class WorkerSection(BaseModel):
    """``[labeler.worker]``: how ``visc label --worker`` polls an empty queue, and its endpoint.

    An idle worker claims again after ``idle_initial_s``, doubling while the queue stays empty up
    to ``idle_max_s``; a job resets the wait. Each poll is one short claim transaction, so an idle
    worker costs the catalog one transaction per ``idle_max_s`` once the wait is at its cap, and
    a job queued while every worker waits starts within ``idle_max_s``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    idle_initial_s: float = Field(1.0, gt=0, description="first wait after an empty claim")
    idle_max_s: float = Field(
        15.0, gt=0, description="longest wait between claims of an empty queue (the cap)"
    )
    metrics_port: int | None = Field(
        None,
        ge=0,
        le=65535,
        description="port of /metrics, /healthz and /readyz; None = no endpoint (the default: "
        "several workers share a host, so each needs its own port), 0 = any free port",
    )
    metrics_host: str = "127.0.0.1"
    queue_refresh_s: float = Field(
        10.0,
        gt=0,
        description="the queue-depth and lease gauges query the catalog at most this often",
    )

    @model_validator(mode="after")
    def _cap_not_below_first(self) -> WorkerSection:
        if self.idle_max_s < self.idle_initial_s:
            raise ValueError(
                f"idle_max_s {self.idle_max_s} is below idle_initial_s {self.idle_initial_s}"
            )
        return self


class LabelerSection(BaseModel):
    """Everything under ``labeler:`` in the settings file."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    odometry: OdometrySettings = OdometrySettings()
    supervision: SupervisionConfig = Field(
        default_factory=SupervisionConfig,
        description="how pseudo-labels are made (hashed into every shard's config_hash)",
    )
    worker: WorkerSection = WorkerSection()


class LabelerSettings(Settings):
    """Common settings plus the labeler's section."""

    labeler: LabelerSection = LabelerSection()
