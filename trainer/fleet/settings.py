"""``[trainer.fleet]``: what a fleet round trains on, how, and when it skips.

Every field is also a ``VISC_TRAINER__FLEET__<FIELD>`` variable (docs/training.md, "Fleet
rounds"). Defaults: the split fraction and the training budget are those of ``visc train
flow`` (20 % of logs held out; early stopping); the skip thresholds are the smallest that make a
round mean something (one new labelled log; two training logs, since early stopping validates
on a share of them; one held-out log), not tuned on any evaluation data.
"""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from shared.config import Section
from supervision.config import LABELER_VERSION
from trainer.training.config import DEVICES, Device

GiB = 1 << 30
__all__ = ["DEVICES", "FleetSection"]


class FleetSection(Section):
    """The fleet trainer's settings."""

    labeler_version: str = Field(
        LABELER_VERSION,
        description="train on label shards of this labeler version (default: the labeler's)",
    )
    holdout_fraction: float = Field(
        0.2, gt=0, lt=1, description="share of logs held out (by log id hash), never trained on"
    )
    start: Literal["promoted", "scratch"] = Field(
        "promoted", description="train from the promoted model's weights, or from scratch"
    )
    min_new_logs: int = Field(
        1, ge=0, description="skip unless this many new training logs arrived since the model"
    )
    min_new_seconds: float = Field(
        0.0, ge=0, description="skip unless the new training logs hold this many drive-seconds"
    )
    min_train_logs: int = Field(2, ge=1, description="skip a fleet with fewer training logs")
    min_holdout_logs: int = Field(1, ge=1, description="skip a fleet with fewer held-out logs")
    cache_max_bytes: int = Field(
        20 * GiB, ge=1, description="cap of the local cache of logs and shards (LRU)"
    )
    max_regression: float = Field(
        0.0, description="allowed relative worsening of the held-out loss (negative: a gain)"
    )
    steps: int | None = Field(None, ge=1, description="a fixed budget (None: early stopping)")
    max_steps: int | None = Field(None, ge=1, description="early stopping's cap in steps")
    min_steps: int | None = Field(None, ge=0, description="early stopping's minimum in steps")
    batch_size: int = Field(8, ge=1)
    lr: float = Field(1e-3, gt=0)
    seed: int = 0
    max_points: int = Field(512, ge=8, description="points kept per cloud")
    device: Device = "auto"
