"""``[trainer]``: the training service's settings, one section per command that has any.

``[trainer.fleet]`` is ``visc train fleet``'s (:mod:`trainer.fleet.settings`) and
``[trainer.round]`` is ``visc train round``'s (:mod:`trainer.federated.settings`). Every field is
also a ``VISC_TRAINER__<SECTION>__<FIELD>`` variable. Both commands read the one
:class:`TrainerSettings`, so a settings file written for one is valid for the other.
"""

from __future__ import annotations

from pydantic import Field

from shared.config import Section, Settings
from trainer.federated.settings import FedRoundSection
from trainer.fleet.settings import FleetSection

__all__ = ["TrainerSection", "TrainerSettings"]


class TrainerSection(Section):
    """``[trainer]``: the trainer's sections."""

    fleet: FleetSection = Field(default_factory=FleetSection)
    round: FedRoundSection = Field(default_factory=FedRoundSection)


class TrainerSettings(Settings):
    """Common settings plus ``trainer``."""

    trainer: TrainerSection = Field(default_factory=TrainerSection)
